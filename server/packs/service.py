"""Demonstrations in, packs out: ingest an uploaded file, distill each demonstration in every variant,
store the packs content-addressed, and attach them to the cells whose arm calls for them."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from server.auth.service import Principal
from core.blobs import BlobStore
from server.catalog import builtin
from core.models.catalog import Cell, Task
from server.catalog.service import get_cell, get_task
from server.errors import Invalid, NotFound
from core.models.packs import Demonstration, Pack, cell_packs
from worker.distill import BUILDER_VERSION
from worker.distill.pack import build_variants
from worker.distill.reader import DemoFileError, read

PACKS, DEMOS = "packs", "demos"


def ingest(session: Session, blobs: BlobStore, task_id: str, upload: Path, file_sha256: str) -> list[Demonstration]:
    """Read, distill and store an uploaded demonstration file. Nothing is stored if it is refused."""
    task = get_task(session, task_id)
    demo_file = _read(task, upload)
    renderer = _renderer(task, demo_file)
    try:  # every pack is built before anything is stored
        built = [(demo, _distill(demo_file, demo, task.intent, renderer)) for demo in demo_file.demos]
    finally:
        if renderer is not None:
            renderer.close()
    demonstrations = [_store(session, blobs, task, demo, packs, file_sha256) for demo, packs in built]
    blobs.adopt(DEMOS, upload, file_sha256, ".hdf5")
    session.flush()
    attach(session, task.id)
    return demonstrations


def _read(task: Task, upload: Path):
    try:
        demo_file = read(upload, backend=task.suite.backend)
    except DemoFileError as exc:
        raise Invalid(f"not a usable demonstration file: {exc}") from None
    allowed = {task.env_name} | {a.env_name for t in builtin.TASKS if t.id == task.id for a in t.axes.values()
                                 if a.env_name}
    if demo_file.env_name and demo_file.env_name not in allowed:
        raise Invalid(f"the file records environment {demo_file.env_name!r}, but task {task.id} is {task.env_name!r}")
    return demo_file


def _renderer(task: Task, demo_file):
    from worker.distill.render import StateRenderer, needs_replay

    if not any(needs_replay(demo) for demo in demo_file.demos):
        return None

    return StateRenderer(task.suite.backend, task.env_name)


def _distill(demo_file, demo, intent: str, renderer):
    try:
        return build_variants(demo_file, demo, intent=intent, renderer=renderer)
    except ValueError as exc:  # a demonstration the distiller cannot make a valid pack of
        raise Invalid(f"{demo.key}: {exc}") from None


def _store(session, blobs, task, demo, packs, file_sha256) -> Demonstration:
    existing = session.scalar(select(Demonstration).where(Demonstration.file_sha256 == file_sha256,
                                                          Demonstration.demo_key == demo.key))
    if existing is not None:
        return existing
    row = Demonstration(task_id=task.id, file_sha256=file_sha256, demo_key=demo.key, steps=demo.length,
                        has_images=bool(demo.images))
    session.add(row)
    for pack in packs:
        blobs.put(PACKS, pack.archive, ".zip")
        row.packs.append(Pack(sha256=pack.sha256, variant=pack.variant, builder=BUILDER_VERSION,
                              size=len(pack.archive)))
    return row


def attach(session: Session, task_id: str) -> list[str]:
    """Give every cell drawing on this task its first K packs of the arm's variant (never removing any)."""
    updated = []
    for cell in session.scalars(select(Cell)):
        if task_id not in (cell.demo_tasks or []):
            continue
        count, variant = builtin.ARMS.get(cell.arm, (0, None))
        have = {pack.id for _, pack in packs_of(session, cell.id)}
        position = len(have)
        for source in cell.demo_tasks:
            demos = session.scalars(select(Demonstration).where(Demonstration.task_id == source)
                                    .order_by(Demonstration.id).limit(count))
            for demo in demos:
                pack = next((p for p in demo.packs if p.variant == variant and p.builder == BUILDER_VERSION), None)
                if pack is not None and pack.id not in have:
                    session.execute(insert(cell_packs).values(cell_id=cell.id, pack_id=pack.id, position=position))
                    have.add(pack.id)
                    position += 1
                    updated.append(cell.id)
    return sorted(set(updated))


def packs_of(session: Session, cell_id: str) -> list[tuple[int, Pack]]:
    rows = session.execute(select(cell_packs.c.position, Pack).join(Pack, Pack.id == cell_packs.c.pack_id)
                           .where(cell_packs.c.cell_id == cell_id).order_by(cell_packs.c.position))
    return [(position, pack) for position, pack in rows]


def cell_packs_for(session: Session, principal: Principal, cell_id: str) -> list[tuple[int, Pack]]:
    return packs_of(session, get_cell(session, principal, cell_id).id)


def pack_for(session: Session, principal: Principal, cell_id: str, sha256: str) -> Pack:
    for _, pack in cell_packs_for(session, principal, cell_id):
        if pack.sha256 == sha256:
            return pack
    raise NotFound(f"cell {cell_id!r} has no pack {sha256[:16]}")


def pack_file(blobs: BlobStore, pack: Pack, path: str) -> bytes:
    with zipfile.ZipFile(blobs.path(PACKS, pack.sha256, ".zip")) as archive:
        try:
            return archive.read(path)
        except KeyError:
            raise NotFound(f"pack {pack.sha256[:16]} has no file {path!r}") from None


def cell_archive(blobs: BlobStore, cell_id: str, packs: list[tuple[int, Pack]]) -> bytes:
    """Every pack of a cell unpacked under pack_<position>/, with a manifest (deterministic bytes)."""
    buffer = io.BytesIO()
    entries = []
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as out:
        for position, pack in packs:
            with zipfile.ZipFile(blobs.path(PACKS, pack.sha256, ".zip")) as archive:
                for name in sorted(archive.namelist()):
                    _write(out, f"pack_{position}/{name}", archive.read(name))
            entries.append({"directory": f"pack_{position}", "sha256": pack.sha256, "variant": pack.variant,
                            "steps": pack.demonstration.steps})
        _write(out, "manifest.json", json.dumps({"cell": cell_id, "packs": entries}, indent=1, sort_keys=True).encode())
    return buffer.getvalue()


def _write(archive: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = 0o644 << 16
    archive.writestr(info, data)


def analyze(session: Session, principal: Principal, blobs: BlobStore, cell_id: str, code: str, zygote):
    """Run the caller's analysis code, jailed, with the cell's packs as a read-only working directory."""
    from worker.analysis import run, workspace

    packs = cell_packs_for(session, principal, cell_id)
    key = hashlib.sha256("".join(p.sha256 for _, p in packs).encode()).hexdigest()[:24]
    directory = workspace([(position, blobs.path(PACKS, p.sha256, ".zip")) for position, p in packs], key)
    return run(zygote, code, directory)


def list_demonstrations(session: Session, task_id: str) -> list[Demonstration]:
    get_task(session, task_id)
    return list(session.scalars(select(Demonstration).where(Demonstration.task_id == task_id).order_by(Demonstration.id)))
