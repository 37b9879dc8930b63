"""Every table, imported in one place so that metadata (and Alembic) sees them all."""

from server.agents.models import AgentSession
from server.auth.models import ApiKey, api_key_cells
from server.catalog.models import Cell, Suite, Task
from server.database import Base
from server.packs.models import Demonstration, Pack, cell_packs
from server.programs.models import ProgramVersion
from server.runs.models import Episode, EpisodeState, Run, Worker

__all__ = [
    "AgentSession", "ApiKey", "Base", "Cell", "Demonstration", "Episode", "EpisodeState", "Pack", "ProgramVersion", "Run", "Suite",
    "Task", "Worker", "api_key_cells", "cell_packs",
]
