"""The registry checks both model files (``models.sidecar_hash``); a retraining run is found
again by the key of its inputs (``retrain_runs.work_key``); calibrations record when they
were retired (``damage_calibrations.retired_utc``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # SQLite rebuilds the tables (batch mode); PostgreSQL adds the columns in place.
    with op.batch_alter_table("models") as batch:
        batch.add_column(sa.Column("sidecar_hash", sa.String(length=64), nullable=True))
    with op.batch_alter_table("retrain_runs") as batch:
        batch.add_column(sa.Column("work_key", sa.String(length=64), nullable=True))
        batch.create_index("ix_retrain_runs_work_key", ["work_key"], unique=False)
    with op.batch_alter_table("damage_calibrations") as batch:
        batch.add_column(sa.Column("retired_utc", sa.DateTime(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("damage_calibrations") as batch:
        batch.drop_column("retired_utc")
    with op.batch_alter_table("retrain_runs") as batch:
        batch.drop_index("ix_retrain_runs_work_key")
        batch.drop_column("work_key")
    with op.batch_alter_table("models") as batch:
        batch.drop_column("sidecar_hash")
