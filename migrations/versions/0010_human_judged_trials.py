"""human-judged sealed bands (the rig): tasks.judge, cells.frozen_by_key_id, runs.judged_at, trials

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-14
"""
from alembic import op
import sqlalchemy as sa
import core.database

revision = '0010'
down_revision = '0009'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('tasks') as batch:
        batch.add_column(sa.Column('judge', sa.String(length=16), server_default='predicate', nullable=False))
    with op.batch_alter_table('cells') as batch:
        batch.add_column(sa.Column('frozen_by_key_id', sa.Integer(), nullable=True))
        batch.create_foreign_key('fk_cells_frozen_by_key_id_api_keys', 'api_keys', ['frozen_by_key_id'], ['id'],
                                 ondelete='SET NULL')
    with op.batch_alter_table('runs') as batch:
        batch.add_column(sa.Column('judged_at', core.database.UTCDateTime(timezone=True), nullable=True))
    op.create_table(
        'trials',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('run_id', sa.Integer(), nullable=False),
        sa.Column('number', sa.Integer(), nullable=False),
        sa.Column('state', sa.String(length=16), nullable=False),
        sa.Column('confirmed_by_key_id', sa.Integer(), nullable=True),
        sa.Column('confirmed_at', core.database.UTCDateTime(timezone=True), nullable=True),
        sa.Column('judge_key_id', sa.Integer(), nullable=True),
        sa.Column('judged_at', core.database.UTCDateTime(timezone=True), nullable=True),
        sa.Column('success', sa.Boolean(), nullable=True),
        sa.Column('note', sa.Text(), nullable=True),
        sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
        sa.ForeignKeyConstraint(['confirmed_by_key_id'], ['api_keys.id'], ondelete='SET NULL'),
        sa.ForeignKeyConstraint(['judge_key_id'], ['api_keys.id'], ondelete='SET NULL'),
        sa.PrimaryKeyConstraint('id'),
        sa.UniqueConstraint('run_id', 'number'),
    )
    op.create_index('ix_trials_run_id', 'trials', ['run_id'], unique=False)


def downgrade() -> None:
    op.drop_index('ix_trials_run_id', table_name='trials')
    op.drop_table('trials')
    with op.batch_alter_table('runs') as batch:
        batch.drop_column('judged_at')
    with op.batch_alter_table('cells') as batch:
        batch.drop_constraint('fk_cells_frozen_by_key_id_api_keys', type_='foreignkey')
        batch.drop_column('frozen_by_key_id')
    with op.batch_alter_table('tasks') as batch:
        batch.drop_column('judge')
