"""The public shape of a built-in motion clip (``GET /v1/clips``)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class ClipOut(BaseModel):
    name: str = Field(description="use as motion=clip:NAME", examples=["walk"])
    ref: str = Field(description="the motion reference, clip:NAME", examples=["clip:walk"])
    title: str
    description: str = Field("", description="what the clip shows")
    source: str = Field(description="where the take comes from")
    cmu_trial: str | None = Field(None, description="the CMU database trial (subject_trial)",
                                  examples=["16_15"])
    cmu_description: str | None = Field(None, description="the CMU index's text for the trial")
    tags: list[str] = Field(default_factory=list)
    frames: int
    fps: float | None = None
    duration_s: float | None = Field(None, description="frames x frame time: one loop's length")
    loop: bool = Field(False, description="the last frame flows into the first (a seamless cycle)")
    in_place: bool = Field(False, description="no horizontal root travel (as Mixamo's In Place)")
    of: str | None = Field(None, description="the clip this loop was cut from")
    variants: dict[str, str] = Field(default_factory=dict,
                                     description="the loop and in-place loop clips of this motion")
    loop_info: dict | None = Field(None, description="source frames, cycles, blend, travel per "
                                                     "cycle, seam jumps against the clip's own change")
    cleaning: dict | None = Field(None, description="how the take was cleaned (frames cut, joints dropped)")
    notes: dict[str, str] | None = None
    licence: str | None = Field(None, description="the licence file shipped beside the clip")
    sha256: str
    links: dict[str, str] = Field(default_factory=dict)
