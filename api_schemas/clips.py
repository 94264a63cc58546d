"""The public shape of a built-in motion clip (``GET /v1/clips``)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class ClipOut(BaseModel):
    name: str = Field(description="use as motion=clip:NAME", examples=["walk"])
    ref: str = Field(description="the motion reference, clip:NAME", examples=["clip:walk"])
    title: str
    source: str = Field(description="where the take comes from")
    tags: list[str] = Field(default_factory=list)
    frames: int
    fps: float | None = None
    duration_s: float | None = None
    licence: str | None = Field(None, description="the licence file shipped beside the clip")
    sha256: str
    links: dict[str, str] = Field(default_factory=dict)
