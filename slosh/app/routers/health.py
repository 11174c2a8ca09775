"""GET /v1/health."""

from __future__ import annotations

from fastapi import APIRouter

import slosh

from ..deps import SettingsDep, StoreDep
from ..problems import problem_responses
from ..schemas import Health
from ..services import worker_states
from ..strict_json import StrictRoute

# The one router without ReadKey: liveness stays open under SLOSH_PROTECT_READS.
router = APIRouter(prefix="/v1", tags=["health"], route_class=StrictRoute)


@router.get("/health", response_model=Health, responses=problem_responses())
def health(store: StoreDep, settings: SettingsDep) -> dict:
    """Liveness plus what the queue and the workers are doing."""
    workers = worker_states.live_workers(store, settings)
    compute = worker_states.compute_state(workers)
    if settings.protect_reads:  # open to all: states and seconds, nothing that names a run or host
        workers = [{**w, "id": None, "host": None, "pid": None, "run_id": None} for w in workers]
    return {
        "status": "ok",
        "version": slosh.__version__,
        "schema_version": store.schema_version(),
        "compute": compute,
        "workers": len(workers),
        "worker_states": workers,
        "queue": store.queue_counts(),
    }
