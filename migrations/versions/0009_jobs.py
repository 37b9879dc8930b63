"""jobs: demonstration ingest and analysis runs, executed by workers under leases

Revision ID: 0009
Revises: 0008
Create Date: 2027-01-20
"""
from alembic import op
import sqlalchemy as sa
from sqlalchemy.dialects import postgresql
import core.database

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def upgrade() -> None:
    op.create_table(
        'jobs',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('kind', sa.String(length=16), nullable=False),
        sa.Column('state', sa.String(length=16), nullable=False),
        sa.Column('attempt', sa.Integer(), nullable=False),
        sa.Column('lease_owner', sa.String(length=128), nullable=True),
        sa.Column('lease_expires_at', core.database.UTCDateTime(timezone=True), nullable=True),
        sa.Column('requires', sa.String(length=64), nullable=True),
        sa.Column('payload', JSON, nullable=False),
        sa.Column('result', JSON, nullable=True),
        sa.Column('error', sa.Text(), nullable=True),
        sa.Column('infra_errors', JSON, nullable=False),
        sa.Column('created_by_key_id', sa.Integer(), nullable=True),
        sa.Column('cell_id', sa.String(length=96), nullable=True),
        sa.Column('task_id', sa.String(length=64), nullable=True),
        sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
        sa.Column('started_at', core.database.UTCDateTime(timezone=True), nullable=True),
        sa.Column('finished_at', core.database.UTCDateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(['created_by_key_id'], ['api_keys.id'], ondelete='SET NULL'),
        sa.ForeignKeyConstraint(['cell_id'], ['cells.id']),
        sa.ForeignKeyConstraint(['task_id'], ['tasks.id']),
        sa.PrimaryKeyConstraint('id'),
    )
    op.create_index('ix_jobs_claim', 'jobs', ['state', 'id'], unique=False)


def downgrade() -> None:
    op.drop_index('ix_jobs_claim', table_name='jobs')
    op.drop_table('jobs')
