"""Settings, read from ENCORE_* environment variables (flags override them in the CLI)."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="ENCORE_", extra="ignore")

    data_dir: Path = Field(default=Path(".encore"), description="blobs and the default SQLite file")
    database_url: str | None = Field(default=None, description="SQLAlchemy URL; default SQLite in data_dir")
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, description="local worker processes")

    # Leases: a worker renews its lease while an episode runs; an expired lease is reclaimed.
    lease_seconds: float = 60.0
    max_attempts: int = 3
    poll_seconds: float = 0.25

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'encore.db').resolve()}"

    def ensure_data_dir(self) -> Path:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        return self.data_dir


@lru_cache
def get_settings() -> Settings:
    return Settings()
