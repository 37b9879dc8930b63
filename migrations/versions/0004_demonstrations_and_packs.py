"""demonstrations and packs

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-12
"""
from alembic import op
import sqlalchemy as sa
import core.database


revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('demonstrations',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('task_id', sa.String(length=64), nullable=False),
    sa.Column('file_sha256', sa.String(length=64), nullable=False),
    sa.Column('demo_key', sa.String(length=64), nullable=False),
    sa.Column('steps', sa.Integer(), nullable=False),
    sa.Column('has_images', sa.Boolean(), nullable=False),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['task_id'], ['tasks.id'], name=op.f('fk_demonstrations_task_id_tasks')),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_demonstrations')),
    sa.UniqueConstraint('file_sha256', 'demo_key', name=op.f('uq_demonstrations_file_sha256_demo_key'))
    )
    with op.batch_alter_table('demonstrations', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_demonstrations_task_id'), ['task_id'], unique=False)

    op.create_table('packs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('demonstration_id', sa.Integer(), nullable=False),
    sa.Column('variant', sa.String(length=16), nullable=False),
    sa.Column('builder', sa.String(length=64), nullable=False),
    sa.Column('size', sa.Integer(), nullable=False),
    sa.Column('created_at', core.database.UTCDateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['demonstration_id'], ['demonstrations.id'], name=op.f('fk_packs_demonstration_id_demonstrations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_packs')),
    sa.UniqueConstraint('demonstration_id', 'variant', 'builder', name=op.f('uq_packs_demonstration_id_variant_builder')),
    sa.UniqueConstraint('sha256', name=op.f('uq_packs_sha256'))
    )
    op.create_table('cell_packs',
    sa.Column('cell_id', sa.String(length=96), nullable=False),
    sa.Column('pack_id', sa.Integer(), nullable=False),
    sa.Column('position', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['cell_id'], ['cells.id'], name=op.f('fk_cell_packs_cell_id_cells'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['pack_id'], ['packs.id'], name=op.f('fk_cell_packs_pack_id_packs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('cell_id', 'pack_id', name=op.f('pk_cell_packs'))
    )


def downgrade() -> None:
    op.drop_table('cell_packs')
    op.drop_table('packs')
    with op.batch_alter_table('demonstrations', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_demonstrations_task_id'))

    op.drop_table('demonstrations')
