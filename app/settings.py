"""All service settings in one pydantic-settings class (environment prefix ``ARMATURE_``).

Defaults run everything on one machine with no server to install: SQLite (WAL) and
kombu's filesystem broker under ``ARMATURE_DATA_DIR`` (``./var``), artifacts in a local
directory. Point ``ARMATURE_DATABASE_URL`` at PostgreSQL, ``ARMATURE_BROKER_URL`` at Redis
and ``ARMATURE_STORAGE=s3`` at an S3-compatible bucket to split API and workers across hosts.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from armature.limits import MAX_LIVE_FRAME_BURST, MAX_LIVE_FRAME_RATE


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="ARMATURE_", extra="ignore")

    data_dir: Path = Field(Path("./var"), description="root of the embedded database, broker and artifacts")
    database_url: str | None = Field(None, description="SQLAlchemy URL; default sqlite:///DATA_DIR/armature.db")
    broker_url: str | None = Field(None, description="Celery broker URL; default filesystem:// under DATA_DIR/broker")
    storage: Literal["local", "s3"] = Field("local", description="artifact backend: local directory or S3-compatible bucket")
    storage_dir: Path | None = Field(None, description="local artifact root; default DATA_DIR/artifacts")
    s3_bucket: str = Field("armature", description="bucket for uploads and artifacts (storage=s3)")
    s3_prefix: str = Field("", description="key prefix inside the bucket")
    s3_endpoint_url: str | None = Field(None, description="S3-compatible endpoint (MinIO, moto…); default AWS")
    s3_region: str = Field("us-east-1", description="bucket region; credentials come from the usual AWS variables")
    s3_create_bucket: bool = Field(True, description="create the bucket when it is missing")

    max_upload_bytes: int = Field(200 * 1024 * 1024, ge=1, description="413 above this request size")
    public_url: str | None = Field(None, description="base URL printed by `armature serve`")

    # jobs
    soft_time_limit: float = Field(900.0, gt=0, description="seconds before a job is asked to stop")
    hard_time_limit: float = Field(960.0, gt=0, description="seconds before its process is killed")
    max_attempts: int = Field(3, ge=1, description="runs of one job before a crash marks it failed")
    heartbeat_interval: float = Field(5.0, gt=0, description="seconds between a running job's heartbeats")
    heartbeat_timeout: float = Field(30.0, gt=0, description="a running job silent this long is orphaned")
    sweep_interval: float = Field(30.0, gt=0, description="seconds between recovery sweeps in a worker")
    queued_grace: float = Field(20.0, ge=0, description="a queued job older than this with no message is re-sent")
    # 0.02 s: a worker (prefetch 1) asks for its next message only after the poll that
    # follows the last job's end; at 0.1 s that capped it near 10 short jobs a second.
    # Idle, 0.02 s costs ~1 % of a core.
    broker_polling_interval: float = Field(0.02, gt=0, description="filesystem broker poll period (s)")
    redis_visibility_timeout: float = Field(3600.0, gt=0, description="Redis redelivery of unacked messages (s)")
    worker_threads: int = Field(1, ge=1, description="BLAS/OpenMP threads per worker process")
    api_workers: int = Field(0, ge=0, le=64, description="HTTP API processes of `armature serve` (uvicorn workers); 0 = one per CPU core available, at most 8")
    worker_nice: int = Field(10, ge=0, le=19, description="CPU priority (nice) of job worker processes: above 0 they yield the cores to the API's requests on a shared machine and run at full speed on an otherwise idle one")

    # issue 9 hooks: empty = open service
    api_keys: Annotated[list[str], NoDecode] = Field(default_factory=list, description="comma-separated keys or sha256:<hex> digests of keys (X-API-Key or Bearer); each key sees only its own jobs; empty = open service")

    rate_limit: float = Field(0.0, ge=0, description="sustained requests per second allowed to each API key (each client address when the service is open) on /v1; 0 = no limit; above it 429 with Retry-After")
    rate_burst: int = Field(30, ge=1, description="requests a key may make at once above the sustained rate (token-bucket size)")
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list, description="comma-separated browser origins allowed to call the API cross-site (e.g. https://app.example.com, or * for any); empty = CORS off")
    max_mesh_faces: int = Field(2_000_000, ge=1, description="a mesh with more faces (as counted or announced by its header) is refused with 413 before any heavy work")
    max_mesh_vertices: int = Field(2_000_000, ge=1, description="a mesh with more vertices is refused with 413")
    max_motion_frames: int = Field(500_000, ge=1, description="a recording converting to more frames is refused with 413")
    live_max_frame_rate: float = Field(MAX_LIVE_FRAME_RATE, gt=0, description="frames per second one live session may send, sustained (a token bucket); beyond it the session is refused (1008)")
    live_max_frame_burst: int = Field(MAX_LIVE_FRAME_BURST, ge=1, description="frames one live session may send at once above the sustained rate")
    live_warm: bool = Field(True, description="prepare the live path (its compiled solve and rig-builder processes) when the service starts, so the first streams' poses are not held back; off: the first stream does it")
    # a MakeHuman skeleton job peaks at ~0.95 GB of address space (1 BLAS thread): 4 GiB
    # leaves room for 2M-face meshes yet stops a runaway job before the kernel's OOM killer
    memory_limit_mb: int = Field(4096, ge=0, description="address-space limit (RLIMIT_AS, MiB) of each worker pool process; a job exceeding it fails with 'out of memory'; 0 = unlimited")
    # the API process itself (~0.9 GB of address space once warm, ~0.26 GB resident) and
    # its live builder processes: the same budget as a worker's; the work they do is
    # bounded by the input limits (armature.limits) well below it, the cap is the backstop
    api_memory_limit_mb: int = Field(4096, ge=0, description="address-space limit (RLIMIT_AS, MiB) of the API process (set by `armature serve`) and of each of its live rig-builder processes; a request exceeding it fails with 503 'out of memory' instead of the server being killed; 0 = unlimited")

    @field_validator("api_keys", "cors_origins", mode="before")
    @classmethod
    def _split_keys(cls, v):
        if isinstance(v, str):
            return [k.strip() for k in v.split(",") if k.strip()]
        return v

    # -- derived ------------------------------------------------------------------------
    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            url = self.database_url
            # psycopg 3 is the driver we ship; plain postgresql:// would mean psycopg2.
            for plain in ("postgresql://", "postgres://"):
                if url.startswith(plain):
                    url = "postgresql+psycopg://" + url[len(plain):]
            return url
        return f"sqlite:///{(self.data_dir / 'armature.db').resolve()}"

    @property
    def resolved_api_workers(self) -> int:
        """API processes: ``api_workers``, or one per CPU core this process may use (at
        most 8: beyond that the database, not Python, limits a single service)."""
        if self.api_workers:
            return self.api_workers
        import os

        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cores = os.cpu_count() or 1
        return max(1, min(8, cores))

    @property
    def broker_dir(self) -> Path:
        return (self.data_dir / "broker").resolve()

    @property
    def resolved_broker_url(self) -> str:
        return self.broker_url or "filesystem://"

    @property
    def is_filesystem_broker(self) -> bool:
        return self.resolved_broker_url.startswith("filesystem:")

    @property
    def resolved_storage_dir(self) -> Path:
        return (self.storage_dir or self.data_dir / "artifacts").resolve()

    @property
    def tmp_dir(self) -> Path:
        return (self.data_dir / "tmp").resolve()


@lru_cache
def get_settings() -> Settings:
    return Settings()
