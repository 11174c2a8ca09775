"""The one configuration class of the service (docs/service.md, "Configuration").

Every knob comes from an environment variable with the `SLOSH_` prefix and a safe
default, so that `slosh serve` works with no configuration at all and the API and
the workers read the very same values.
"""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Literal

from pydantic import Field, field_validator, model_validator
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
    max_export_values: int = Field(
        default=50_000_000,
        ge=1,
        description="Largest export of a sweep's histories (values, about 8 bytes each).",
    )
    lease_seconds: float = Field(default=30.0, gt=0, description="How long a claim lives without heartbeat.")
    heartbeat_seconds: float = Field(default=5.0, gt=0, description="Interval between lease renewals.")
    max_attempts: int = Field(
        default=3, ge=1, description="Deaths of its worker while computing a run at which the run fails."
    )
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
    run_timeout_seconds: float = Field(
        default=600.0,
        gt=0,
        description="Compute budget (CPU seconds) of one run: past it the run stops and fails (budget).",
    )
    max_body_bytes: int = Field(
        default=4_000_000,
        ge=1,
        description="Largest request body (bytes); a larger one is a 413 before any of it is parsed.",
    )
    max_expansion_values: int = Field(
        default=20_000_000,
        ge=1,
        description="Largest expansion of one sweep (its scenario documents x their JSON values, estimated"
        " from the request); above it POST is a 413 before any run is made.",
    )
    max_sweep_bytes: int = Field(
        default=8_000_000_000,
        ge=1,
        description="Largest estimated storage of one sweep (summaries + histories); above it POST is a 413.",
    )
    retention_days: float | None = Field(
        default=None,
        gt=0,
        description="Delete finished sweeps this many days after they finished (off: keep).",
    )
    protect_reads: bool = Field(
        default=False, description="Require the API key on every endpoint but /v1/health, reads included."
    )
    executor: Literal["local", "dask"] = Field(
        default="local",
        description="What computes the runs: local worker processes, or a Dask cluster (docs/scale-out.md);"
        " dask when SLOSH_DASK_SCHEDULER is set.",
    )
    dask_scheduler: str | None = Field(
        default=None, description="Address of the Dask scheduler (SLOSH_EXECUTOR=dask), e.g. tcp://host:8786."
    )
    dask_retries: int = Field(
        default=1,
        ge=0,
        description="Dask retries of a task that raised (not of a dead Dask worker: allowed-failures).",
    )
    dask_in_flight: int = Field(
        default=3,
        ge=1,
        description="Dask tasks in flight per thread of the cluster (SLOSH_EXECUTOR=dask): more than 2"
        " lets the scheduler queue them (docs/scale-out.md).",
    )

    @field_validator("api_key")
    @classmethod
    def _no_empty_key(cls, value: str | None) -> str | None:
        """An empty SLOSH_API_KEY is a mistake, not a wish to turn authentication off."""
        if value is not None and not value.strip():
            raise ValueError("SLOSH_API_KEY is set but empty: unset it to run without a key, or give a key")
        return value

    @model_validator(mode="before")
    @classmethod
    def _a_scheduler_means_dask(cls, data: object) -> object:
        """SLOSH_DASK_SCHEDULER alone picks the Dask executor (one variable to scale out);
        SLOSH_EXECUTOR=local beside it keeps the local workers."""
        if isinstance(data, dict) and data.get("dask_scheduler") and not data.get("executor"):
            return {**data, "executor": "dask"}
        return data

    @model_validator(mode="after")
    def _dask_needs_a_scheduler(self) -> Settings:
        """The Dask executor starts no cluster of its own: it needs the address of one."""
        if self.executor == "dask" and not (self.dask_scheduler or "").strip():
            raise ValueError(
                "SLOSH_EXECUTOR is dask but SLOSH_DASK_SCHEDULER is not set: give the scheduler's"
                " address, e.g. tcp://host:8786"
            )
        return self

    @model_validator(mode="after")
    def _protected_reads_need_a_key(self) -> Settings:
        """Protecting reads without a key would protect nothing: refuse rather than run open."""
        if self.protect_reads and not self.api_key:
            raise ValueError("SLOSH_PROTECT_READS is true but SLOSH_API_KEY is not set: give a key")
        return self


@lru_cache
def get_settings() -> Settings:
    """Settings read once per process from the environment."""
    return Settings()
