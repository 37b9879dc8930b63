"""What a caller may see of a run and its episodes: the one place for these rules. Every route, event
stream, MCP tool (through the API) and dashboard page builds its view of a run with `visible_run` and of
an episode with `visible_episode`.

- A sealed run shows no per-episode outcome to anyone until its whole band is done; then everything.
- The benchmark's success predicate of a development episode is shown to admins, and to a cell's agents
  only where an admin turned development feedback on (`Cell.dev_feedback`, for ablations). Otherwise an
  agent sees what its program did (how it ended, steps, calls, the trace, its printed output and its own
  traceback) and nothing derived from the predicate: no success field, no success counts, and exit reasons
  only from AGENT_EXIT_REASONS (a legacy "success" ending reads "ended").
- A rig trial's initial state (every camera's frame and the arms' state, recorded before the program
  started) is shown to the cell's operators (admins and its judges) at once, and to anyone else who may
  see the run once it is released; never to an agent before that.
- Server internals are for admins: scene-camera videos, the simulator versions and jail profile, and the
  text of infrastructure failures (worker names, hosts, tracebacks of trusted code). An agent is told only
  that the worker failed.
"""

from __future__ import annotations

from server.auth.service import Principal
from core.models.catalog import Cell
from core.models.runs import Episode, EpisodeState, Run
from server.runs.schemas import EpisodeDetail, EpisodeOut, RunOut

# How an episode may end, as the program's own doing or its budgets (the worker's classification).
AGENT_EXIT_REASONS = frozenset({
    "returned", "raised", "horizon", "wall_clock", "cpu_limit", "memory_limit", "output_limit", "crashed",
    "jail_violation", "protocol_error", "refused", "infrastructure",
    "arm_fault",  # a rig's controller in an error state (a joint limit, overheating): the arms were halted
})
HIDDEN_EXIT = "ended"
INFRASTRUCTURE_NOTE = "the worker failed (not the program) on every attempt; the episode was not run to its end"


def released(run: Run) -> bool:
    """Whether per-episode outcomes of this run may be shown at all. A human-judged band (the rig's) is
    released once every trial has run and been judged."""
    if run.kind != "sealed":
        return True
    return run.finished_at is not None and (run.cell.task.judge != "human" or run.judged_at is not None)


def is_operator(principal: Principal, cell_id: str) -> bool:
    """Whether the caller runs a human-judged cell's trials: an admin, or a judge key of that cell."""
    return principal.is_admin or (principal.role == "judge" and principal.can_see(cell_id))


def shows_initial_state(principal: Principal, run: Run) -> bool:
    """Whether the caller may see the initial state the harness recorded for this run's episodes."""
    return is_operator(principal, run.cell_id) or released(run)


def initial_state(episode: Episode) -> dict | None:
    """The rig's record before the program started ({"arms": ..., "frames": {camera: {"frame": sha256, ...}}})."""
    return (episode.environment or {}).get("initial_state")


def initial_frames(episode: Episode) -> set[str]:
    frames = (initial_state(episode) or {}).get("frames") or {}
    return {f["frame"] for f in frames.values() if f.get("frame")}


def visible_initial_frame(principal: Principal, run: Run, episode: Episode, sha256: str) -> bool:
    """Whether the caller may fetch this frame of the episode's recorded initial state."""
    return shows_initial_state(principal, run) and sha256 in initial_frames(episode)


def shows_success(principal: Principal, run: Run) -> bool:
    """Whether the caller may see the benchmark's success predicate for this run's episodes."""
    if run.kind == "sealed":
        return released(run)
    return shows_dev_success(principal, run.cell)


def shows_dev_success(principal: Principal, cell: Cell) -> bool:
    """Whether the caller may see development success in this cell (and figures made from it)."""
    return principal.is_admin or bool(cell.dev_feedback)


def agent_exit_reason(reason: str | None) -> str | None:
    if reason is None or reason in AGENT_EXIT_REASONS or reason.startswith("budget:"):
        return reason
    return HIDDEN_EXIT


def visible_episode(principal: Principal, run: Run, episode: Episode) -> EpisodeDetail:
    """The episode as this caller may see it (the caller must already be allowed the run)."""
    success, admin = shows_success(principal, run), principal.is_admin
    return EpisodeDetail(
        **_summary(principal, run, episode), run=run.id, output=episode.output,
        trace=episode.trace if success else _agent_trace(episode.trace),
        environment=episode.environment if admin else None, timing=episode.timing,
        initial_state=initial_state(episode) if shows_initial_state(principal, run) else None,
        video=episode.video if admin else None, finished_at=episode.finished_at,
        infrastructure=[dict(e) for e in episode.infra_errors or []] if admin else None,
    )


def _summary(principal: Principal, run: Run, episode: Episode) -> dict:
    """The fields of EpisodeOut, the episode in its run's view: no trace, output or timings, so a run's
    status reads none of them (server/runs/service.py leaves them unloaded for a poll)."""
    success = shows_success(principal, run)
    error = episode.error
    if episode.state == EpisodeState.FAILED and not principal.is_admin:
        error = INFRASTRUCTURE_NOTE
    return dict(
        id=episode.id, seed=episode.seed, state=episode.state, attempt=episode.attempt,
        success=episode.success if success else None,
        exit_reason=episode.exit_reason if success else agent_exit_reason(episode.exit_reason), steps=episode.steps,
        sim_time=episode.sim_time, wall_time=episode.wall_time, calls=episode.calls, error=error,
        infra_errors=len(episode.infra_errors or []),
    )


def _agent_trace(trace: list | None) -> list | None:
    if not trace:
        return trace
    return [{**entry, "ended": agent_exit_reason(entry["ended"])} if "ended" in entry else entry for entry in trace]


def visible_run(principal: Principal, run: Run) -> RunOut:
    """The run as this caller may see it: a sealed run that is not done holds only how many finished."""
    counts: dict[str, int] = {}
    for e in run.episodes:
        counts[e.state] = counts.get(e.state, 0) + 1
    finished = sum(counts.get(s, 0) for s in EpisodeState.FINISHED)
    total = len(run.episodes)
    if run.finished_at is not None:
        state = "done"
    elif counts.get(EpisodeState.QUEUED, 0) == total:
        state = "queued"
    else:
        state = "running"
    shown = released(run)
    return RunOut(
        id=run.id, cell=run.cell_id, version=run.version_id, version_ref=f"{run.cell_id}@{run.version.number}",
        kind=run.kind, seeds=run.seeds, state=state,
        counts=counts if shown else {"finished": finished, "total": total}, finished=finished, total=total,
        successes=sum(bool(e.success) for e in run.episodes) if shows_success(principal, run) else None,
        created_at=run.created_at, finished_at=run.finished_at,
        episodes=[EpisodeOut(**_summary(principal, run, e)) for e in run.episodes] if shown else None,
    )


def visible_frame(principal: Principal, run: Run, episode: Episode, sha256: str) -> bool:
    """Whether the caller may fetch this captured frame: one its program's trace lists (what the program
    itself sensed), of a run whose outcomes are shown, or one of its recorded initial state to those who may
    see that. Scene-camera videos are another matter (admins)."""
    if visible_initial_frame(principal, run, episode, sha256):
        return True
    return released(run) and any(entry.get("frame") == sha256 for entry in episode.trace or [])
