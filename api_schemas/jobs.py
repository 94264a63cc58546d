"""Job, parameter and problem models shared by the HTTP service and the workers.

A *job* is one unit of queued work: ``skeleton`` (mesh -> 17-joint BVH skeleton, curve
skeleton, report) or ``motion`` (recording -> BVH motion). The SQL job record is the source
of truth; these models are its public (JSON) shape. Times are UTC (ISO 8601), sizes in
bytes, durations in seconds, progress a fraction in [0, 1].
"""

from __future__ import annotations

import hashlib
import json
from datetime import datetime
from enum import StrEnum
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from armature.limits import MAX_FPS, MIN_FPS


class JobKind(StrEnum):
    skeleton = "skeleton"
    motion = "motion"


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    canceled = "canceled"


FINISHED = frozenset({JobStatus.succeeded, JobStatus.failed, JobStatus.canceled})

Axis = Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"]


class Problem(BaseModel):
    """An RFC 9457 problem object (``application/problem+json``)."""

    model_config = ConfigDict(extra="allow")

    type: str = "about:blank"
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None


class SkeletonParams(BaseModel):
    """Options of ``POST /v1/skeletons`` (the same as ``armature skeleton``)."""

    model_config = ConfigDict(extra="forbid")

    up: Axis = "auto"
    forward: Axis = "auto"
    part: str | None = Field(None, max_length=200, description="mesh part/group to use")
    target_vertices: int = Field(5000, ge=500, le=200_000,
                                 description="vertex budget of the contraction proxy")
    naming: Literal["biovision", "mixamo"] = "biovision"
    markers: dict[str, list[float]] | None = Field(
        None, description="marker name (normalized: chin, groin, leftwrist, … or a joint "
                          "name) → [x, y, z] in mesh coordinates")


class SkeletonQuality(BaseModel):
    """The verdict on a skeleton (``result["quality"]`` of a skeleton job; also the
    ``quality`` member of the problem of a job failed as unusable).

    ``good``: use it. ``check``: the skeleton is written but doubtful; ``reason`` says
    what to look at. ``unusable``: its readings contradict each other beyond repair; the
    job failed. ``markers`` names the markers (``SkeletonParams.markers`` keys) that
    would settle the doubt: submit them with a new job."""

    model_config = ConfigDict(extra="allow")

    verdict: Literal["good", "check", "unusable"]
    reason: str = Field(description="one line")
    markers: list[str] = Field(default_factory=list)
    signals: dict[str, Any] = Field(default_factory=dict,
                                    description="the measurements it was decided on")


class MotionParams(BaseModel):
    """Options of ``POST /v1/motions`` (the same as ``armature motion``)."""

    model_config = ConfigDict(extra="forbid")

    format: str = Field("auto", max_length=40, description="recording format or 'auto'")
    body: int | None = Field(None, ge=0, le=2**63 - 1, description="body id to extract (NTU ids are 64-bit)")
    filter: Literal["one-euro", "none"] = "one-euro"
    fps: float | None = Field(None, ge=MIN_FPS, le=MAX_FPS, description="output frame rate (Hz)")
    units: Literal["cm", "m", "mm"] = Field("cm", description="length unit of the BVH")
    origin: Literal["floor", "keep"] = Field(
        "floor", description="floor: at frame 0 the root stands above the origin on the floor "
                             "(y = 0), facing +Z; keep: the sensor's own placement")


def params_digest(kind: JobKind | str, input_sha256: str, params: BaseModel) -> str:
    """A stable digest of (kind, input bytes, parameters): equal digests = the same job."""
    canon = json.dumps(params.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(f"{kind}\n{input_sha256}\n{canon}".encode()).hexdigest()


class InputInfo(BaseModel):
    filename: str = Field(description="the client's file name (display only, never a path)")
    size: int = Field(description="bytes")
    sha256: str


class Artifact(BaseModel):
    name: str
    href: str
    media_type: str
    size: int
    sha256: str


class JobOut(BaseModel):
    """A job as returned by the API."""

    id: str
    kind: JobKind
    status: JobStatus
    progress: float = Field(ge=0, le=1)
    stage: str | None = None
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    attempts: int = 0
    input: InputInfo
    parameters: dict[str, Any]
    result: dict[str, Any] | None = Field(
        None, description="summary (up, forward, joints, timings…); a skeleton job's "
                          "``quality`` is a SkeletonQuality (also on a job failed as unusable)")
    error: Problem | None = None
    links: dict[str, str] = Field(default_factory=dict)
    artifacts: list[Artifact] = Field(default_factory=list)


class JobPage(BaseModel):
    items: list[JobOut]
    total: int
    limit: int
    offset: int
    next: str | None = None


class Check(BaseModel):
    ok: bool
    detail: str | None = None


class Readiness(BaseModel):
    status: Literal["ok", "unavailable"]
    checks: dict[str, Check]


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    version: str
