"""Every table, imported in one place so that metadata (and Alembic) sees them all."""

from core.models.agents import AgentSession
from core.models.auth import ApiKey, api_key_cells
from core.models.catalog import Cell, Suite, Task
from core.database import Base
from core.models.jobs import Job, JobKind, JobState
from core.models.packs import Demonstration, Pack, cell_packs
from core.models.programs import ProgramVersion
from core.models.runs import Episode, EpisodeState, Run, Worker
from core.models.trials import Trial, TrialState

__all__ = [
    "AgentSession", "ApiKey", "Base", "Cell", "Demonstration", "Episode", "EpisodeState", "Job", "JobKind", "JobState",
    "Pack", "ProgramVersion", "Run", "Suite", "Task", "Trial", "TrialState", "Worker", "api_key_cells",
    "cell_packs",
]
