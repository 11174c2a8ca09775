"""Bounded storage in the store: history specs carried to claims, deletes that give space back,
old files converted to incremental auto-vacuum, retention."""

from __future__ import annotations

import os
import sqlite3
import threading
from pathlib import Path

import numpy as np

from slosh.store import NewRun, Store
from slosh.store.blobs import encode
from slosh.store.database import JOURNAL_SIZE_LIMIT
from slosh.store.schema import MIGRATIONS, utcnow

LEASE = dict(lease_seconds=30.0, max_attempts=3)
SPEC = {"channels": ["separation_distance", "hill_r"], "interval": 2.0}


def _sweep(store: Store, sweep_id: str, n: int = 3, **kw) -> int:
    kw.setdefault("store_history", True)
    store.create_sweep(
        sweep_id=sweep_id,
        name=None,
        request={},
        factors=[{"name": "i", "kind": "values", "levels": list(range(n))}],
        engine="fast",
        runs=[NewRun(i, False, {"i": i}, [i], {"run": i}) for i in range(n)],
        **kw,
    )
    return store.get_sweep(sweep_id)["seq"]


def _finish(store: Store, sweep_id: str, blob_bytes: int = 0) -> None:
    """Complete every queued run, each with an incompressible history of about `blob_bytes`."""
    rng = np.random.default_rng(abs(hash(sweep_id)) % 2**32)
    claims = [c for c in store.claim("W", batch=100, **LEASE) if c.run_id.startswith(sweep_id + "-")]
    results = []
    for c in claims:
        blob = None
        if blob_bytes:
            n = blob_bytes // 16
            blob = encode(np.arange(n, dtype=float), {"x": rng.standard_normal(n)}, {"x": "ft"}, [])
        results.append((c, {"retrograde": False}, blob))
    assert all(store.complete_many(results, "W"))


def _sizes(path: Path) -> tuple[int, int]:
    wal = Path(f"{path}-wal")
    return path.stat().st_size, wal.stat().st_size if wal.exists() else 0


def test_history_specs_are_stored_and_claimed(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    _sweep(store, "full", n=1, history={})
    _sweep(store, "spec", n=1, history=SPEC)
    _sweep(store, "summary", n=1, store_history=False, history=SPEC)  # no history wins
    _sweep(store, "old", n=1)  # as before v3: no spec given
    assert [store.get_sweep(s)["history"] for s in ("full", "spec", "summary", "old")] == [{}, SPEC, None, {}]
    claims = store.claim("W", batch=10, **LEASE)
    assert [(c.run_id, c.history) for c in claims] == [
        ("full-0", {}),
        ("spec-0", SPEC),
        ("summary-0", None),
        ("old-0", {}),
    ]
    assert [c.store_history for c in claims] == [True, True, False, True]
    assert store.list_sweeps(before_seq=None, limit=10)[2]["history"] == SPEC


def test_new_files_vacuum_incrementally_and_cap_the_wal(tmp_path, monkeypatch):
    """A new file has it from its first table on: no conversion (a VACUUM) is needed."""
    monkeypatch.setattr(Store, "_convert_to_incremental_vacuum", lambda self: None)
    store = Store(str(tmp_path / "s.db"))
    conn = store._conn()
    assert conn.execute("PRAGMA auto_vacuum").fetchone()[0] == 2  # INCREMENTAL
    assert conn.execute("PRAGMA journal_size_limit").fetchone()[0] == JOURNAL_SIZE_LIMIT
    assert store.journal_mode() == "wal"


def test_deleting_one_of_two_sweeps_shrinks_the_file_and_empties_the_wal(tmp_path):
    path = tmp_path / "s.db"
    store = Store(str(path))
    for sweep_id in ("keep", "drop"):
        _sweep(store, sweep_id, n=4)
        _finish(store, sweep_id, blob_bytes=1_000_000)
    store.reclaim_space()
    before, _ = _sizes(path)
    assert before > 4_000_000
    assert store.delete_sweep("drop")
    after, wal = _sizes(path)
    assert after < before / 2 + 500_000, (before, after)
    assert wal == 0  # checkpointed and truncated
    assert store._conn().execute("PRAGMA freelist_count").fetchone()[0] == 0
    assert store.get_sweep("drop") is None and store.get_history_blob("drop-0") is None
    assert store.get_history_blob("keep-3") is not None


def test_delete_with_a_reader_open_still_deletes_and_the_next_checkpoint_truncates(tmp_path):
    """A reader on an older snapshot keeps the WAL from being truncated (the checkpoint cannot
    finish, after a short wait); the delete is done all the same, and space comes back later."""
    path = tmp_path / "s.db"
    store = Store(str(path))
    for sweep_id in ("keep", "drop"):
        _sweep(store, sweep_id, n=2)
        _finish(store, sweep_id, blob_bytes=500_000)
    reader = sqlite3.connect(path, isolation_level=None)
    reader.execute("BEGIN")
    assert reader.execute("SELECT COUNT(*) FROM histories").fetchone()[0] == 4
    assert store.delete_sweep("drop")
    assert store.get_sweep("drop") is None
    assert reader.execute("SELECT COUNT(*) FROM histories").fetchone()[0] == 4  # its snapshot
    _, wal = _sizes(path)
    assert wal > 0
    reader.execute("COMMIT")
    reader.close()
    assert store.reclaim_space()["busy"] == 0
    assert _sizes(path)[1] == 0


def test_delete_does_not_wait_for_running_runs_and_their_late_results_are_dropped(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    _sweep(store, "s", n=3)
    claims = store.claim("W", batch=2, **LEASE)
    assert store.begin(claims[0], "W")
    assert store.delete_sweep("s")  # queued and running runs go at once
    assert store.get_sweep("s") is None and store.get_run("s-0") is None
    assert store.complete(claims[0], "W", {"retrograde": False}, encode(np.zeros(2), {}, {}, [])) is False
    assert store._conn().execute("SELECT COUNT(*) FROM histories").fetchone()[0] == 0
    assert store.delete_sweep("s") is False


def test_an_old_file_is_converted_to_incremental_vacuum_once(tmp_path):
    """A file made without auto_vacuum (as before) with free pages in it: opening it rebuilds it."""
    path = tmp_path / "old.db"
    conn = sqlite3.connect(path, isolation_level=None)
    for statement in MIGRATIONS[0]:
        conn.execute(statement)
    conn.execute("PRAGMA user_version = 1")
    conn.execute("CREATE TABLE filler (b BLOB)")
    conn.executemany("INSERT INTO filler VALUES (?)", [(os.urandom(100_000),) for _ in range(30)])
    conn.execute("DELETE FROM filler")
    assert conn.execute("PRAGMA auto_vacuum").fetchone()[0] == 0
    assert conn.execute("PRAGMA freelist_count").fetchone()[0] > 500
    conn.close()
    before = path.stat().st_size
    store = Store(str(path))
    conn = store._conn()
    assert conn.execute("PRAGMA auto_vacuum").fetchone()[0] == 2
    assert conn.execute("PRAGMA freelist_count").fetchone()[0] == 0
    assert path.stat().st_size < before / 10
    assert store.schema_version() == len(MIGRATIONS)
    _sweep(store, "s", n=1)  # and it works as a store
    assert store.get_sweep("s")["counts"]["runs"]["queued"] == 1


def test_delete_finished_before(tmp_path):
    path = tmp_path / "s.db"
    store = Store(str(path))
    for sweep_id in ("old", "recent", "unfinished"):
        _sweep(store, sweep_id, n=2)
    _finish(store, "old", blob_bytes=200_000)
    _finish(store, "recent", blob_bytes=200_000)
    cutoff = utcnow()
    with store._write() as conn:  # "old" finished a year ago; "recent" after the cutoff
        conn.execute("UPDATE sweeps SET finished_at = '2001-01-01T00:00:00.000000Z' WHERE id = 'old'")
        conn.execute("UPDATE sweeps SET finished_at = '2999-01-01T00:00:00.000000Z' WHERE id = 'recent'")
        conn.execute("UPDATE sweeps SET created_at = '2001-01-01T00:00:00.000000Z' WHERE id = 'unfinished'")
    assert store.delete_finished_before(cutoff) == 1
    assert [s["id"] for s in store.list_sweeps(before_seq=None, limit=10)] == ["unfinished", "recent"]
    assert store.get_history_blob("old-0") is None
    assert store._conn().execute("PRAGMA freelist_count").fetchone()[0] == 0
    assert store.delete_finished_before(cutoff) == 0


def test_plot_runs_leave_the_blobs_in_the_store(tmp_path):
    """Plot rows carry no history: a plot reads one blob at a time (get_history_blob)."""
    store = Store(str(tmp_path / "s.db"))
    seq = _sweep(store, "s", n=2)
    _finish(store, "s", blob_bytes=1_000)
    rows = store.plot_runs(seq, nominal=False)
    assert [r["id"] for r in rows] == ["s-0", "s-1"] and all("blob" not in r for r in rows)
    assert store.plot_runs(seq, nominal=False, history=False) == rows


def test_a_store_per_thread_sees_deletes(tmp_path):
    """The API deletes from request threads and from its retention thread: each has its own
    connection, and each sees what another deleted."""
    store = Store(str(tmp_path / "s.db"))
    _sweep(store, "s", n=1)
    done = []
    worker = threading.Thread(target=lambda: done.append(store.delete_sweep("s")))
    worker.start()
    worker.join()
    assert done == [True] and store.get_sweep("s") is None
