"""The Dask executor with real processes on loopback: a `dask scheduler`, two
`dask worker --nworkers 1 --nthreads 1`, and `slosh serve` with SLOSH_EXECUTOR=dask.

- The same sweep gives byte-identical summaries (but for wall_time) and history blobs
  as the local executor.
- SIGKILL of a Dask worker mid-sweep: 0 runs lost, 0 duplicated, none charged an
  attempt (Dask runs the task again elsewhere), results identical to an undisturbed sweep.
- A poison run (its Dask worker dies whenever it computes it) fails alone.
- SIGKILL of the scheduler mid-sweep, then a new scheduler (and workers: `dask worker`
  exits when it loses its scheduler): the sweep finishes, 0 lost, 0 duplicated.
- Cancel stops the tasks in flight within a few seconds; the workers are idle and stay.
- SIGKILL of the executor: its tasks stop, a new executor takes the runs again after
  their leases expire, each charged one attempt.
- A task stops itself past SLOSH_RUN_TIMEOUT_SECONDS and at solver.max_steps.
- A task whose thread ignores its interrupt takes its Dask worker down (the nanny starts
  another), fails alone after ALLOWED_FAILURES + 1 deaths, and the service goes on.

The scheduler runs with `distributed.scheduler.allowed-failures` = 1 (default 3): a task
is run again after one death of its worker and given up after two, so that the poison
test needs two kills, not four; and with `worker-saturation` = 1.0, as docs/scale-out.md
advises (default 1.1): with SLOSH_DASK_IN_FLIGHT 3 the scheduler queues the tasks and a
worker holds only the one it computes, so a death counts against that one alone, as a
local worker's death charges only the run it computes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip(
    "distributed",
    reason="the Dask executor's tests need `distributed` (pip install -e '.[test,dask]')",
)

from slosh.settings import Settings  # noqa: E402
from slosh.store import Claim  # noqa: E402
from tests.service_helpers import (  # noqa: E402
    ROOT,
    Service,
    _clean_env,
    all_runs,
    db_rows,
    free_port,
    short_scenario,
    sitecustomize_path,
    small_grid,
    wait_for,
)
from tests.worker.test_worker_limits import RUNAWAY, apollo, assert_idle_within  # noqa: E402

ALLOWED_FAILURES = 1
# About 0.4 s of compute per run under the reference engine: long enough to be killed mid-run.
SLOW = 20.0


def dask_command() -> list[str]:
    script = Path(sys.executable).with_name("dask")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dask"]


def wait_until(predicate, timeout: float = 60.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class Cluster:
    """A real `dask scheduler` and `dask worker` processes on loopback, each in its own
    process group (so that only they are ever signalled)."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.env = {
            **_clean_env(),
            "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(ALLOWED_FAILURES),
            "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
        }
        self._client = None
        self._started = 0

    def _popen(self, name: str, *args: str) -> subprocess.Popen:
        self._started += 1
        log = open(self.logs / f"{self._started:02d}-{name}.log", "w")  # noqa: SIM115 (kept by the process)
        return subprocess.Popen(
            [*dask_command(), *args], env=self.env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip

    def start_scheduler(self) -> None:
        self.scheduler = self._popen(
            "scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"
        )

    def start_workers(self, n: int = 2) -> None:
        for i in range(n):
            flags = [
                "--nworkers",
                "1",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--name",
                f"w{self._started}-{i}",
            ]
            flags += ["--local-directory", str(self.logs / "dask-scratch")]
            self.workers.append(self._popen("worker", "worker", self.address, *flags))

    def client(self):
        """This test's own Client (to look at the cluster), made again after a new scheduler."""
        if self._client is None or self._client.status != "running":
            if self._client is not None:
                self._client.close(timeout=2)
            self._client = distributed.Client(self.address, timeout=30, set_as_default=False)
        return self._client

    def wait_for_workers(self, n: int = 2, timeout: float = 60) -> None:
        self.client().wait_for_workers(n, timeout=timeout)

    def worker_pids(self) -> dict[str, int]:
        """Dask worker address -> the pid of the process that computes (the nanny's child)."""
        return self.client().run(os.getpid)

    def executing(self) -> dict[str, list[str]]:
        """Dask worker address -> the keys it is computing now (asked of the workers themselves),
        cancelled ones included: a task Dask has cancelled computes on until it returns."""

        def executing_here(dask_worker) -> list[str]:
            computing = ("executing", "long-running", "cancelled", "resumed")
            return [str(k) for k, ts in dask_worker.state.tasks.items() if ts.state in computing]

        return self.client().run(executing_here)

    def computes(self, address: str, key: str) -> bool:
        """Whether the Dask worker at `address` is computing `key` now (False if it is gone)."""

        def computing(dask_worker) -> bool:
            ts = dask_worker.state.tasks.get(key)
            return ts is not None and ts.state == "executing"

        try:
            return self.client().run(computing, workers=[address])[address]
        except Exception:
            return False

    def kill_scheduler(self) -> None:
        assert self.scheduler is not None
        if self._client is not None:
            self._client.close(timeout=1)
            self._client = None
        os.killpg(self.scheduler.pid, signal.SIGKILL)
        self.scheduler.wait(10)

    def stop(self) -> None:
        if self._client is not None:
            self._client.close(timeout=2)
        for proc in [*self.workers, self.scheduler]:
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in [*self.workers, self.scheduler]:
            if proc is None:
                continue
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    cluster = Cluster(tmp_path_factory.mktemp("dask"))
    cluster.start_scheduler()
    cluster.start_workers(2)
    try:
        cluster.wait_for_workers(2)
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(scope="module")
def dask_service(cluster, tmp_path_factory):
    """`slosh serve` on the cluster (one executor process, registered as the store's worker)."""
    db = tmp_path_factory.mktemp("served") / "slosh.db"
    service = Service(db, workers=1, SLOSH_EXECUTOR="dask", SLOSH_DASK_SCHEDULER=cluster.address).start()
    try:
        yield service
    finally:
        assert service.stop() == 0


@pytest.fixture
def ready(cluster, dask_service):
    """The shared cluster with both its workers (a killed one is restarted by its nanny)."""
    cluster.wait_for_workers(2)
    return cluster, dask_service


def slow_sweep(name: str, cf: list[float] | None = None) -> dict:
    return {
        "name": name,
        "scenario": short_scenario(SLOW),
        "grid": small_grid(cf or [100.0, 200.0, 300.0, 400.0, 500.0, 600.0], 2),
        "engine": "reference",
        "include_nominal": False,
    }


def stored(db: Path, sweep_id: str) -> dict[str, tuple[str, bytes | None]]:
    """Run (its id without the sweep's) -> (its stored summary's JSON text without
    wall_time, its stored history blob), as the database holds them."""
    rows = db_rows(
        db,
        "SELECT substr(r.id, length(s.id) + 2), res.summary, h.blob FROM runs r"
        " JOIN sweeps s ON s.seq = r.sweep_seq JOIN results res ON res.run_seq = r.seq"
        " LEFT JOIN histories h ON h.run_seq = r.seq WHERE s.id = ?",
        (sweep_id,),
    )
    out = {}
    for run, text, blob in rows:
        summary = json.loads(text)
        assert isinstance(summary.pop("wall_time"), float)
        out[run] = (json.dumps(summary), blob)  # the stored text less one field, key order kept
    return out


def assert_each_run_once(db: Path, sweep_id: str, runs: int) -> list[tuple]:
    """Every run of the sweep succeeded with exactly one stored result; its (status, tries)."""
    rows = db_rows(
        db,
        "SELECT r.status, r.tries, COUNT(res.run_seq) FROM runs r JOIN sweeps s ON s.seq = r.sweep_seq"
        " LEFT JOIN results res ON res.run_seq = r.seq WHERE s.id = ? GROUP BY r.seq",
        (sweep_id,),
    )
    assert len(rows) == runs
    assert all(status == "succeeded" and n == 1 for status, _tries, n in rows), rows
    return rows


def test_same_sweep_gives_the_same_bytes_as_the_local_executor(ready, tmp_path):
    cluster, dask_service = ready
    body = {
        "name": "same",
        "scenario": short_scenario(3.0),
        "grid": small_grid([100.0, 200.0, 300.0], 2),
        "include_nominal": True,
    }
    local = Service(tmp_path / "local.db", workers=1).start()
    try:
        with local.client() as c:
            local_id = c.post("/v1/sweeps", json=body).json()["id"]
            assert wait_for(c, local_id)["status"] == "succeeded"
    finally:
        assert local.stop() == 0
    with dask_service.client() as c:
        dask_id = c.post("/v1/sweeps", json=body).json()["id"]
        assert wait_for(c, dask_id)["status"] == "succeeded"
    here, there = stored(local.db, local_id), stored(dask_service.db, dask_id)
    assert len(here) == 6 + 2 and all(blob for _s, blob in here.values())
    assert here == there  # summaries byte for byte (less wall_time), histories byte for byte
    # computed by the executor's tasks, not by a local worker
    workers = db_rows(dask_service.db, "SELECT DISTINCT worker_id FROM results")
    assert all(w.startswith("dask@") for (w,) in workers), workers


def test_sigkill_of_a_dask_worker_mid_sweep_loses_and_duplicates_nothing(ready):
    cluster, svc = ready
    pids = cluster.worker_pids()
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json=slow_sweep("disturbed")).json()["id"]
        busy = wait_until(lambda: [a for a, k in cluster.executing().items() if k], 60, "a task computing")
        os.kill(pids[busy[0]], signal.SIGKILL)
        assert wait_for(c, sid, timeout=60)["status"] == "succeeded"
        rows = assert_each_run_once(svc.db, sid, 12)
        assert all(tries == 1 for _status, tries, _n in rows), rows  # Dask's retry charges no attempt
        assert all(r["attempts"] == 1 for r in all_runs(c, sid))
        ref = c.post("/v1/sweeps", json=slow_sweep("undisturbed")).json()["id"]
        cluster.wait_for_workers(2)  # the nanny restarted the killed one
        assert wait_for(c, ref, timeout=60)["status"] == "succeeded"
    assert stored(svc.db, sid) == stored(svc.db, ref)
    assert pids[busy[0]] not in cluster.worker_pids().values()


def test_a_poison_run_fails_alone(ready):
    """Whenever run 3 computes, its Dask worker is killed: the scheduler gives it up after
    ALLOWED_FAILURES + 1 deaths (KilledWorker) and the run fails alone; the others succeed."""
    cluster, svc = ready
    # Run 3 computes for about 40 s (the others for about 0.4 s), so that this test sees it
    # computing on each worker it goes to, however slowly a loaded machine lets it look
    # (asking that worker alone: quick); killed each time, it never computes that long.
    levels = [
        {"label": f"r{i}", "set": {"tanks.0.friction_coefficient": 100.0 + 50 * i, "duration": SLOW}}
        for i in range(8)
    ]
    levels[3]["set"]["duration"] = 100 * SLOW
    body = {**slow_sweep("poison"), "grid": {"factors": [{"name": "case", "levels": levels}]}}
    pids: dict[str, int] = {}
    killed: set[int] = set()
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json=body).json()["id"]
        poison = f"slosh-{sid}-3-a1"
        deadline = time.monotonic() + 120  # a hang's guard: the test takes a few seconds
        while (status := c.get(f"/v1/runs/{sid}-3").json()["status"]) != "failed":
            assert status != "succeeded", f"the poison run finished before {ALLOWED_FAILURES + 1} kills"
            assert time.monotonic() < deadline, "the poison run never failed"
            for address, keys in cluster.client().processing().items():
                if poison in keys and cluster.computes(address, poison):
                    if address not in pids:
                        pids[address] = cluster.client().run(os.getpid, workers=[address])[address]
                    if pids[address] not in killed:
                        os.kill(pids[address], signal.SIGKILL)
                        killed.add(pids[address])
            time.sleep(0.02)
        sweep = wait_for(c, sid, timeout=60)
        assert sweep["runs"]["failed"] == 1 and sweep["runs"]["succeeded"] == 7, sweep
        runs = all_runs(c, sid)
    assert len(killed) == ALLOWED_FAILURES + 1
    [failed] = [r for r in runs if r["status"] == "failed"]
    assert failed["id"] == f"{sid}-3"
    assert f"gave up after {ALLOWED_FAILURES + 1} Dask workers died" in failed["error"]
    assert all(r["attempts"] == 1 for r in runs)


def test_cancel_stops_the_tasks_in_flight_within_seconds(ready):
    """Eight runaway runs: six in flight (SLOSH_DASK_IN_FLIGHT 3 x 2 threads), two computing;
    cancel stops the two within seconds, and the workers are idle, the same processes."""
    cluster, svc = ready
    levels = [100, 200, 300, 400, 500, 600, 700, 800]
    body = {
        "scenario": RUNAWAY,
        "grid": {"factors": [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": levels}]},
        "include_nominal": False,
    }
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json=body).json()["id"]
        try:
            wait_until(lambda: all(cluster.executing().values()), 60, "both Dask workers computing")
            # in flight, and begun when submitted: six (the other two claimed, waiting their turn)
            assert len(db_rows(svc.db, "SELECT id FROM runs WHERE executing = 1")) == 6
            # queued on the scheduler but for one per worker thread (worker-saturation 1.0)
            assert sum(len(keys) for keys in cluster.client().processing().values()) == 2
            assert c.get(f"/v1/sweeps/{sid}").json()["runs"]["running"] == 8
            pids = cluster.worker_pids()
            cancelled = time.monotonic()
            assert c.post(f"/v1/sweeps/{sid}/cancel").status_code == 200
            assert wait_for(c, sid, timeout=5)["status"] == "cancelled"
            wait_until(lambda: not any(cluster.executing().values()), 5, "the tasks to stop")
            assert time.monotonic() - cancelled < 3.0
            assert_idle_within(list(pids.values()), 0.5)
            assert not any(cluster.client().processing().values())  # nothing left for the scheduler either
            small = {"scenario": short_scenario(), "include_nominal": False}
            other = c.post("/v1/sweeps", json=small).json()["id"]
            assert wait_for(c, other, timeout=20)["status"] == "succeeded"
        finally:  # runaway runs: never leave them to the next test (cancel is idempotent)
            c.post(f"/v1/sweeps/{sid}/cancel")
    assert cluster.worker_pids() == pids  # the same workers, not replacements


def test_a_task_stops_itself_at_its_budget_and_its_max_steps(ready):
    """The task alone (no executor): SLOSH_RUN_TIMEOUT_SECONDS and solver.max_steps, as locally."""
    from slosh.executors.remote import expected_versions, run_task, task_input

    cluster, _svc = ready
    settings = Settings(run_timeout_seconds=1.0)
    few = apollo(600.0)
    few["solver"]["max_steps"] = 7000
    tasks = [
        task_input(Claim(i, f"budget-{i}", 1, scenario, "fast", False, None), settings, expected_versions())
        for i, scenario in enumerate((RUNAWAY, few))
    ]
    started = time.monotonic()
    runaway, steps = [f.result(timeout=10) for f in cluster.client().map(run_task, tasks, pure=False)]
    assert time.monotonic() - started < 1.0 + 3.0
    assert runaway.terminated_by == "budget" and runaway.summary is None
    assert "SLOSH_RUN_TIMEOUT_SECONDS = 1 s" in runaway.error and 1.0 <= runaway.seconds < 1.5
    assert steps.terminated_by == "budget" and "solver.max_steps = 7000" in steps.error
    assert runaway.worker in cluster.worker_pids()


def test_sigkill_of_the_executor_stops_its_tasks_and_charges_each_run_once(ready):
    """The scheduler drops a dead client's futures (their tasks stop); the supervisor starts
    a new executor, which takes the runs again when their leases expire: one attempt each."""
    cluster, svc = ready
    two = [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": [100, 200]}]
    body = {"scenario": RUNAWAY, "grid": {"factors": two}, "include_nominal": False}
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json=body).json()["id"]
        try:
            wait_until(lambda: all(cluster.executing().values()), 60, "both Dask workers computing")
            [(pid,)] = db_rows(svc.db, "SELECT pid FROM workers")
            os.kill(pid, signal.SIGKILL)
            wait_until(lambda: not any(cluster.executing().values()), 5, "the dead executor's tasks to stop")
            wait_until(lambda: all(cluster.executing().values()), 30, "the runs computing again")
            rows = db_rows(
                svc.db,
                "SELECT r.tries, w.pid FROM runs r JOIN sweeps s ON s.seq = r.sweep_seq"
                " JOIN workers w ON w.id = r.worker_id WHERE s.id = ?",
                (sid,),
            )
            assert [tries for tries, _pid in rows] == [1, 1] and all(p != pid for _t, p in rows), rows
        finally:  # runaway runs: never leave them to the next test
            assert c.post(f"/v1/sweeps/{sid}/cancel").status_code == 200
            wait_until(lambda: not any(cluster.executing().values()), 5, "the tasks to stop")


def test_sigkill_of_the_scheduler_mid_sweep_then_a_new_one(ready):
    """The runs in flight go back to the queue (not charged) and the executor reconnects."""
    cluster, svc = ready
    old = list(cluster.workers)
    with svc.client() as c:
        sid = c.post("/v1/sweeps", json=slow_sweep("scheduler killed")).json()["id"]
        wait_until(lambda: c.get(f"/v1/sweeps/{sid}").json()["runs"]["succeeded"] >= 2, 60, "2 results")
        cluster.kill_scheduler()
        assert c.get(f"/v1/sweeps/{sid}").json()["runs"]["succeeded"] < 12  # mid-sweep
        # `dask worker` exits when it loses its scheduler: a site restarts it (systemd, a
        # batch job, a Kubernetes deployment); here the test does.
        wait_until(lambda: all(p.poll() is not None for p in old), 20, "the old workers to exit")
        cluster.start_scheduler()
        cluster.start_workers(2)
        assert wait_for(c, sid, timeout=60)["status"] == "succeeded"
    rows = assert_each_run_once(svc.db, sid, 12)
    assert all(tries == 1 for _status, tries, _n in rows), rows  # released, not charged


def test_a_task_whose_thread_ignores_its_interrupt_takes_its_dask_worker_down_not_the_service(tmp_path):
    """A compute that never stops (tests/worker/test_wedged_worker.py's stand-in, through a
    sitecustomize on the Dask workers' PYTHONPATH): 1.5 s after its budget its Dask worker
    exits and the nanny starts another; after ALLOWED_FAILURES + 1 such deaths the run fails
    alone (KilledWorker), the other sweeps end as they should (one numerically, as
    tests/worker/test_numerical_runs.py's) and the cluster has its two workers."""
    from tests.worker import test_numerical_runs as numerical
    from tests.worker.test_wedged_worker import SITECUSTOMIZE, WEDGE_DURATION

    path = sitecustomize_path(tmp_path, SITECUSTOMIZE + numerical.SITECUSTOMIZE)
    cluster = Cluster(tmp_path)
    cluster.env["PYTHONPATH"] = path
    cluster.start_scheduler()
    cluster.start_workers(2)
    svc = None
    try:
        cluster.wait_for_workers(2)
        svc = Service(
            tmp_path / "slosh.db", workers=1, SLOSH_EXECUTOR="dask", SLOSH_DASK_SCHEDULER=cluster.address,
            SLOSH_RUN_TIMEOUT_SECONDS="1",
        ).start()  # fmt: skip
        first = set(cluster.worker_pids().values())
        with svc.client() as c:
            wedged = {"scenario": short_scenario(WEDGE_DURATION), "include_nominal": False}
            wedged = c.post("/v1/sweeps", json=wedged).json()["id"]
            healthy = c.post("/v1/sweeps", json={"scenario": short_scenario(), "include_nominal": False})
            nan = {"scenario": short_scenario(numerical.NAN_DURATION), "include_nominal": False}
            nan = c.post("/v1/sweeps", json=nan).json()["id"]
            assert wait_for(c, healthy.json()["id"], timeout=60)["status"] == "succeeded"
            assert wait_for(c, nan, timeout=60)["status"] == "failed"
            [failed] = all_runs(c, nan)  # the engine's numerical failure, on a Dask worker
            assert failed["terminated_by"] == "numerical" and "at t = 3.31543 s" in failed["error"], failed
            assert wait_for(c, wedged, timeout=120)["status"] == "failed"
            [run] = all_runs(c, wedged)
        assert f"gave up after {ALLOWED_FAILURES + 1} Dask workers died" in run["error"], run
        cluster.wait_for_workers(2)
        assert len(first - set(cluster.worker_pids().values())) >= 1  # replaced, not wedged
    finally:
        if svc is not None:
            svc.stop()
        cluster.stop()
