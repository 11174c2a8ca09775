"""The SQLite store and queue on real database files: schema, leases, fencing, races."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
import threading
import time

import numpy as np
import pytest

from slosh.store import (
    COMPLETE_ENDINGS,
    SCHEMA_VERSION,
    TERMINATIONS,
    IdempotencyMismatchError,
    NewRun,
    Store,
    TallyCounts,
    ending,
)
from slosh.store.blobs import decode, encode
from slosh.store.schema import MIGRATIONS
from tests.service_helpers import db_rows, store_ended_early_sweep

LEASE = dict(lease_seconds=30.0, max_attempts=3)


def make_sweep(store: Store, n: int = 4, sweep_id: str = "s1", **kw) -> int:
    runs = [NewRun(i, False, {"C_f": 100 * i}, [i], {"run": i}) for i in range(n)]
    store.create_sweep(
        sweep_id=sweep_id,
        name=None,
        request={},
        factors=[{"name": "C_f", "kind": "values", "levels": [100 * i for i in range(n)]}],
        store_history=True,
        engine="reference",
        runs=runs,
        **kw,
    )
    return store.get_sweep(sweep_id)["seq"]


def summary(i: int, retro: bool = False) -> dict:
    return {
        "retrograde": retro,
        "closest_approach": float(i),
        "min_separation_speed": float(i),
        "retrograde_time": None,
        "units": {"closest_approach": "ft"},
    }


def test_schema_is_versioned_and_wal(tmp_path):
    path = tmp_path / "s.db"
    store = Store(str(path))
    assert store.schema_version() == SCHEMA_VERSION
    assert store.journal_mode() == "wal"
    store.close()
    Store(str(path))  # reopening migrates nothing and keeps the data
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.commit()
    conn.close()
    with pytest.raises(RuntimeError, match="newer"):
        Store(str(path))


def test_claim_complete_is_fenced_on_attempt(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 1)
    [a] = store.claim("A", batch=1, lease_seconds=0.2, max_attempts=3)
    assert a.attempt == 1
    assert store.claim("B", batch=1, **LEASE) == []  # nothing else queued
    time.sleep(0.3)  # A's lease expires (A stopped heartbeating)
    [b] = store.claim("B", batch=1, **LEASE)
    assert b.run_seq == a.run_seq and b.attempt == 2
    assert store.heartbeat("A", [(a.run_seq, a.attempt)], lease_seconds=30) == {a.run_seq: "taken over"}
    assert store.complete(a, "A", summary(0), None) is False  # the stale worker is fenced off
    assert store.fail(a, "A", "late") is False
    assert store.complete(b, "B", summary(0), None) is True
    assert store.complete(b, "B", summary(0), None) is False  # exactly one result
    rows = store.result_rows(store.get_sweep("s1")["seq"])
    assert [(r["attempt"], r["worker_id"]) for r in rows] == [(2, "B")]
    sweep = store.get_sweep("s1")
    assert sweep["counts"]["runs"]["succeeded"] == 1 and sweep["finished_at"]


def test_a_batch_of_results_is_fenced_run_by_run(tmp_path):
    """One stale claim in a batch is dropped; the others are stored in the same transaction."""
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 3)
    first, second, third = store.claim("A", batch=3, lease_seconds=0.2, max_attempts=3)
    store.heartbeat("A", [(first.run_seq, 1), (third.run_seq, 1)], lease_seconds=30)
    time.sleep(0.3)  # only the second run's lease expires
    [taken] = store.claim("B", batch=3, **LEASE)
    assert taken.run_seq == second.run_seq and taken.attempt == 2
    stored = store.complete_many([(c, summary(i), None) for i, c in enumerate((first, second, third))], "A")
    assert stored == [True, False, True]
    assert store.complete_many([(taken, summary(1), None)], "B") == [True]
    rows = store.result_rows(store.get_sweep("s1")["seq"])
    assert sorted((r["worker_id"], r["attempt"]) for r in rows) == [("A", 1), ("A", 1), ("B", 2)]
    assert store.get_sweep("s1")["counts"]["runs"]["succeeded"] == 3


def expire(store: Store, *claims) -> None:
    """Let these claims' leases run out, as when their worker is killed."""
    with store._write() as conn:
        for c in claims:
            conn.execute("UPDATE runs SET lease_expires = 0 WHERE seq = ?", (c.run_seq,))


def tries(store: Store, sweep: str = "s1") -> list[tuple[str, int, str | None]]:
    return [(r["status"], r["attempts"], r["error"]) for r in store.list_runs(store.get_sweep(sweep)["seq"])]


def test_attempts_are_capped(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 1)
    for _ in range(2):
        [c] = store.claim("W", batch=1, lease_seconds=30, max_attempts=2)
        assert store.begin(c, "W")
        expire(store, c)
    assert store.claim("W", batch=1, lease_seconds=30, max_attempts=2) == []
    run = store.list_runs(store.get_sweep("s1")["seq"])[0]
    assert run["status"] == "failed" and run["attempts"] == 2
    assert "gave up after 2 attempts" in run["error"] and "stopped renewing its lease" in run["error"]


def test_only_the_run_being_computed_is_charged_when_its_worker_dies(tmp_path):
    """A killed worker's batch goes back to the queue; only its executing run counts a try."""
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 3)
    for death in (1, 2):
        first, poison, third = store.claim("W", batch=3, lease_seconds=30, max_attempts=2)
        assert store.begin(first, "W") and store.begin(poison, "W", previous=first)
        expire(store, first, poison, third)  # W dies computing `poison`
        assert store.requeue_expired(max_attempts=2) == 3
        if death == 1:
            assert [(s, n) for s, n, _ in tries(store)] == [("queued", 0), ("queued", 1), ("queued", 0)]
            assert tries(store)[0][2] is None and "while computing this run" in tries(store)[1][2]
    assert [(s, n) for s, n, _ in tries(store)] == [("queued", 0), ("failed", 2), ("queued", 0)]
    rest = store.claim("W", batch=3, **LEASE)
    assert [c.run_seq for c in rest] == [first.run_seq, third.run_seq]
    for c in rest:
        assert store.begin(c, "W") and store.complete(c, "W", summary(0), None)
    assert [(s, n) for s, n, _ in tries(store)] == [("succeeded", 1), ("failed", 2), ("succeeded", 1)]


def test_release_requeues_without_counting(tmp_path):
    """A released run (graceful shutdown) is never charged; a lease that expires on it is."""
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 1)
    for _ in range(5):
        [c] = store.claim("W", batch=1, lease_seconds=30, max_attempts=2)
        assert store.begin(c, "W") and store.release(c, "W")
    assert tries(store) == [("queued", 0, None)]
    [c] = store.claim("W", batch=1, lease_seconds=30, max_attempts=2)
    assert c.attempt == 6 and store.begin(c, "W")
    expire(store, c)
    assert store.requeue_expired(max_attempts=2) == 1
    assert tries(store)[0][:2] == ("queued", 1)
    [c] = store.claim("W", batch=1, lease_seconds=30, max_attempts=2)
    assert store.begin(c, "W") and store.release(c, "W")
    assert tries(store)[0][:2] == ("queued", 1)
    [c] = store.claim("W", batch=1, lease_seconds=30, max_attempts=2)
    assert store.begin(c, "W") and store.complete(c, "W", summary(0), None)
    assert tries(store)[0][:2] == ("succeeded", 2)


def test_begin_and_heartbeat_see_a_lost_run(tmp_path):
    """A cancelled, deleted or taken-over run is not begun, and the heartbeat says why it is lost."""
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 2)
    make_sweep(store, 1, sweep_id="s2")
    a, b, c = store.claim("W", batch=3, **LEASE)
    held = [(x.run_seq, x.attempt) for x in (a, b, c)]
    assert store.begin(a, "W") and store.complete(a, "W", summary(0), None)
    assert store.lost_runs("W", held) == {}  # finished by W: not lost
    assert store.cancel_sweep("s1")
    assert store.lost_runs("W", held) == {b.run_seq: "cancelled"}
    assert not store.begin(b, "W")
    assert store.complete(b, "W", summary(1), None) is False
    with store._write() as conn:
        conn.execute("DELETE FROM runs WHERE seq = ?", (c.run_seq,))
    assert store.heartbeat("W", held, lease_seconds=30) == {b.run_seq: "cancelled", c.run_seq: "deleted"}


def test_has_work_is_a_read_that_sees_queued_runs_and_expired_leases(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    assert not store.has_work()
    make_sweep(store, 1)
    assert store.has_work()
    [c] = store.claim("W", batch=1, **LEASE)
    assert not store.has_work()
    expire(store, c)
    assert store.has_work()


def test_batch_claim_and_cancel(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    seq = make_sweep(store, 6)
    claims = store.claim("W", batch=4, **LEASE)
    assert [c.run_id for c in claims] == [f"s1-{i}" for i in range(4)]
    assert store.complete(claims[0], "W", summary(0), encode(np.zeros(2), {"x": np.ones(2)}, {}, []))
    assert store.cancel_sweep("s1")  # the queued and the running runs at once
    counts = store.get_sweep("s1")["counts"]["runs"]
    assert counts["cancelled"] == 5 and counts["running"] == 0 and counts["succeeded"] == 1
    for c in claims[1:]:  # a result computed after the cancel is dropped
        assert not store.complete(c, "W", summary(0), encode(np.zeros(2), {"x": np.ones(2)}, {}, []))
    assert store.get_sweep("s1")["finished_at"]
    assert store.delete_sweep("s1")
    assert store.get_sweep("s1") is None
    assert store.list_runs(seq) == []
    assert store.get_run("s1-0") is None and store.get_history_blob("s1-0") is None


def test_idempotency_key(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 1, sweep_id="a", idempotency_key="k", request_hash="h1")
    sid, created = store.create_sweep(
        sweep_id="b",
        name=None,
        request={},
        factors=[],
        store_history=False,
        engine="reference",
        runs=[],
        idempotency_key="k",
        request_hash="h1",
    )
    assert (sid, created) == ("a", False)
    with pytest.raises(IdempotencyMismatchError):
        make_sweep(store, 1, sweep_id="c", idempotency_key="k", request_hash="h2")
    assert store.get_sweep("b") is None and store.get_sweep("c") is None


def test_tally_is_sql(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    seq = make_sweep(store, 5)
    for c in store.claim("W", batch=5, **LEASE):
        i = int(c.run_id.split("-")[1])
        store.complete(c, "W", summary(i, retro=i % 2 == 0), None)
    t = store.tally(seq, [0])
    assert t["total"] == TallyCounts(runs=5, retrograde=3, incomplete=0, not_retrograde=2)
    assert t["marginals"][0] == {i: (1, int(i % 2 == 0), 0, int(i % 2 == 1), 0, 0) for i in range(5)}
    stat = t["stats"]["closest_approach"]
    assert (stat["min"], stat["median"], stat["max"], stat["runs"], stat["unit"]) == (0.0, 2.0, 4.0, 5, "ft")
    assert stat["incomplete"] == 0
    assert t["stats"]["retrograde_time"]["runs"] == 0


# ----- runs that ended early ------------------------------------------------------------


def test_tally_counts_runs_that_ended_early(tmp_path):
    """retrograde counts flags, incomplete counts early ends, not_retrograde only complete runs."""
    store_ended_early_sweep(tmp_path / "s.db")
    store = Store(str(tmp_path / "s.db"))
    t = store.tally(store.get_sweep("ended")["seq"], [0, 1])
    assert t["total"] == TallyCounts(runs=6, retrograde=3, incomplete=3, not_retrograde=1)
    by_cf = {0: (2, 1, 0, 1, 0, 0), 1: (2, 1, 2, 0, 0, 0), 2: (2, 1, 1, 0, 0, 0)}
    assert t["marginals"][0] == by_cf  # by C_f
    assert t["marginals"][1] == {0: (3, 1, 2, 1, 0, 0), 1: (3, 2, 1, 0, 0, 0)}  # by fill
    assert t["cross"] == {
        (0, 0): (1, 0, 0, 1, 0, 0),
        (0, 1): (1, 1, 0, 0, 0, 0),
        (1, 0): (1, 1, 1, 0, 0, 0),  # came back, then ended early: retrograde all the same
        (1, 1): (1, 0, 1, 0, 0, 0),  # ended early unflagged: unknown, not "not retrograde"
        (2, 0): (1, 0, 1, 0, 0, 0),  # old summary: event_limit without `incomplete`
        (2, 1): (1, 1, 0, 0, 0, 0),  # old summary: no terminated_by at all, so complete
    }
    assert (t["stats"]["closest_approach"]["runs"], t["stats"]["closest_approach"]["incomplete"]) == (3, 1)
    assert (t["stats"]["min_separation_speed"]["runs"], t["stats"]["min_separation_speed"]["incomplete"]) == (
        6,
        3,
    )


def test_sweep_counts_early_endings_and_runs_filter_on_them(tmp_path):
    store_ended_early_sweep(tmp_path / "s.db")
    store = Store(str(tmp_path / "s.db"))
    sweep = store.get_sweep("ended")
    assert sweep["ended_early"] == {
        "runs": {"event_limit": 3},
        "nominal": {"some_future_limit": 1},
        "verify": {},
    }
    assert store.list_sweeps(before_seq=None, limit=5)[0]["ended_early"] == sweep["ended_early"]
    seq = sweep["seq"]

    def indices(**filters) -> list[int]:
        return [r["index"] for r in store.list_runs(seq, **filters)]

    assert indices(terminated_by="event_limit") == [2, 3, 4]
    assert indices(terminated_by="duration") == [0, 5]  # run 5's summary has no terminated_by
    assert indices(incomplete=True) == [2, 3, 4]
    assert indices(incomplete=False) == [0, 1, 5]
    assert indices(incomplete=True, retrograde=True) == [2]
    assert indices(incomplete=False, retrograde=False) == [0]
    assert indices(terminated_by="event_limit", after_index=2, limit=1) == [3]  # with paging
    assert indices(incomplete=True, nominal=True) == [1]
    # old summaries come back with the fields derived, as stored ones do
    by_index = {r["index"]: r["summary"] for r in store.list_runs(seq)}
    assert (by_index[4]["terminated_by"], by_index[4]["incomplete"]) == ("event_limit", True)
    assert (by_index[5]["terminated_by"], by_index[5]["incomplete"]) == ("duration", False)
    assert store.get_run("ended-4")["summary"]["incomplete"] is True
    plotted = store.plot_runs(seq, nominal=False, history=False)
    assert [r["incomplete"] for r in plotted] == [False, False, True, True, True, False]


def test_migration_to_v2_derives_how_stored_runs_ended(tmp_path):
    """A v1 database (no ending columns) gets terminated_by/incomplete from its summaries."""
    path = tmp_path / "old.db"
    conn = sqlite3.connect(path)
    for statement in MIGRATIONS[0]:
        conn.execute(statement)
    conn.execute("PRAGMA user_version = 1")
    conn.execute(
        "INSERT INTO sweeps (id, request, factors, store_history, engine, created_at)"
        " VALUES ('old', '{}', '[]', 0, 'fast', 'x')"
    )
    old = [
        {"retrograde": True},  # before terminated_by existed: it ran to its duration
        {"retrograde": False, "terminated_by": "stop_radius"},
        {"retrograde": False, "terminated_by": "event_limit"},  # before `incomplete` existed
        {"retrograde": True, "terminated_by": "budget", "incomplete": True},  # the summary says
        {"retrograde": False, "terminated_by": None},
    ]
    for i, summary in enumerate(old):
        conn.execute(
            "INSERT INTO runs (id, sweep_seq, nominal, idx, factors, levels, scenario, status)"
            " VALUES (?, 1, 0, ?, '{}', '[]', '{}', 'succeeded')",
            (f"old-{i}", i),
        )
        conn.execute(
            "INSERT INTO results (run_seq, attempt, summary, retrograde, created_at)"
            " VALUES (?, 1, ?, ?, 'x')",
            (i + 1, json.dumps(summary), int(summary["retrograde"])),
        )
    conn.commit()
    conn.close()
    store = Store(str(path))
    assert store.schema_version() == SCHEMA_VERSION
    rows = db_rows(path, "SELECT terminated_by, incomplete FROM results ORDER BY run_seq")
    assert rows == [("duration", 0), ("stop_radius", 0), ("event_limit", 1), ("budget", 1), ("duration", 0)]
    assert store.tally(1, [])["total"] == TallyCounts(runs=5, retrograde=2, incomplete=2, not_retrograde=2)
    assert store.get_sweep("old")["ended_early"]["runs"] == {"budget": 1, "event_limit": 1}
    assert [r["summary"]["incomplete"] for r in store.list_runs(1)] == [False, False, True, True, False]


def test_ending_of_a_summary():
    assert ending({}) == ("duration", False)
    assert ending({"terminated_by": "stop_radius"}) == ("stop_radius", False)
    assert ending({"terminated_by": "event_limit"}) == ("event_limit", True)
    assert ending({"terminated_by": "budget", "incomplete": True}) == ("budget", True)
    assert ending({"terminated_by": "duration", "incomplete": False}) == ("duration", False)


def test_endings_agree_with_the_engine():
    """The store's copy of the engine's endings (it does not import the engine) is the same."""
    import re
    from pathlib import Path

    import slosh.engine
    from slosh.engine import _driver

    assert set(COMPLETE_ENDINGS) == set(slosh.engine.COMPLETE_ENDINGS)
    source = Path(_driver.__file__).read_text()
    names = set(re.findall(r"terminated_by\s*=\s*([A-Z_]+)\b", source))
    assert names, "no terminated_by assignment found in slosh/engine/_driver.py"
    assert {getattr(_driver, n) for n in names} | set(COMPLETE_ENDINGS) <= set(TERMINATIONS)
    assert set(COMPLETE_ENDINGS) <= set(TERMINATIONS)


def test_history_blob_roundtrip():
    t = np.linspace(0, 1, 11)
    channels = {"a": np.sin(t), "v": np.stack([t, 2 * t, 3 * t], axis=1), "c": (t > 0.5).astype(float)}
    blob = encode(t, channels, {"a": "ft"}, [{"t": 0.5, "kind": "contact"}])
    h = decode(blob)
    assert np.array_equal(h.t, t) and np.array_equal(h.channels["v"], channels["v"])
    assert h.units == {"a": "ft"} and h.events == [{"t": 0.5, "kind": "contact"}]
    quiet = np.zeros(100_000)  # a channel that never moves (no contact) packs to almost nothing
    assert len(encode(quiet, {"contact": quiet}, {}, [])) < quiet.nbytes / 100


def _race(path: str, worker: str, out, ready, go) -> None:
    store = Store(path)
    ready.put(worker)
    go.wait(60)  # all start claiming at once
    done = []
    while True:
        claims = store.claim(worker, batch=3, lease_seconds=30, max_attempts=3)
        if not claims:
            break
        time.sleep(0.002)  # a run takes time: let the others in between claims
        for c in claims:
            if store.complete(c, worker, summary(0), None):
                done.append(c.run_id)
    out.put((worker, done))


def test_racing_workers_never_complete_a_run_twice(tmp_path):
    path = str(tmp_path / "s.db")
    store = Store(path)
    seq = make_sweep(store, 300)
    ctx = multiprocessing.get_context("spawn")
    out, ready, go = ctx.Queue(), ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=_race, args=(path, f"W{i}", out, ready, go)) for i in range(4)]
    for p in procs:
        p.start()
    for _ in procs:
        ready.get(timeout=120)  # every process has its store open
    go.set()
    results = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(30)
    completed = [run for _, runs in results for run in runs]
    assert len(completed) == 300 and len(set(completed)) == 300
    rows = store.result_rows(seq)
    assert len(rows) == 300 and len({r["run_id"] for r in rows}) == 300
    assert all(r["attempt"] == 1 for r in rows)
    assert sum(1 for _, runs in results if runs) >= 2  # they really raced


def started_at(store: Store) -> list:
    return [r[0] for r in db_rows(store.path, "SELECT started_at FROM runs ORDER BY seq")]


def test_a_run_back_on_the_queue_or_claimed_but_not_begun_has_no_started_at(tmp_path):
    """The dead attempt's start is cleared when its lease expires, and a new claim has none
    until its computation begins."""
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 2)
    first, second = store.claim("W", batch=2, **LEASE)
    assert store.begin(first, "W")
    assert started_at(store)[0] is not None and started_at(store)[1] is None
    expire(store, first, second)  # W dies computing `first`
    assert store.requeue_expired(max_attempts=3) == 2
    assert started_at(store) == [None, None]
    again, _ = store.claim("V", batch=2, **LEASE)
    assert again.run_seq == first.run_seq and started_at(store) == [None, None]
    assert store.begin(again, "V") and started_at(store)[0] is not None


def test_health_sees_each_workers_activity_from_its_heartbeat(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    store.register_worker("W", 11, "h", state="warming")
    store.register_worker("V", 12, "h")
    assert [(w["id"], w["state"], w["run_id"]) for w in store.live_workers(60)] == [
        ("W", "warming", None),
        ("V", "idle", None),
    ]
    store.heartbeat("W", [], lease_seconds=30, activity=("computing", "s1-0", 12.5))
    [w, v] = store.live_workers(60)
    assert (w["state"], w["run_id"], w["compute_seconds"], w["pid"]) == ("computing", "s1-0", 12.5, 11)
    assert v["state"] == "idle" and 0.0 <= v["seen"] < 60 and v["started_at"] >= w["started_at"]
    assert store.live_workers(-60) == []  # none seen in the future: the window applies


def test_a_sweep_being_made_holds_no_write_lock_so_workers_write_meanwhile(tmp_path):
    """Expansion can take seconds (validating every run): its runs are staged outside the
    write lock, so a worker's heartbeat (a write) completes while the runs are still being
    made, and a refusal at the last run stores nothing."""
    store = Store(str(tmp_path / "s.db"))
    store.register_worker("W", 1, "h")
    other = Store(str(tmp_path / "s.db"))  # another process's handle, as a worker's
    wrote: list[bool] = []

    def runs(fail_at: int | None = None):
        for i in range(4):
            if i == 2:  # mid-expansion: a worker writes, and must not wait for this sweep
                beat = threading.Thread(
                    target=lambda: wrote.append(other.heartbeat("W", [], lease_seconds=30) == {})
                )
                beat.start()
                beat.join(timeout=20)
                assert not beat.is_alive(), "the heartbeat waited for the sweep's expansion"
            if i == fail_at:
                raise ValueError("run 3 is invalid")
            yield NewRun(i, False, {"C_f": i}, [i], {"run": i})

    common = dict(name=None, request={}, factors=[], store_history=False, engine="fast")
    with pytest.raises(ValueError):
        store.create_sweep(sweep_id="bad", runs=runs(fail_at=3), **common)
    assert store.get_sweep("bad") is None and db_rows(store.path, "SELECT COUNT(*) FROM runs") == [(0,)]
    sweep_id, created = store.create_sweep(sweep_id="s1", runs=runs(), **common)
    assert created and wrote == [True, True]
    assert [r["index"] for r in store.list_runs(store.get_sweep("s1")["seq"])] == [0, 1, 2, 3]
