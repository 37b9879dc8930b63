"""Trial views: what the operator and the judge see. A trial's verdict is shown once the band is released."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, Field

from server.auth.service import Principal
from server.runs.visibility import initial_state, shows_initial_state
from server.trials.service import MAX_NOTE_CHARS, Band


class JudgmentIn(BaseModel):
    success: bool = Field(description="whether the trial achieved the task, as the judge saw it")
    note: Annotated[str, Field(max_length=MAX_NOTE_CHARS)] | None = None


class InitialFrameOut(BaseModel):
    camera: str
    frame: str | None = Field(default=None, description="the frame's sha256 (JPEG, RGB); none where no media store was set")
    url: str | None = Field(default=None, description="where the operator fetches it (the API path)")
    shape: list[int] | None = None
    K: list | None = Field(default=None, description="the camera's intrinsics")
    T_base_cam: list | None = Field(default=None, description="the camera's extrinsics (the calibration file's)")


class InitialStateOut(BaseModel):
    arms: dict = Field(description="each arm's state: joints, eef_pos, eef_rotvec, jaw_width")
    frames: list[InitialFrameOut]


class TrialOut(BaseModel):
    number: int = Field(description="the trial's number in the band (its episode's seed)")
    state: str = Field(description="waiting (for the operator), confirmed (queued, running, or run and waiting "
                                   "for the judge), judged")
    episode_state: str
    confirmed_at: datetime | None = None
    judged_at: datetime | None = None
    success: bool | None = Field(default=None, description="the judge's verdict, once the band is released")
    note: str | None = Field(default=None, description="the judge's note, once the band is released")
    initial_state: InitialStateOut | None = Field(
        default=None, description="what the harness recorded before the program started (once the trial has run)")


class BandOut(BaseModel):
    cell: str
    run: int
    size: int
    next: int | None = Field(description="the trial the operator arranges next (none while one is under way)")
    under_way: int | None
    judged: int
    released: bool
    trials: list[TrialOut]


def initial_state_out(cell_id: str, number: int, state: dict | None) -> InitialStateOut | None:
    if state is None:
        return None
    frames = [InitialFrameOut(camera=camera, frame=f.get("frame"), shape=f.get("shape"), K=f.get("K"),
                              T_base_cam=f.get("T_base_cam"),
                              url=f"/api/v1/cells/{cell_id}/trials/{number}/frames/{f['frame']}" if f.get("frame") else None)
              for camera, f in sorted((state.get("frames") or {}).items())]
    return InitialStateOut(arms=state.get("arms") or {}, frames=frames)


def band_out(found: Band, principal: Principal) -> BandOut:
    shown, recorded = found.released, shows_initial_state(principal, found.run)
    trials = [TrialOut(number=t.number, state=t.state, episode_state=found.episodes[t.number].state,
                       confirmed_at=t.confirmed_at, judged_at=t.judged_at, success=t.success if shown else None,
                       note=t.note if shown else None,
                       initial_state=initial_state_out(found.cell.id, t.number, initial_state(found.episodes[t.number]))
                       if recorded else None) for t in found.trials]
    return BandOut(cell=found.cell.id, run=found.run.id, size=len(trials),
                   next=found.next.number if found.next else None,
                   under_way=found.under_way.number if found.under_way else None,
                   judged=sum(t.state == "judged" for t in found.trials), released=shown, trials=trials)
