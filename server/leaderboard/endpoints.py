from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from server.dependencies import PrincipalDep, SessionDep
from server.leaderboard import service

router = APIRouter(tags=["leaderboard"])


@router.get("/leaderboard")
def leaderboard(session: SessionDep, principal: PrincipalDep) -> dict:
    """Released sealed results, tables by suite x axis x arm, paired comparisons, development cost."""
    return service.leaderboard(session, principal)


@router.get("/leaderboard.csv", response_class=PlainTextResponse)
def leaderboard_csv(session: SessionDep, principal: PrincipalDep):
    return PlainTextResponse(service.csv_text(session, principal), media_type="text/csv",
                             headers={"Content-Disposition": 'attachment; filename="leaderboard.csv"'})
