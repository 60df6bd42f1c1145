"""Live recording sessions: a demonstration captured on a robot's hand-held probe, kept or discarded.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 04:15:28.764579
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "recording_sessions",
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("patient_id", sa.Uuid(), nullable=False),
        sa.Column("robot", sa.String(length=64), nullable=False),
        sa.Column("scenario", sa.String(length=32), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("quality", sa.JSON(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("demonstration_id", sa.Uuid(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("created_by_id", sa.Uuid(), nullable=False),
        sa.Column("stopped_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "status IN ('running', 'stopped', 'kept', 'discarded', 'failed')",
            name=op.f("ck_recording_sessions_status"),
        ),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["users.id"],
            name=op.f("fk_recording_sessions_created_by_id_users"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["demonstration_id"],
            ["demonstrations.id"],
            name=op.f("fk_recording_sessions_demonstration_id_demonstrations"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["patient_id"],
            ["patients.id"],
            name=op.f("fk_recording_sessions_patient_id_patients"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_recording_sessions")),
    )
    with op.batch_alter_table("recording_sessions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_recording_sessions_patient_id"), ["patient_id"], unique=False)
        batch_op.create_index("ix_recording_sessions_robot_status", ["robot", "status"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("recording_sessions", schema=None) as batch_op:
        batch_op.drop_index("ix_recording_sessions_robot_status")
        batch_op.drop_index(batch_op.f("ix_recording_sessions_patient_id"))
    op.drop_table("recording_sessions")
