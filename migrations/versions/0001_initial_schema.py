"""initial schema

Revision ID: 0001
Revises: 
Create Date: 2026-12-12
"""
from alembic import op
import sqlalchemy as sa
import core.database
from sqlalchemy.dialects import postgresql

JSONDoc = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('api_keys',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('prefix', sa.String(length=16), nullable=False),
    sa.Column('secret_sha256', sa.String(length=64), nullable=False),
    sa.Column('role', sa.String(length=16), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.Column('revoked_at', core.database.UTCDateTime(timezone=True), nullable=True),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_api_keys')),
    sa.UniqueConstraint('prefix', name=op.f('uq_api_keys_prefix'))
    )
    op.create_table('suites',
    sa.Column('id', sa.String(length=64), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('backend', sa.String(length=32), nullable=False),
    sa.Column('description', sa.Text(), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_suites'))
    )
    op.create_table('tasks',
    sa.Column('id', sa.String(length=64), nullable=False),
    sa.Column('suite_id', sa.String(length=64), nullable=False),
    sa.Column('env_name', sa.String(length=128), nullable=False),
    sa.Column('intent', sa.Text(), nullable=False),
    sa.Column('horizon', sa.Integer(), nullable=False),
    sa.Column('cameras', JSONDoc, nullable=False),
    sa.Column('notes', sa.Text(), nullable=False),
    sa.ForeignKeyConstraint(['suite_id'], ['suites.id'], name=op.f('fk_tasks_suite_id_suites')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_tasks'))
    )
    op.create_table('cells',
    sa.Column('id', sa.String(length=96), nullable=False),
    sa.Column('task_id', sa.String(length=64), nullable=False),
    sa.Column('axis', sa.String(length=16), nullable=False),
    sa.Column('arm', sa.String(length=16), nullable=False),
    sa.Column('intent', sa.Text(), nullable=False),
    sa.Column('scene', JSONDoc, nullable=False),
    sa.Column('dev_seed_lo', sa.Integer(), nullable=False),
    sa.Column('dev_seed_hi', sa.Integer(), nullable=False),
    sa.Column('sealed_seed_lo', sa.Integer(), nullable=False),
    sa.Column('sealed_seed_hi', sa.Integer(), nullable=False),
    sa.Column('budgets', JSONDoc, nullable=False),
    sa.Column('frozen_version_id', sa.Integer(), nullable=True),
    sa.Column('frozen_at', core.database.UTCDateTime(timezone=True), nullable=True),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['task_id'], ['tasks.id'], name=op.f('fk_cells_task_id_tasks')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_cells'))
    )
    op.create_table('api_key_cells',
    sa.Column('key_id', sa.Integer(), nullable=False),
    sa.Column('cell_id', sa.String(length=96), nullable=False),
    sa.ForeignKeyConstraint(['cell_id'], ['cells.id'], name=op.f('fk_api_key_cells_cell_id_cells'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['key_id'], ['api_keys.id'], name=op.f('fk_api_key_cells_key_id_api_keys'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('key_id', 'cell_id', name=op.f('pk_api_key_cells'))
    )
    op.create_table('program_versions',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('cell_id', sa.String(length=96), nullable=False),
    sa.Column('number', sa.Integer(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('source', sa.Text(), nullable=False),
    sa.Column('size', sa.Integer(), nullable=False),
    sa.Column('check', JSONDoc, nullable=False),
    sa.Column('author_key_id', sa.Integer(), nullable=True),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['author_key_id'], ['api_keys.id'], name=op.f('fk_program_versions_author_key_id_api_keys'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['cell_id'], ['cells.id'], name=op.f('fk_program_versions_cell_id_cells')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_program_versions')),
    sa.UniqueConstraint('cell_id', 'number', name=op.f('uq_program_versions_cell_id_number')),
    sa.UniqueConstraint('cell_id', 'sha256', name=op.f('uq_program_versions_cell_id_sha256'))
    )
    with op.batch_alter_table('program_versions', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_program_versions_cell_id'), ['cell_id'], unique=False)
    # cells <-> program_versions reference each other: the freeze pointer is added once both exist.
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.create_foreign_key(
            'fk_cells_frozen_version_id_program_versions', 'program_versions', ['frozen_version_id'], ['id']
        )

    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('cell_id', sa.String(length=96), nullable=False),
    sa.Column('version_id', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('seeds', JSONDoc, nullable=False),
    sa.Column('created_by_key_id', sa.Integer(), nullable=True),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.Column('finished_at', core.database.UTCDateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['cell_id'], ['cells.id'], name=op.f('fk_runs_cell_id_cells')),
    sa.ForeignKeyConstraint(['created_by_key_id'], ['api_keys.id'], name=op.f('fk_runs_created_by_key_id_api_keys'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['version_id'], ['program_versions.id'], name=op.f('fk_runs_version_id_program_versions')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_runs'))
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_runs_cell_id'), ['cell_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_version_id'), ['version_id'], unique=False)

    op.create_table('episodes',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('seed', sa.Integer(), nullable=False),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('attempt', sa.Integer(), nullable=False),
    sa.Column('lease_owner', sa.String(length=128), nullable=True),
    sa.Column('lease_expires_at', core.database.UTCDateTime(timezone=True), nullable=True),
    sa.Column('infra_errors', JSONDoc, nullable=False),
    sa.Column('success', sa.Boolean(), nullable=True),
    sa.Column('exit_reason', sa.String(length=64), nullable=True),
    sa.Column('steps', sa.Integer(), nullable=True),
    sa.Column('sim_time', sa.Double(), nullable=True),
    sa.Column('wall_time', sa.Double(), nullable=True),
    sa.Column('calls', JSONDoc, nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('output', sa.Text(), nullable=True),
    sa.Column('trace', JSONDoc, nullable=True),
    sa.Column('environment', JSONDoc, nullable=True),
    sa.Column('finished_at', core.database.UTCDateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], name=op.f('fk_episodes_run_id_runs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_episodes')),
    sa.UniqueConstraint('run_id', 'seed', name=op.f('uq_episodes_run_id_seed'))
    )
    with op.batch_alter_table('episodes', schema=None) as batch_op:
        batch_op.create_index('ix_episodes_claim', ['state', 'id'], unique=False)

    op.create_table('workers',
    sa.Column('id', sa.String(length=128), nullable=False),
    sa.Column('host', sa.String(length=255), nullable=False),
    sa.Column('pid', sa.Integer(), nullable=False),
    sa.Column('started_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.Column('heartbeat_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.Column('episode_id', sa.Integer(), nullable=True),
    sa.Column('info', JSONDoc, nullable=False),
    sa.ForeignKeyConstraint(['episode_id'], ['episodes.id'], name=op.f('fk_workers_episode_id_episodes'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_workers'))
    )


def downgrade() -> None:
    op.drop_table('workers')
    with op.batch_alter_table('episodes', schema=None) as batch_op:
        batch_op.drop_index('ix_episodes_claim')

    op.drop_table('episodes')
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_runs_version_id'))
        batch_op.drop_index(batch_op.f('ix_runs_cell_id'))

    op.drop_table('runs')
    with op.batch_alter_table('program_versions', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_program_versions_cell_id'))
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.drop_constraint('fk_cells_frozen_version_id_program_versions', type_='foreignkey')

    op.drop_table('program_versions')
    op.drop_table('api_key_cells')
    op.drop_table('cells')
    op.drop_table('tasks')
    op.drop_table('suites')
    op.drop_table('api_keys')
