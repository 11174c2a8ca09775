"""What the workers are doing, for /v1/health and for the warning a sweep accepted meanwhile carries."""

from __future__ import annotations

from slosh.settings import Settings
from slosh.store import Store

COMPUTE_READY, COMPUTE_WARMING, COMPUTE_NONE = "ready", "warming", "no workers"


def live_workers(store: Store, settings: Settings) -> list[dict]:
    """The workers seen within the lease window (or three heartbeats, if longer)."""
    return store.live_workers(max(settings.lease_seconds, 3 * settings.heartbeat_seconds))


def compute_state(workers: list[dict]) -> str:
    """Whether a run queued now can start: a worker takes work ("ready"), every worker is
    still readying the fast engine ("warming"), or none is running ("no workers")."""
    if any(w["state"] != "warming" for w in workers):
        return COMPUTE_READY
    return COMPUTE_WARMING if workers else COMPUTE_NONE


def not_ready_warning(workers: list[dict]) -> str | None:
    """The line a sweep accepted while no worker takes work carries; None when one does."""
    state = compute_state(workers)
    if state == COMPUTE_READY:
        return None
    if state == COMPUTE_NONE:
        return "no worker is running: the runs wait in the queue until one starts (GET /v1/health)"
    since = min(w["started_at"] for w in workers)
    return (
        f"no worker is ready yet: {len(workers)} readying the fast engine (compiling it, or loading"
        f" numba's cache) since {since}; the runs wait in the queue (GET /v1/health)"
    )
