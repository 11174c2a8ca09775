"""One bad run cannot stop the service: real worker processes, the real engine, real SQLite.

- A run lasting several leases keeps its claim (the engine computes without the GIL, so
  the heartbeat runs) and succeeds at its first attempt.
- Runs over a limit (the compute budget, solver.max_steps) fail with terminated_by
  "budget" and an error naming the limit; they are not retried.
- Cancelling a sweep stops its running runs: both workers are free again within seconds.
- A poison run (its worker is SIGKILLed whenever it computes it) fails alone; the other
  runs of its claim batch succeed at their first attempt.
- SIGKILL of `slosh serve` leaves no worker alive after 5 s, even in the middle of a run;
  SIGTERM stops a worker mid-run within its grace period and gives the run back.
"""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import time
from datetime import datetime

from slosh.presets import get_preset
from tests.service_helpers import (
    Service,
    ThreadedApi,
    Workers,
    all_runs,
    db_rows,
    short_scenario,
    small_grid,
    wait_for,
)
from tests.worker.test_worker_faults import alive, sweep_body, wait_until

LEASE = {"SLOSH_LEASE_SECONDS": "0.5", "SLOSH_HEARTBEAT_SECONDS": "0.1"}


def apollo(duration: float, max_step: float = 0.1, interval: float = 1.0) -> dict:
    scenario = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    scenario["duration"] = duration
    scenario["solver"] = {"max_step": max_step}
    scenario["output"] = {"interval": interval}
    return scenario


# 1e8 steps (the largest solver.max_steps by default) at about 2 us each: minutes of compute.
RUNAWAY = apollo(1.0e7, interval=1.0e6)
TWO_RUNS = {"factors": [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": [100, 200]}]}


def long_rigid_bus() -> dict:
    """A rigid bus (no particle, so no contact events): after the thrusters stop, one segment
    of 2.4 million steps, seconds in the engine without a return to Python (1.3-2 us a step:
    3-5 s, several of the tests' 0.5-s leases)."""
    scenario = apollo(600.0, max_step=0.00025)
    scenario["tanks"] = []
    return scenario


def seconds(start: str, end: str) -> float:
    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def assert_idle_within(pids: list[int], seconds: float) -> None:
    """After `seconds`, none of these processes uses a CPU over the next second."""
    time.sleep(seconds)
    before = [cpu_seconds(p) for p in pids]
    time.sleep(1.0)
    used = [cpu_seconds(p) - b for p, b in zip(pids, before, strict=True)]
    assert all(u < 0.2 for u in used), used  # neither CPU is busy any more


def worker_pids(db) -> list[int]:
    return [pid for (pid,) in db_rows(db, "SELECT pid FROM workers")]


def executing(db, run_id: str | None = None) -> list[tuple[str, int]]:
    """(run id, worker pid) of the runs being computed now."""
    sql = (
        "SELECT r.id, w.pid FROM runs r JOIN workers w ON w.id = r.worker_id"
        " WHERE r.status = 'running' AND r.executing = 1"
    )
    return db_rows(db, sql + (" AND r.id = ?" if run_id else ""), (run_id,) if run_id else ())


def test_a_run_lasting_many_leases_succeeds_at_its_first_attempt(tmp_path):
    """The second worker would take the run over if the first stopped renewing its lease."""
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=2, **LEASE).start()
    try:
        with svc.client() as c:
            scenario = long_rigid_bus()
            body = {"scenario": scenario, "include_nominal": False, "history": "none"}
            sid = c.post("/v1/sweeps", json=body).json()["id"]
            assert wait_for(c, sid, timeout=120)["status"] == "succeeded"
            [run] = all_runs(c, sid)
            assert run["attempts"] == 1 and run["error"] is None
            assert seconds(run["started_at"], run["finished_at"]) > 3 * 0.5  # it outlasted 3 leases
    finally:
        svc.stop()


def test_runs_over_their_limits_fail_with_budget_and_are_not_retried(tmp_path):
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=2, SLOSH_RUN_TIMEOUT_SECONDS="2").start()
    try:
        with svc.client() as c:
            grid = {
                "factors": [
                    {
                        "name": "case",
                        "levels": [
                            {"label": "runaway", "set": {"duration": 1.0e7, "output.interval": 1.0e6}},
                            {"label": "few steps", "set": {"solver.max_steps": 7000}},
                            {"label": "fine", "set": {"duration": 10.0}},
                        ],
                    }
                ]
            }
            body = {"scenario": apollo(600.0), "grid": grid, "include_nominal": False}
            sid = c.post("/v1/sweeps", json=body).json()["id"]
            assert wait_for(c, sid, timeout=60)["status"] == "failed"
            runaway, few, fine = all_runs(c, sid)
            assert fine["status"] == "succeeded"
            for run in (runaway, few):
                assert run["status"] == "failed" and run["terminated_by"] == "budget", run
                assert run["attempts"] == 1 and run["summary"] is None
            assert "SLOSH_RUN_TIMEOUT_SECONDS = 2 s" in runaway["error"]
            assert seconds(runaway["started_at"], runaway["finished_at"]) < 2 + 3
            assert "solver.max_steps = 7000" in few["error"]
            budget = all_runs(c, sid, terminated_by="budget")
            assert [r["index"] for r in budget] == [0, 1]
    finally:
        svc.stop()


def test_cancel_and_delete_stop_runaway_runs_and_free_both_cpus(tmp_path):
    """With the default 5-s heartbeat: the workers' 0.5-s check of their runs sees the loss."""
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=2, SLOSH_CLAIM_BATCH="1", SLOSH_HEARTBEAT_SECONDS="5", SLOSH_LEASE_SECONDS="30")
    svc.start()
    try:
        with svc.client() as c:
            body = {"scenario": RUNAWAY, "grid": TWO_RUNS, "include_nominal": False}
            sid = c.post("/v1/sweeps", json=body).json()["id"]
            wait_until(lambda: len(executing(db)) == 2, 60, "both runaway runs computing")
            pids = worker_pids(db)
            assert c.post(f"/v1/sweeps/{sid}/cancel").status_code == 200
            assert wait_for(c, sid, timeout=5)["status"] == "cancelled"
            assert_idle_within(pids, 2.0)
            other = c.post("/v1/sweeps", json=body).json()["id"]
            wait_until(lambda: len(executing(db)) == 2, 60, "two more runaway runs computing")
            assert c.delete(f"/v1/sweeps/{other}").status_code == 204
            assert_idle_within(pids, 2.0)
            small = {"scenario": short_scenario(), "include_nominal": False}
            other = c.post("/v1/sweeps", json=small).json()["id"]
            assert wait_for(c, other, timeout=20)["status"] == "succeeded"
            assert [p for p in pids if alive(p)] == pids  # the same workers, not replacements
    finally:
        svc.stop()


def test_a_poison_run_fails_alone(tmp_path):
    """Whenever run 3 computes, its worker is killed: it fails after 3 attempts, alone."""
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    workers = Workers(db, 1, SLOSH_CLAIM_BATCH="8")
    try:
        with api.client() as c:
            body = sweep_body("poison")
            body["grid"] = small_grid([100.0, 200.0, 300.0, 400.0], 2)  # 8 runs: one claim batch
            sid = c.post("/v1/sweeps", json=body).json()["id"]
            poison = f"{sid}-3"
            killed: set[int] = set()  # a dead worker's run shows `executing` until its lease expires
            deadline = time.monotonic() + 120
            while c.get(f"/v1/runs/{poison}").json()["status"] != "failed":
                assert time.monotonic() < deadline, "the poison run never failed"
                for _run, pid in executing(db, poison):
                    if pid not in killed:
                        os.kill(pid, signal.SIGKILL)
                        killed.add(pid)
                time.sleep(0.01)
            kills = len(killed)
            sweep = wait_for(c, sid, timeout=120)
            assert sweep["runs"]["failed"] == 1 and sweep["runs"]["succeeded"] == 7, sweep
            runs = all_runs(c, sid)
            failed = [r for r in runs if r["status"] == "failed"]
            assert [r["id"] for r in failed] == [poison] and kills == 3
            assert "gave up after 3 attempts" in failed[0]["error"]
            assert all(r["attempts"] == 1 for r in runs if r["id"] != poison)
    finally:
        workers.stop()
        api.stop()


def test_sigkill_of_serve_leaves_no_worker_alive_mid_run(tmp_path):
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=2, SLOSH_CLAIM_BATCH="1").start()
    with svc.client() as c:
        body = {"scenario": RUNAWAY, "grid": TWO_RUNS, "include_nominal": False}
        sid = c.post("/v1/sweeps", json=body).json()["id"]
    wait_until(lambda: len(executing(db)) == 2, 60, "both runs computing")
    pids = worker_pids(db)
    svc.kill()
    killed = time.monotonic()
    wait_until(lambda: not any(alive(p) for p in pids), 5, "the workers to exit with their parent")
    assert time.monotonic() - killed < 5
    # they gave their runs back on the way out: queued again, not charged
    rows = db_rows(db, "SELECT status, tries, executing FROM runs WHERE sweep_seq = 1")
    assert rows == [("queued", 0, 0), ("queued", 0, 0)], (sid, rows)


def test_sigterm_of_serve_lets_the_current_run_finish_within_the_grace(tmp_path):
    """The run finishes and is stored: the end of serve's supervisor thread is not a second signal."""
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=1, SLOSH_SHUTDOWN_GRACE_SECONDS="60").start()
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json={"scenario": long_rigid_bus(), "include_nominal": False}).json()["id"]
    wait_until(lambda: executing(db), 60, "the run computing")
    assert svc.stop() == 0
    assert db_rows(db, "SELECT status, tries FROM runs") == [("succeeded", 1)], sid


def test_sigterm_stops_a_worker_mid_run_within_its_grace(tmp_path):
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    try:
        with api.client() as c:
            c.post("/v1/sweeps", json={"scenario": RUNAWAY, "include_nominal": False})
            workers = Workers(db, 1, SLOSH_SHUTDOWN_GRACE_SECONDS="2")
            wait_until(lambda: executing(db), 60, "the run computing")
            started = time.monotonic()
            assert workers.stop() == 0
            assert time.monotonic() - started < 2 + 5
            rows = db_rows(db, "SELECT status, tries, executing, worker_id FROM runs")
            assert rows == [("queued", 0, 0, None)]  # released, not charged
    finally:
        api.stop()


def test_a_finished_result_is_stored_while_a_long_run_of_its_batch_computes(tmp_path):
    """SLOSH_FLUSH_SECONDS bounds how long a result waits in its worker, long runs or not."""
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    try:
        with api.client() as c:
            grid = {
                "factors": [
                    {
                        "name": "case",
                        "levels": [
                            {"label": "short", "set": {"duration": 10.0}},
                            {"label": "long", "set": {"duration": 1.0e7, "output.interval": 1.0e6}},
                        ],
                    }
                ]
            }
            body = {"scenario": apollo(600.0), "grid": grid, "include_nominal": False}
            sid = c.post("/v1/sweeps", json=body).json()["id"]
            workers = Workers(db, 1, SLOSH_CLAIM_BATCH="2", SLOSH_FLUSH_SECONDS="0.5")
            try:
                wait_until(lambda: executing(db, f"{sid}-1"), 60, "the long run computing")
                short = wait_until(
                    lambda: c.get(f"/v1/runs/{sid}-0").json()["status"] == "succeeded", 5, "the short result"
                )
                assert short and executing(db, f"{sid}-1")  # stored while the long one still computes
            finally:
                workers.stop()
    finally:
        api.stop()


def test_repeated_signals_mid_run_stop_the_worker_at_once(tmp_path):
    """A second signal releases at once, however many follow (signals sent within a
    microsecond merge into one; these come 2 ms apart, so several handlers run)."""
    db = tmp_path / "slosh.db"
    api = ThreadedApi(db).start()
    try:
        with api.client() as c:
            c.post("/v1/sweeps", json={"scenario": RUNAWAY, "include_nominal": False})
        env = {k: v for k, v in os.environ.items() if not k.startswith("SLOSH_")}
        env.update(SLOSH_DB=str(db), SLOSH_LOG_LEVEL="warning", SLOSH_SHUTDOWN_GRACE_SECONDS="60")
        worker = subprocess.Popen([sys.executable, "-m", "slosh.worker"], env=env)
        try:
            wait_until(lambda: executing(db), 60, "the run computing")
            for _ in range(50):
                if worker.poll() is not None:
                    break
                os.kill(worker.pid, signal.SIGTERM)
                time.sleep(0.002)
            # gone in seconds, not after the 60-s grace: the second signal released its run
            # (-SIGTERM: a signal that came after Python restored the default handlers at exit)
            assert worker.wait(10) in (0, -signal.SIGTERM)
        finally:
            if worker.poll() is None:
                worker.kill()
        assert db_rows(db, "SELECT status, tries, executing FROM runs") == [("queued", 0, 0)]
    finally:
        api.stop()
