"""Fencing on the attempt when one worker id holds a run twice: its stale attempt writes nothing.

The other fencing tests have a second worker take the run over, so a fence on (run, worker)
alone would pass them; here the same worker claims the run again at a later attempt, and
only `attempt = ?` in the fence tells its old claim from its new one.
"""

from __future__ import annotations

import time

import pytest

from slosh.store import Store
from slosh.store.queue import Claim
from tests.service_helpers import db_rows
from tests.store.test_store_queue import make_sweep, summary

LEASE = dict(lease_seconds=30.0, max_attempts=3)
RUN_ROW = "SELECT status, attempt, worker_id, executing, tries, lease_expires, error, started_at FROM runs"


def reclaimed_by_the_same_worker(store: Store, n: int = 1) -> tuple[list[Claim], list[Claim]]:
    """W claims the runs and begins the first, its leases expire, and W claims them all again."""
    make_sweep(store, n)
    stale = store.claim("W", batch=n, **LEASE)
    assert store.begin(stale[0], "W")
    assert store.requeue_expired(max_attempts=3, now=time.time() + 60) == n  # W stopped renewing
    current = store.claim("W", batch=n, **LEASE)
    assert [(c.run_seq, c.attempt) for c in current] == [(c.run_seq, 2) for c in stale]
    return stale, current


def run_row(store: Store, run_seq: int) -> tuple:
    [row] = db_rows(store.path, RUN_ROW + " WHERE seq = ?", (run_seq,))
    return row


def stored(store: Store) -> list[tuple]:
    """Every stored result and history row."""
    return db_rows(
        store.path, "SELECT run_seq, attempt FROM results UNION ALL SELECT run_seq, 0 FROM histories"
    )


STALE_WRITES = {
    "complete": lambda store, claim: store.complete(claim, "W", summary(1), b"stale history"),
    "complete_many": lambda store, claim: store.complete_many([(claim, summary(1), None)], "W")[0],
    "fail": lambda store, claim: store.fail(claim, "W", "late failure of the old attempt"),
    "release": lambda store, claim: store.release(claim, "W"),
    "begin": lambda store, claim: store.begin(claim, "W"),
}


@pytest.mark.parametrize("write", sorted(STALE_WRITES))
def test_a_workers_stale_attempt_is_fenced_off_when_it_holds_the_run_again(tmp_path, write):
    """W's write for attempt 1 is refused and changes nothing once W holds the run at attempt 2;
    its write for attempt 2 is accepted, and the one stored result is attempt 2's."""
    store = Store(str(tmp_path / "s.db"))
    [stale], [current] = reclaimed_by_the_same_worker(store)
    before = run_row(store, current.run_seq)
    assert before[:4] == ("running", 2, "W", 0)

    assert STALE_WRITES[write](store, stale) is False
    assert run_row(store, current.run_seq) == before  # still running at attempt 2, untouched
    assert stored(store) == []

    assert store.begin(current, "W")
    assert store.complete(current, "W", summary(2), None) is True
    rows = store.result_rows(store.get_sweep("s1")["seq"])
    assert [(r["attempt"], r["worker_id"], r["summary"]["closest_approach"]) for r in rows] == [(2, "W", 2.0)]
    assert run_row(store, current.run_seq)[:2] == ("succeeded", 2)


def test_a_heartbeat_for_a_stale_attempt_does_not_renew_the_lease(tmp_path):
    """Renewing (run, attempt 1) must not extend W's lease of attempt 2: the heartbeat reports the
    old attempt lost, and only a heartbeat for attempt 2 moves the expiry."""
    store = Store(str(tmp_path / "s.db"))
    [stale], [current] = reclaimed_by_the_same_worker(store)
    expiry = run_row(store, current.run_seq)[5]

    lost = store.heartbeat("W", [(stale.run_seq, stale.attempt)], lease_seconds=3600)
    assert lost == {stale.run_seq: "taken over"}
    assert run_row(store, current.run_seq)[5] == expiry

    assert store.heartbeat("W", [(current.run_seq, current.attempt)], lease_seconds=3600) == {}
    assert run_row(store, current.run_seq)[5] > expiry + 3000


def test_a_stale_previous_attempt_does_not_unmark_the_run_being_computed(tmp_path):
    """`begin(..., previous=)` with an old attempt of a run W now computes again leaves that run
    marked executing, so it is still the one charged a try if W dies."""
    store = Store(str(tmp_path / "s.db"))
    [stale_first, _], [first, second] = reclaimed_by_the_same_worker(store, n=2)
    assert store.begin(first, "W")
    assert run_row(store, first.run_seq)[3] == 1

    assert store.begin(second, "W", previous=stale_first)
    assert run_row(store, first.run_seq)[3] == 1  # attempt 1's mark is gone; attempt 2's stays
    assert store.begin(second, "W", previous=first)
    assert run_row(store, first.run_seq)[3] == 0
