"""objects, task-axis env and demo sources

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12
"""
from alembic import op
import sqlalchemy as sa
from sqlalchemy.dialects import postgresql

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None

JSONDoc = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def upgrade() -> None:
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.add_column(sa.Column('env_name', sa.String(length=128), nullable=True))
        batch_op.add_column(sa.Column('demo_tasks', JSONDoc, nullable=False, server_default=sa.text("'[]'")))
    with op.batch_alter_table('tasks', schema=None) as batch_op:
        batch_op.add_column(sa.Column('objects', JSONDoc, nullable=False, server_default=sa.text("'{}'")))


def downgrade() -> None:
    with op.batch_alter_table('tasks', schema=None) as batch_op:
        batch_op.drop_column('objects')
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.drop_column('demo_tasks')
        batch_op.drop_column('env_name')
