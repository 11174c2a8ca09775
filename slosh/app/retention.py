"""Retention: with SLOSH_RETENTION_DAYS set, finished sweeps older than that are deleted.

Why in the API process: it is the one process every deployment runs exactly once per
database (workers may be many, or none). The first pass runs at start, before the API
answers (so a restarted service never serves what it should have removed); then one
every `EVERY_SECONDS`, the store call in a thread so that requests go on meanwhile. A
sweep's age is counted from its `finished_at` (when its last run ended or was cancelled);
a sweep with queued or running runs is never removed. Each pass gives the space back as
DELETE does (Store.delete_finished_before).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from datetime import UTC, datetime, timedelta

from fastapi import FastAPI

from slosh.store import Store

log = logging.getLogger("slosh.app.retention")

EVERY_SECONDS = 600.0


def cutoff(days: float, now: datetime | None = None) -> str:
    """The `finished_at` before which a sweep is removed, in the store's timestamp format."""
    moment = (now or datetime.now(UTC)) - timedelta(days=days)
    return moment.isoformat(timespec="microseconds").replace("+00:00", "Z")


def prune(store: Store, days: float) -> int:
    """One retention pass: delete the sweeps that finished more than `days` ago; how many."""
    deleted = store.delete_finished_before(cutoff(days))
    if deleted:
        log.info("retention: deleted %d sweep(s) finished more than %g days ago", deleted, days)
    return deleted


async def _pass(store: Store, days: float) -> None:
    try:
        await asyncio.to_thread(prune, store, days)
    except Exception:  # a failed pass (a locked file, a full disk) must not stop the API
        log.exception("retention pass failed; the next one is in %g s", EVERY_SECONDS)


async def _periodically(store: Store, days: float, every: float) -> None:
    while True:
        await asyncio.sleep(every)
        await _pass(store, days)


@contextlib.asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    """The app's lifespan part for retention: a pass at start, then one every EVERY_SECONDS."""
    days = app.state.settings.retention_days
    if days is None:
        yield
        return
    store = app.state.store
    await _pass(store, days)
    task = asyncio.create_task(_periodically(store, days, EVERY_SECONDS))
    try:
        yield
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
