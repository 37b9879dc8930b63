from __future__ import annotations

import random

from sqlalchemy import bindparam, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer, joinedload, lazyload, selectinload

from server.auth.service import Principal, get_in_scope, scoped
from server.catalog import development
from core.models.catalog import Cell
from core.models.programs import ProgramVersion
from server.errors import Conflict, Invalid, NotFound
from server.programs.service import get_version
from server.trials import service as trials
from core.models.runs import ONE_SEALED_RUN_PER_CELL, Episode, Run

MAX_SEEDS_PER_RUN = 100


def parse_seeds(spec: str | list[int] | None, band: range) -> list[int]:
    """Seeds from a list or a string like "51-55,60"; None means the whole band. All must lie in it."""
    if spec is None:
        return list(band)
    seeds = _expand(spec) if isinstance(spec, str) else list(spec)
    if not seeds:
        raise Invalid("no seeds given")
    if len(seeds) > MAX_SEEDS_PER_RUN:
        raise Invalid(f"at most {MAX_SEEDS_PER_RUN} seeds per run")
    outside = sorted({s for s in seeds if s not in band})
    if outside:
        raise Invalid(f"seeds {_compact(outside)} are outside the development band {band.start}-{band.stop - 1}")
    return sorted(set(seeds))


def count_seeds(spec: str | list[int]) -> int:
    """How many seeds a spec names (band checks are the server's when the run is made)."""
    return len(set(_expand(spec) if isinstance(spec, str) else spec))


def _expand(text: str) -> list[int]:
    seeds = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise Invalid(f"cannot read seeds {text!r}: write them like 51-55,60") from None
        if last < first or last - first >= MAX_SEEDS_PER_RUN:
            raise Invalid(f"bad seed range {part!r}")
        seeds.extend(range(first, last + 1))
    return seeds


def _compact(seeds: list[int]) -> str:
    return ", ".join(map(str, seeds[:10])) + (" ..." if len(seeds) > 10 else "")


def create_dev_run(session: Session, principal: Principal, version: int | str, seeds: str | list[int] | None) -> Run:
    """Queue a development run of a version (its id or CELL@NUMBER), within the cell's budget."""
    version = get_version(session, principal, version)
    cell = session.get(Cell, version.cell_id)
    if cell.frozen_version_id is not None:
        raise Conflict(f"cell {cell.id} is frozen; development runs are closed")
    chosen = parse_seeds(seeds, cell.dev_seeds)
    development.reserve_episodes(session, cell.id, len(chosen))
    run = Run(cell_id=cell.id, version_id=version.id, kind="dev", seeds=chosen, created_by_key_id=principal.key_id)
    run.episodes = [Episode(seed=s) for s in chosen]
    session.add(run)
    session.flush()
    return run


def create_sealed_run(session: Session, principal: Principal, cell_id: str) -> Run:
    """The frozen program on every seed of the cell's sealed band, once (the database's unique index
    on sealed runs decides between concurrent seals). Its episodes are claimed in a random order."""
    cell = session.get(Cell, cell_id) if principal.is_admin else None
    if cell is None:
        raise NotFound(f"cell {cell_id!r} not found")
    if cell.frozen_version_id is None:
        raise Conflict(f"cell {cell.id} has no frozen version yet: an agent must freeze one first")
    existing = session.scalar(select(Run.id).where(Run.cell_id == cell.id, Run.kind == "sealed"))
    if existing is not None:
        raise Conflict(f"cell {cell.id} was already sealed (run {existing}); a cell is evaluated once")
    seeds = list(cell.sealed_seeds)
    if set(seeds) & set(cell.dev_seeds):
        raise Conflict(f"cell {cell.id}: the sealed band overlaps the development band")
    run = Run(cell_id=cell.id, version_id=cell.frozen_version_id, kind="sealed", seeds=seeds,
              created_by_key_id=principal.key_id)
    try:
        session.add(run)
        session.flush()
    except IntegrityError as exc:  # a concurrent seal won (the transaction is over: touch no rows now)
        if ONE_SEALED_RUN_PER_CELL not in str(exc.orig) and "runs.cell_id" not in str(exc.orig):
            raise
        raise Conflict(f"cell {cell_id} was already sealed; a cell is evaluated once") from None
    if cell.task.judge == "human":  # trial by trial, as its operator confirms each scene (server/trials/)
        trials.open_band(session, run)
        return run
    # Workers claim by episode id: ids in a secret random order keep which seed runs when (and so each
    # seed's duration) unknowable while the band is sealed.
    order = list(seeds)
    random.SystemRandom().shuffle(order)
    for seed in order:
        session.add(Episode(run_id=run.id, seed=seed))
        session.flush()  # one row at a time: the ids follow this order on every database
    session.expire(run, ["episodes"])
    return run


# What a run's view leaves out of its episodes (visibility._summary): a poll of the run's status would
# otherwise read and decode every episode's trace and output each time (4x the CPU for 500-call traces).
EPISODE_DETAIL = (Episode.trace, Episode.output, Episode.environment, Episode.timing)


def summarized_episodes(loader=selectinload):
    """A run's episodes loaded by `loader` without EPISODE_DETAIL: what its view and the leaderboard read."""
    return loader(Run.episodes).options(*map(defer, EPISODE_DETAIL))


def _run_views(episodes_loader) -> tuple:
    """What a run's view reads (visibility.visible_run): its episodes' summaries, its version's number (the
    view's version_ref, not the source) and its cell's feedback flag."""
    return (summarized_episodes(episodes_loader),
            joinedload(Run.version).load_only(ProgramVersion.number),
            joinedload(Run.cell).load_only(Cell.dev_feedback))


# The two reads an agent polls, built once: building a statement with its loader options took a sixth of
# a status read's CPU. A run's status is one query.
RUN_SUMMARY = select(Run).where(Run.id == bindparam("run_id")).options(*_run_views(joinedload))
# An episode with its run and the run's cell (task and suite joined with it, for `released`) in one query,
# not its run's other episodes, which loading a Run otherwise brings in full (Run.episodes, selectin).
EPISODE_WITH_RUN = select(Episode).where(Episode.run_id == bindparam("run_id"), Episode.seed == bindparam("seed")) \
    .options(joinedload(Episode.run).options(lazyload(Run.episodes), joinedload(Run.cell)))


def get_run(session: Session, principal: Principal, run_id: int, *, summary: bool = False) -> Run:
    """The run; with `summary`, its episodes without EPISODE_DETAIL (for its view, not an episode's)."""
    # Loaded here, then found in the session by get_in_scope's scope check (held: the session's map is weak).
    loaded = session.scalars(RUN_SUMMARY, {"run_id": run_id}).unique().all() if summary else None
    run = get_in_scope(session, principal, Run, run_id, "run")
    del loaded
    return run


def list_runs(session: Session, principal: Principal, cell_id: str | None = None, limit: int = 50) -> list[Run]:
    # A list of runs in two queries (its episodes by selectin), whatever its length: left to the
    # relationships, 50 runs read every episode's trace and output and each version apart (112 ms of CPU
    # for 42 runs of three 100-call episodes).
    query = select(Run).options(*_run_views(selectinload)).order_by(Run.id.desc()).limit(limit)
    if cell_id is not None:
        query = query.where(Run.cell_id == cell_id)
    return list(session.scalars(scoped(query, Run.cell_id, principal)))


def get_episode(session: Session, principal: Principal, run_id: int, seed: int) -> Episode:
    """The episode of the run for that seed; a run outside the caller's cells is as missing as one that is not."""
    episode = session.scalar(EPISODE_WITH_RUN, {"run_id": run_id, "seed": seed})
    if episode is None or not principal.can_see(episode.run.cell_id):
        get_run(session, principal, run_id)  # which of the two is missing: the run, or its episode
        raise NotFound(f"run {run_id} has no episode for seed {seed}")
    return episode
