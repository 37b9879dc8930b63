"""API keys: `enc_<prefix>_<secret>`, stored as a SHA-256 of the whole key (keys are random, so a
fast hash is enough: there is no password to brute-force)."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session

from core.models.auth import ApiKey, api_key_cells
from core.models.catalog import Cell
from server.errors import Invalid, NotFound

ROLES = ("admin", "agent", "judge")  # a judge marks human-judged trials of its cells (server/trials/)


@dataclass(frozen=True)
class Principal:
    """Who is calling: an admin sees everything; an agent (or a judge) only its cells."""

    key_id: int
    role: str
    cell_ids: frozenset[str]

    @property
    def is_admin(self) -> bool:
        return self.role == "admin"

    def can_see(self, cell_id: str) -> bool:
        return self.is_admin or cell_id in self.cell_ids


def scoped(query, cell_id, principal: Principal):
    """`query` narrowed to the principal's cells by its `cell_id` column; an admin's is not narrowed."""
    return query if principal.is_admin else query.where(cell_id.in_(principal.cell_ids))


def get_in_scope(session: Session, principal: Principal, model, row_id: int, noun: str):
    """A row of a cell (`model` has a `cell_id`) by id. One outside the principal's cells is a 404 like
    one that does not exist, so an agent cannot tell another cell's rows from missing ones."""
    row = session.get(model, row_id)
    if row is None or not principal.can_see(row.cell_id):
        raise NotFound(f"{noun} {row_id} not found")
    return row


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, role: str, cell_ids: list[str], name: str = "") -> tuple[ApiKey, str]:
    if role not in ROLES:
        raise Invalid(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    if role in ("agent", "judge") and not cell_ids:
        raise Invalid(f"an {role} key needs at least one cell")
    if role == "admin" and cell_ids:
        raise Invalid("an admin key sees every cell; do not scope it")
    cells = []
    for cell_id in dict.fromkeys(cell_ids):
        cell = session.get(Cell, cell_id)
        if cell is None:
            raise NotFound(f"cell {cell_id!r} not found")
        cells.append(cell)
    prefix = secrets.token_hex(4)
    plaintext = f"enc_{prefix}_{secrets.token_urlsafe(24)}"
    key = ApiKey(prefix=prefix, secret_sha256=_digest(plaintext), role=role, name=name, cells=cells)
    session.add(key)
    session.flush()
    return key, plaintext


# One query for every request, built once: the key's columns and its cells' ids, not its cells' rows.
KEY_BY_PREFIX = select(ApiKey.id, ApiKey.role, ApiKey.secret_sha256, ApiKey.revoked_at, api_key_cells.c.cell_id) \
    .outerjoin(api_key_cells, api_key_cells.c.key_id == ApiKey.id).where(ApiKey.prefix == bindparam("prefix"))


def authenticate(session: Session, plaintext: str) -> Principal | None:
    parts = plaintext.split("_", 2)
    if len(parts) != 3 or parts[0] != "enc":
        return None
    rows = session.execute(KEY_BY_PREFIX, {"prefix": parts[1]}).all()
    if not rows or rows[0].revoked_at is not None:
        return None
    if not hmac.compare_digest(rows[0].secret_sha256, _digest(plaintext)):
        return None
    return Principal(rows[0].id, rows[0].role, frozenset(r.cell_id for r in rows if r.cell_id is not None))


def list_keys(session: Session) -> list[ApiKey]:
    return list(session.scalars(select(ApiKey).order_by(ApiKey.id)))


def has_admin(session: Session) -> bool:
    return session.scalar(select(ApiKey.id).where(ApiKey.role == "admin", ApiKey.revoked_at.is_(None)).limit(1)) is not None
