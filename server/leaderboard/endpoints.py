from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from server.dependencies import PrincipalDep, SessionDep
from server.leaderboard import service
from server.openapi import errors
from server.routing import OneThreadRoute

router = APIRouter(tags=["leaderboard"], route_class=OneThreadRoute)


@router.get("/leaderboard", responses=errors())
def leaderboard(session: SessionDep, principal: PrincipalDep) -> dict:
    """Released sealed results, tables by suite x axis x arm, paired comparisons, development cost."""
    return service.leaderboard(session, principal)


class CSVResponse(PlainTextResponse):
    media_type = "text/csv"


@router.get("/leaderboard.csv", response_class=CSVResponse, responses=errors())
def leaderboard_csv(session: SessionDep, principal: PrincipalDep):
    return CSVResponse(service.csv_text(session, principal),
                             headers={"Content-Disposition": 'attachment; filename="leaderboard.csv"'})
