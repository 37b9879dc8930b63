"""A human-judged sealed band, trial by trial (the paper's protocol on the real rig).

Sealing a cell whose task a person judges (`Task.judge == "human"`) creates its episodes held: no worker
claims them. For each trial in turn the dashboard shows the operator the next one; the operator arranges
the scene and confirms (`confirm`), which queues that trial's episode alone; the rig's worker records the
initial state (every camera's frame, both arms) before the program starts; after the trial a judge key
marks success or failure with an optional note (`judge`). One trial at a time: the next is confirmed only
once the last one has been judged.

The judge is a key of its own role that did not develop the cell: a key that authored a version of it,
ran its development, or froze it may not judge it (403). Outcomes stay sealed, to everyone, the judge
included, until every trial is judged (server/runs/visibility.released); then the band is released at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from core.blobs import FRAME_SUFFIX, FRAMES, BlobStore
from core.database import utcnow
from core.models.catalog import Cell
from core.models.programs import ProgramVersion
from core.models.runs import Episode, EpisodeState, Run
from core.models.trials import Trial, TrialState
from server.auth.service import Principal
from server.errors import Conflict, Forbidden, Invalid, NotFound
from server.runs.visibility import is_operator, visible_initial_frame

MAX_NOTE_CHARS = 2000


@dataclass(frozen=True)
class Band:
    cell: Cell
    run: Run
    trials: list[Trial]
    episodes: dict[int, Episode]  # by trial number (seed)

    @property
    def next(self) -> Trial | None:
        """The trial the operator arranges next: the first waiting one, once no trial is under way."""
        if any(t.state == TrialState.CONFIRMED for t in self.trials):
            return None
        return next((t for t in self.trials if t.state == TrialState.WAITING), None)

    @property
    def under_way(self) -> Trial | None:
        return next((t for t in self.trials if t.state == TrialState.CONFIRMED), None)

    @property
    def released(self) -> bool:
        return self.run.judged_at is not None and self.run.finished_at is not None


def open_band(session: Session, run: Run) -> None:
    """A sealed run's episodes, held, and a waiting trial for each, in band order."""
    for seed in sorted(run.seeds):
        session.add(Episode(run_id=run.id, seed=seed, state=EpisodeState.HELD))
        session.add(Trial(run_id=run.id, number=seed))
    session.flush()
    session.expire(run, ["episodes"])


def _operator(principal: Principal, cell_id: str) -> None:
    if not is_operator(principal, cell_id):
        raise NotFound(f"cell {cell_id!r} has no trials for this key")


def band(session: Session, principal: Principal, cell_id: str, *, lock: bool = False) -> Band:
    """The cell's human-judged sealed band, for an admin or a judge of the cell."""
    _operator(principal, cell_id)
    cell = session.get(Cell, cell_id)
    if cell is None:
        raise NotFound(f"cell {cell_id!r} not found")
    if cell.task.judge != "human":
        raise NotFound(f"cell {cell_id} is judged by its benchmark's predicate: it has no trials")
    query = select(Run).where(Run.cell_id == cell_id, Run.kind == "sealed")
    run = session.scalar(query.with_for_update() if lock else query)
    if run is None:
        raise NotFound(f"cell {cell_id} is not sealed yet: an admin seals it once its program is frozen")
    trials = list(session.scalars(select(Trial).where(Trial.run_id == run.id).order_by(Trial.number)))
    episodes = {e.seed: e for e in session.scalars(select(Episode).where(Episode.run_id == run.id))}
    return Band(cell, run, trials, episodes)


def _trial(found: Band, number: int) -> Trial:
    for trial in found.trials:
        if trial.number == number:
            return trial
    raise NotFound(f"cell {found.cell.id} has no trial {number}; its band is "
                   f"{found.trials[0].number}-{found.trials[-1].number}")


def initial_frame(session: Session, principal: Principal, blobs: BlobStore, cell_id: str, number: int,
                  sha256: str) -> Path:
    """The file of a frame of trial `number`'s recorded initial state, for a caller who may see it (else 404)."""
    found = band(session, principal, cell_id)
    episode = found.episodes[_trial(found, number).number]
    path = blobs.path(FRAMES, sha256, FRAME_SUFFIX)
    if not visible_initial_frame(principal, found.run, episode, sha256) or not path.exists():
        raise NotFound(f"trial {number} of {cell_id} has no initial frame {sha256[:16]}")
    return path


def confirm(session: Session, principal: Principal, cell_id: str, number: int) -> Trial:
    """The operator has arranged trial `number`'s scene: its episode is queued for the rig."""
    found = band(session, principal, cell_id, lock=True)  # the run's row lock orders concurrent confirmations
    trial = _trial(found, number)
    if trial.state != TrialState.WAITING:
        raise Conflict(f"trial {number} was confirmed already")
    if (under_way := found.under_way) is not None:
        raise Conflict(f"trial {under_way.number} is under way: it must be run and judged before the next")
    if found.next is not trial:
        raise Conflict(f"trial {found.next.number} comes first: trials run in order")
    trial.state, trial.confirmed_by_key_id, trial.confirmed_at = TrialState.CONFIRMED, principal.key_id, utcnow()
    session.execute(update(Episode).where(Episode.run_id == found.run.id, Episode.seed == number,
                                          Episode.state == EpisodeState.HELD).values(state=EpisodeState.QUEUED))
    session.flush()
    return trial


def developed_by(session: Session, cell: Cell, key_id: int) -> bool:
    """Whether a key took part in developing the cell: authored a version, ran its development, froze it."""
    if cell.frozen_by_key_id == key_id:
        return True
    authored = select(ProgramVersion.id).where(ProgramVersion.cell_id == cell.id,
                                               ProgramVersion.author_key_id == key_id)
    ran = select(Run.id).where(Run.cell_id == cell.id, Run.kind == "dev", Run.created_by_key_id == key_id)
    return session.scalar(select(or_(authored.exists(), ran.exists()))) is True


def judge(session: Session, principal: Principal, cell_id: str, number: int, success: bool,
          note: str | None = None) -> Trial:
    """A judge's verdict on a trial that has run. Written once; the last one releases the band."""
    if principal.role != "judge":
        raise Forbidden("only a judge key marks trials (an admin makes one: encore keys create --role judge "
                        "--cell CELL)")
    found = band(session, principal, cell_id, lock=True)
    if developed_by(session, found.cell, principal.key_id):
        raise Forbidden(f"this key developed or froze {cell_id}: its trials are judged by someone who did not")
    if note is not None and len(note) > MAX_NOTE_CHARS:
        raise Invalid(f"a note has at most {MAX_NOTE_CHARS} characters")
    trial = _trial(found, number)
    if trial.state == TrialState.JUDGED:
        raise Conflict(f"trial {number} was judged already")
    episode = found.episodes[number]
    if trial.state != TrialState.CONFIRMED or episode.state not in EpisodeState.FINISHED:
        raise Conflict(f"trial {number} has not run yet (its episode is {episode.state})")
    trial.state, trial.judge_key_id, trial.judged_at = TrialState.JUDGED, principal.key_id, utcnow()
    trial.success, trial.note = bool(success), (note or None)
    episode.success = bool(success)  # the result's success, as a predicate would have written it
    if all(t.state == TrialState.JUDGED for t in found.trials):
        found.run.judged_at = utcnow()
    session.flush()
    return trial
