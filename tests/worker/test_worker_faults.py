"""Fault tests with real worker processes and the real engine on real SQLite files.

- SIGKILL a worker mid-run: every run completes exactly once, results identical to an
  undisturbed sweep of the same grid.
- SIGKILL `slosh serve` mid-sweep and restart it: no accepted sweep and no stored result
  is lost, and the sweep completes.
- SIGTERM: a worker finishes or releases its run; nothing is left claimed.
- An engine exception fails that run with a readable error; other sweeps go on.
"""

from __future__ import annotations

import os
import signal
import time

from slosh.store import NewRun, Store
from tests.service_helpers import (
    Service,
    ThreadedApi,
    Workers,
    all_runs,
    comparable,
    db_rows,
    short_scenario,
    small_grid,
    wait_for,
)

# About 0.4 s of compute per run under the reference engine: long enough to be killed mid-run.
SLOW = 20.0


def sweep_body(name: str) -> dict:
    # The reference engine: the fast one finishes a run before a test could kill it.
    return {
        "name": name,
        "scenario": short_scenario(SLOW),
        "grid": small_grid([100.0, 200.0, 300.0], 2),
        "engine": "reference",
        "include_nominal": False,  # the counts below are of grid runs
    }


def wait_until(predicate, timeout: float = 60.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def results(db) -> list[tuple]:
    return db_rows(
        db,
        "SELECT r.id, res.attempt, res.worker_id, res.created_at, res.summary FROM results res"
        " JOIN runs r ON r.seq = res.run_seq ORDER BY r.id",
    )


def test_sigkill_a_worker_mid_sweep(tmp_path):
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    workers = Workers(db, 2)  # workers join from another process
    try:
        with api.client() as c:
            sid = c.post("/v1/sweeps", json=sweep_body("disturbed")).json()["id"]
            victim = wait_until(
                lambda: db_rows(
                    db,
                    "SELECT r.id, w.pid FROM runs r JOIN workers w ON w.id = r.worker_id"
                    " WHERE r.status = 'running'",
                ),
                what="a running run",
            )[0]
            run_id, pid = victim
            os.kill(pid, signal.SIGKILL)
            disturbed = wait_for(c, sid)
            assert disturbed["status"] == "succeeded", disturbed
            assert disturbed["runs"]["succeeded"] == 6

            killed = c.get(f"/v1/runs/{run_id}").json()
            assert killed["status"] == "succeeded" and killed["attempts"] >= 2

            ref = c.post("/v1/sweeps", json=sweep_body("undisturbed")).json()["id"]
            assert wait_for(c, ref)["status"] == "succeeded"
            a = {r["index"]: comparable(r["summary"]) for r in all_runs(c, sid)}
            b = {r["index"]: comparable(r["summary"]) for r in all_runs(c, ref)}
            assert a == b and len(a) == 6

        per_run = db_rows(
            db,
            "SELECT r.id, COUNT(res.run_seq) FROM runs r LEFT JOIN results res"
            " ON res.run_seq = r.seq GROUP BY r.id",
        )
        assert len(per_run) == 12 and all(n == 1 for _, n in per_run)
        # The supervisor replaced the killed worker.
        wait_until(lambda: len(db_rows(db, "SELECT id FROM workers")) >= 3, 10, "a replacement worker")
    finally:
        assert workers.stop() == 0
        api.stop()


def test_kill_and_restart_serve_mid_sweep(tmp_path):
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=2).start()
    with svc.client() as c:
        body = sweep_body("first")
        body["grid"] = small_grid([100.0, 200.0, 300.0, 400.0], 2)
        first = c.post("/v1/sweeps", json=body).json()["id"]
        wait_until(lambda: c.get(f"/v1/sweeps/{first}").json()["runs"]["succeeded"] >= 2, what="2 results")
        second = c.post("/v1/sweeps", json=sweep_body("second")).json()[
            "id"
        ]  # accepted just before the crash
    pids = [p for (p,) in db_rows(db, "SELECT pid FROM workers")]
    svc.kill()
    # The orphaned workers notice (PDEATHSIG), finish or release their run, and exit.
    wait_until(lambda: not any(alive(p) for p in pids), 20, "workers to exit after the server died")
    before = results(db)
    assert len(before) >= 2
    assert not db_rows(
        db, "SELECT id FROM runs WHERE status = 'running' AND lease_expires > ?", (time.time(),)
    )

    svc2 = Service(db, workers=2).start()
    try:
        with svc2.client() as c:
            assert wait_for(c, first)["status"] == "succeeded"
            assert wait_for(c, second)["status"] == "succeeded"
        after = results(db)
        assert set(before) <= set(after)  # every stored result kept, untouched
        assert len(after) == 8 + 6 and len({r[0] for r in after}) == 14
    finally:
        assert svc2.stop() == 0  # SIGTERM: a clean, graceful exit
    assert db_rows(db, "SELECT COUNT(*) FROM workers")[0][0] == 0  # every worker stopped and unregistered


def test_sigterm_finishes_or_releases(tmp_path):
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    try:
        with api.client() as c:
            sid = c.post("/v1/sweeps", json=sweep_body("term")).json()["id"]
            workers = Workers(db, 1, SLOSH_SHUTDOWN_GRACE_SECONDS="0.1")
            wait_until(
                lambda: db_rows(db, "SELECT id FROM runs WHERE status = 'running'"), what="a running run"
            )
            assert workers.stop() == 0
            assert db_rows(db, "SELECT COUNT(*) FROM runs WHERE status = 'running'")[0][0] == 0
            assert db_rows(db, "SELECT COUNT(*) FROM workers")[0][0] == 0  # unregistered on the way out
            more = Workers(db, 2)
            try:
                assert wait_for(c, sid)["status"] == "succeeded"
            finally:
                more.stop()
    finally:
        api.stop()


def test_engine_exception_fails_the_run_and_the_rest_goes_on(tmp_path):
    db = tmp_path / "slosh.db"
    store = Store(str(db))
    scenario = short_scenario()
    for sweep_id, engine in (("broken", "no-such-engine"), ("fine", "reference")):
        store.create_sweep(
            sweep_id=sweep_id,
            name=None,
            request={},
            factors=[],
            store_history=True,
            engine=engine,
            runs=[NewRun(i, False, {}, [], scenario) for i in range(2)],
        )
    workers = Workers(db, 1)
    try:
        wait_until(
            lambda: store.get_sweep("fine")["finished_at"] and store.get_sweep("broken")["finished_at"],
            what="both sweeps to finish",
        )
    finally:
        workers.stop()
    broken = store.list_runs(store.get_sweep("broken")["seq"])
    assert [r["status"] for r in broken] == ["failed", "failed"]
    assert all("ValueError" in r["error"] and "no-such-engine" in r["error"] for r in broken)
    assert all(r["attempts"] == 1 for r in broken)  # an engine error is not retried
    assert [r["status"] for r in store.list_runs(store.get_sweep("fine")["seq"])] == [
        "succeeded",
        "succeeded",
    ]
