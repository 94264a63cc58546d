"""jobs and retarget cache

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "jobs",
        sa.Column("id", sa.String(36), primary_key=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("progress", sa.Float, nullable=False),
        sa.Column("stage", sa.String(64)),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("enqueued_at", TS),
        sa.Column("started_at", TS),
        sa.Column("finished_at", TS),
        sa.Column("heartbeat_at", TS),
        sa.Column("worker", sa.String(200)),
        sa.Column("worker_pid", sa.Integer),
        sa.Column("attempts", sa.Integer, nullable=False),
        sa.Column("input_filename", sa.Text, nullable=False),
        sa.Column("input_ext", sa.String(16), nullable=False),
        sa.Column("input_size", sa.Integer, nullable=False),
        sa.Column("input_sha256", sa.String(64), nullable=False),
        sa.Column("input_key", sa.Text, nullable=False),
        sa.Column("params", sa.JSON, nullable=False),
        sa.Column("dedupe_key", sa.String(64), unique=True),
        sa.Column("result", sa.JSON),
        sa.Column("error", sa.JSON),
        sa.Column("artifacts", sa.JSON, nullable=False),
    )
    op.create_index("ix_jobs_status_kind", "jobs", ["status", "kind"])
    op.create_index("ix_jobs_created_at", "jobs", ["created_at"])
    op.create_table(
        "retarget_cache",
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("skeleton_job", sa.String(36), nullable=False, index=True),
        sa.Column("motion_job", sa.String(36), nullable=False, index=True),
        sa.Column("storage_key", sa.Text, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("size", sa.Integer, nullable=False),
        sa.Column("report", sa.JSON),
        sa.Column("created_at", TS, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("retarget_cache")
    op.drop_index("ix_jobs_created_at", "jobs")
    op.drop_index("ix_jobs_status_kind", "jobs")
    op.drop_table("jobs")
