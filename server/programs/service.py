from __future__ import annotations

import hashlib

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from sandbox import static_check
from server.auth.service import Principal, get_in_scope
from core.models.catalog import Cell
from server.catalog import development
from server.catalog.service import get_cell
from core.database import utcnow
from server.errors import Conflict, Invalid, NotFound
from server.params import MAX_INT
from core.models.programs import ProgramVersion

EXAMPLE_REF = "mw.pick-place.stock.k0@1"


def submit(session: Session, principal: Principal, cell_id: str, source: str) -> tuple[ProgramVersion, bool]:
    """Store a new version of the cell's program; returns (version, created). Identical source
    returns the existing version. A program that fails the static check is refused and not stored."""
    cell = get_cell(session, principal, cell_id)
    if cell.frozen_version_id is not None:
        raise Conflict(f"cell {cell.id} is frozen at version {cell.frozen_version_id}; it takes no new versions")
    verdict = static_check.check(source)
    if not verdict.ok:
        raise Invalid("the program was refused by the static check: " + "; ".join(map(str, verdict.violations)),
                      violations=verdict.as_dict()["violations"])
    sha256 = hashlib.sha256(source.encode()).hexdigest()
    existing = _by_hash(session, cell.id, sha256)
    if existing is not None:
        return existing, False
    development.reserve_version(session, cell.id)
    for _ in range(3):  # two concurrent submissions may race for the next number
        number = (session.scalar(select(func.max(ProgramVersion.number)).where(ProgramVersion.cell_id == cell.id)) or 0) + 1
        version = ProgramVersion(cell_id=cell.id, number=number, sha256=sha256, source=source,
                                 size=len(source.encode()), check=verdict.as_dict(), author_key_id=principal.key_id)
        try:
            with session.begin_nested():
                session.add(version)
            return version, True
        except IntegrityError:
            if (existing := _by_hash(session, cell.id, sha256)) is not None:
                return existing, False
    raise Conflict("could not allocate a version number; try again")


def _by_hash(session: Session, cell_id: str, sha256: str) -> ProgramVersion | None:
    return session.scalar(select(ProgramVersion).where(ProgramVersion.cell_id == cell_id, ProgramVersion.sha256 == sha256))


def freeze(session: Session, principal: Principal, version_id: int) -> ProgramVersion:
    """Select the version a cell will be judged by. Once frozen, a cell takes no versions or dev runs."""
    version = get_version(session, principal, version_id)
    # One conditional update: of two concurrent freezes exactly one matches the row (no read-then-write).
    frozen = session.execute(
        update(Cell).where(Cell.id == version.cell_id, Cell.frozen_version_id.is_(None))
        .values(frozen_version_id=version.id, frozen_at=utcnow(), frozen_by_key_id=principal.key_id)
    ).rowcount
    if frozen != 1:
        current = session.scalar(select(Cell.frozen_version_id).where(Cell.id == version.cell_id))
        raise Conflict(f"cell {version.cell_id} is already frozen at version {current}")
    return version


def get_version(session: Session, principal: Principal, ref: int | str) -> ProgramVersion:
    """A version by its global id (17, or "17") or by CELL@NUMBER, its number in its cell (the one
    `submit` returns and the brief uses); one outside the caller's cells is a 404 like a missing one."""
    text = str(ref)
    if text.isdigit():
        if int(text) > MAX_INT:
            raise NotFound(f"program version {text} not found")
        return get_in_scope(session, principal, ProgramVersion, int(text), "program version")
    cell_id, _, number = text.rpartition("@")
    if not cell_id or not number.isdigit() or int(number) > MAX_INT:
        raise NotFound(f"program version {text!r} not found: name it CELL@NUMBER (like {EXAMPLE_REF}) or by its id")
    cell = get_cell(session, principal, cell_id)
    version = session.scalar(select(ProgramVersion).where(ProgramVersion.cell_id == cell.id,
                                                          ProgramVersion.number == int(number)))
    if version is None:
        raise NotFound(f"cell {cell.id} has no version {number}")
    return version


def version_ref(version: ProgramVersion) -> str:
    return f"{version.cell_id}@{version.number}"


def list_versions(session: Session, principal: Principal, cell_id: str) -> list[ProgramVersion]:
    cell = get_cell(session, principal, cell_id)
    return list(session.scalars(select(ProgramVersion).where(ProgramVersion.cell_id == cell.id).order_by(ProgramVersion.number)))
