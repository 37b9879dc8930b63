"""one sealed run per cell

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-14
"""
from alembic import op
import sqlalchemy as sa

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None

SEALED = sa.text("kind = 'sealed'")


def upgrade() -> None:
    # Concurrent seals could make several sealed runs of a cell before this index existed; the first
    # is the one the leaderboard counted, so later ones (and their episodes) go.
    duplicates = ("SELECT r.id FROM runs r WHERE r.kind = 'sealed' AND r.id > "
                  "(SELECT MIN(f.id) FROM runs f WHERE f.kind = 'sealed' AND f.cell_id = r.cell_id)")
    op.execute(f"UPDATE workers SET episode_id = NULL WHERE episode_id IN "
               f"(SELECT id FROM episodes WHERE run_id IN ({duplicates}))")
    op.execute(f"DELETE FROM episodes WHERE run_id IN ({duplicates})")
    op.execute(f"DELETE FROM runs WHERE id IN (SELECT id FROM ({duplicates}) AS d)")
    op.create_index('uq_runs_one_sealed_per_cell', 'runs', ['cell_id'], unique=True,
                    sqlite_where=SEALED, postgresql_where=SEALED)


def downgrade() -> None:
    op.drop_index('uq_runs_one_sealed_per_cell', table_name='runs')
