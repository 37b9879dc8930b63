"""Trial views: what the operator and the judge see. A trial's verdict is shown once the band is released."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, Field

from server.trials.service import MAX_NOTE_CHARS, Band


class JudgmentIn(BaseModel):
    success: bool = Field(description="whether the trial achieved the task, as the judge saw it")
    note: Annotated[str, Field(max_length=MAX_NOTE_CHARS)] | None = None


class TrialOut(BaseModel):
    number: int = Field(description="the trial's number in the band (its episode's seed)")
    state: str = Field(description="waiting (for the operator), confirmed (queued, running, or run and waiting "
                                   "for the judge), judged")
    episode_state: str
    confirmed_at: datetime | None = None
    judged_at: datetime | None = None
    success: bool | None = Field(default=None, description="the judge's verdict, once the band is released")
    note: str | None = Field(default=None, description="the judge's note, once the band is released")


class BandOut(BaseModel):
    cell: str
    run: int
    size: int
    next: int | None = Field(description="the trial the operator arranges next (none while one is under way)")
    under_way: int | None
    judged: int
    released: bool
    trials: list[TrialOut]


def band_out(found: Band) -> BandOut:
    shown = found.released
    trials = [TrialOut(number=t.number, state=t.state, episode_state=found.episodes[t.number].state,
                       confirmed_at=t.confirmed_at, judged_at=t.judged_at, success=t.success if shown else None,
                       note=t.note if shown else None) for t in found.trials]
    return BandOut(cell=found.cell.id, run=found.run.id, size=len(trials),
                   next=found.next.number if found.next else None,
                   under_way=found.under_way.number if found.under_way else None,
                   judged=sum(t.state == "judged" for t in found.trials), released=shown, trials=trials)
