"""Every table, imported in one place so that metadata (and Alembic) sees them all."""

from server.auth.models import ApiKey, api_key_cells
from server.catalog.models import Cell, Suite, Task
from server.database import Base
from server.programs.models import ProgramVersion
from server.runs.models import Episode, EpisodeState, Run, Worker

__all__ = [
    "ApiKey", "Base", "Cell", "Episode", "EpisodeState", "ProgramVersion", "Run", "Suite", "Task",
    "Worker", "api_key_cells",
]
