"""development budgets, success feedback and round-robin service per cell

Revision ID: 0008
Revises: 0007
Create Date: 2027-01-10

Numbered 0008 so that it does not collide with a 0007 written at the same time; whichever lands second
chains its down_revision onto the other.
"""
from alembic import op
import sqlalchemy as sa
import core.database

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.add_column(sa.Column('dev_episode_budget', sa.Integer(), server_default='100', nullable=False))
        batch_op.add_column(sa.Column('dev_version_budget', sa.Integer(), server_default='20', nullable=False))
        batch_op.add_column(sa.Column('dev_feedback', sa.Boolean(), server_default=sa.false(), nullable=False))
        batch_op.add_column(sa.Column('last_served_at', core.database.UTCDateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('cells', schema=None) as batch_op:
        batch_op.drop_column('last_served_at')
        batch_op.drop_column('dev_feedback')
        batch_op.drop_column('dev_version_budget')
        batch_op.drop_column('dev_episode_budget')
