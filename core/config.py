"""Settings, read from ENCORE_* environment variables (flags override them in the CLI)."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from sandbox.jail import DEFAULT_MINIMUM


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="ENCORE_", extra="ignore")

    data_dir: Path = Field(default=Path(".encore"), description="blobs and the default SQLite file")
    database_url: str | None = Field(default=None, description="SQLAlchemy URL; default SQLite in data_dir")
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, description="worker loops to run")
    executor: str = Field(default="local", description="where worker loops run: local processes, or ray")
    ray_address: str | None = Field(default=None, description="a Ray cluster; unset starts a local Ray instance")
    # Worker environments of their own (worker/environments.py): LIBERO's needs robosuite 1.4.
    libero_workers: int = Field(default=0, description="LIBERO workers `encore serve` starts beside its own "
                                "(`make serve` asks for 1 where the LIBERO environment is installed)")
    libero_python: Path | None = Field(default=None, description="the LIBERO environment's interpreter "
                                       "(default: .venv-libero/bin/python at the checkout's root)")

    # Leases: a worker renews its lease while an episode runs; an expired lease is reclaimed.
    # A worker, its zygote and its programs share one CPU: a request then crosses no CPU boundary
    # (~10 us a hop instead of ~80 us on these VMs). `encore serve` gives local worker i CPU i mod n.
    cpu: int | None = None
    # Workers run at the lowest scheduling priority: where they share a machine with the server, a request
    # that wakes up takes the CPU at once. At +10 it still waited for a worker's time slice (p99 3.7 ms per
    # wakeup on this kernel, 0.2 ms at +19), several times a request: at 50 agents on two cores, status p99
    # 1.6 s with none, 0.07-0.26 s at +10, 39-56 ms at +19 (SQLite, PostgreSQL), and more episodes done.
    worker_nice: int = Field(default=19, ge=0, le=19, description="niceness a worker adds to its own (0: none)")

    # Each HTTP process has its own GIL: one process at half a core's work (50 agents polling) queues its
    # requests behind each other; two halve that (bench/load.py: status p99 310 -> 80 ms on two cores).
    http_processes: int = Field(default_factory=lambda: min(2, os.cpu_count() or 1), ge=1, le=64,
                                description="processes serving HTTP, sharing one socket")
    # Requests do their database work on threads; at most this many hold a session at once (the rest
    # wait for one without holding a thread), and the server's connection pool is this size (shared
    # among the HTTP processes).
    http_threads: int = Field(default=40, ge=1, le=1000, description="requests served at once with a database "
                              "session (threads, and connections in the server's pool)")

    max_upload_bytes: int = 1 << 30  # demonstration files
    episode_media: bool = True  # record each episode's video and captured frames
    # On start, `encore serve` queues a record job for every built-in task whose cells draw on demonstrations
    # and that has none yet: its workers record the scripted demonstrations and build the packs.
    builtin_demos: bool = True
    agent_concurrency: int = 2  # agent sessions run at once by `encore serve`

    lease_seconds: float = 60.0
    max_attempts: int = 3
    poll_seconds: float = 0.25

    # Sealed evaluation refuses a jail that lacks any of these layers, unless an admin sets
    # ENCORE_JAIL_ALLOW_WEAKER=true. Development runs record their profile either way.
    jail_minimum: Annotated[list[str], NoDecode] = Field(default_factory=lambda: list(DEFAULT_MINIMUM))
    jail_allow_weaker: bool = False

    @field_validator("jail_minimum", mode="before")
    @classmethod
    def _comma_separated(cls, value):
        return [v.strip() for v in value.split(",") if v.strip()] if isinstance(value, str) else value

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
