"""The one configuration class of the service (api.md, "Operations").

Every knob comes from an environment variable with the `SLOSH_` prefix and a safe
default, so that `slosh serve` works with no configuration at all and the API and
the workers read the very same values.
"""

from __future__ import annotations

import os
from functools import lru_cache

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


def _cores() -> int:
    return os.cpu_count() or 1


class Settings(BaseSettings):
    """Service settings; see docs/service.md for the table."""

    model_config = SettingsConfigDict(env_prefix="SLOSH_", extra="ignore")

    db: str = Field(default="slosh.db", description="SQLite database file.")
    workers: int = Field(default_factory=_cores, ge=0, description="Worker processes.")
    host: str = Field(default="127.0.0.1", description="Address the API listens on.")
    port: int = Field(default=8000, ge=0, le=65535, description="Port the API listens on.")
    api_key: str | None = Field(default=None, description="Bearer key for mutating endpoints.")
    max_runs_per_sweep: int = Field(default=20000, ge=1, description="Largest grid (runs) accepted.")
    max_history_points: int = Field(default=200000, ge=1, description="Largest history response (values).")
    lease_seconds: float = Field(default=30.0, gt=0, description="How long a claim lives without heartbeat.")
    heartbeat_seconds: float = Field(default=5.0, gt=0, description="Interval between lease renewals.")
    max_attempts: int = Field(default=3, ge=1, description="Claims of a run before it fails for good.")
    poll_seconds: float = Field(default=0.25, gt=0, description="Idle worker polling interval.")
    shutdown_grace_seconds: float = Field(
        default=20.0,
        ge=0,
        description="On SIGTERM, how long a worker may finish its run before releasing it.",
    )
    claim_batch: int = Field(
        default=8, ge=1, description="Runs a worker claims (and stores) per transaction."
    )
    flush_seconds: float = Field(
        default=1.0, gt=0, description="Longest a finished result waits in a worker before it is stored."
    )
    plot_max_runs: int = Field(
        default=200, ge=1, description="Most runs one plot overlays (max_runs= may ask for fewer)."
    )
    log_level: str = Field(default="info", description="Logging level.")


@lru_cache
def get_settings() -> Settings:
    """Settings read once per process from the environment."""
    return Settings()
