"""A compute thread that ignores its interrupt cannot wedge a worker, and one that is only
slow after the engine is not taken for wedged: real `slosh serve`.

Both engines read the interrupt before every step and every retry of one, so no scenario
is known to make them ignore it; the backstop for an unknown one is tested here with a
compute function that never stops (a busy loop, like a stuck compiled loop, burning CPU),
put in place of `slosh.execution.compute.compute` in the worker processes by a
`sitecustomize` module on their PYTHONPATH, for runs whose scenario lasts WEDGE_DURATION.

What the worker must do: interrupt the run at its budget, see after STOP_GRACE_SECONDS
that the thread still computes, fail the run as "budget" (naming the replaced worker),
give the rest of its batch back, and exit; the supervisor starts a fresh worker, which
computes the other runs. /v1/health shows the run computing, then over budget.
"""

from __future__ import annotations

from slosh.execution.compute import STOP_GRACE_SECONDS
from tests.service_helpers import Service, all_runs, short_scenario, sitecustomize_path, wait_for
from tests.worker.test_worker_faults import alive, wait_until

WEDGE_DURATION = 4.321  # s: the scenario's duration that marks a run to wedge
SLOW_DURATION = 5.432  # s: one that computes for real, then spends CPU seconds after the engine

SITECUSTOMIZE = f"""
import time

import slosh.execution.compute as process  # the one patch point: both executors read it at call time

_compute = process.compute


def compute(claim, interrupt):
    if claim.scenario.get("duration") == {SLOW_DURATION!r}:
        outcome = _compute(claim, interrupt)
        started = time.thread_time()
        while time.thread_time() - started < 3.0:  # as encoding a large history does
            sum(range(10_000))
        return outcome
    if claim.scenario.get("duration") != {WEDGE_DURATION!r}:
        return _compute(claim, interrupt)
    interrupt.running = True  # as simulate() does around the integration
    while True:  # CPU, and deaf to the interrupt: a stuck integration
        sum(range(10_000))


process.compute = compute
"""


def test_a_run_whose_thread_ignores_its_interrupt_fails_and_its_worker_is_replaced(tmp_path):
    path = sitecustomize_path(tmp_path, SITECUSTOMIZE)
    db = tmp_path / "slosh.db"
    svc = Service(db, workers=1, SLOSH_RUN_TIMEOUT_SECONDS="1", SLOSH_CLAIM_BATCH="8", PYTHONPATH=path)
    svc.start()
    try:
        with svc.client() as c:
            [before] = c.get("/v1/health").json()["worker_states"]
            # past its budget, but out of the engine: not wedged, and its result is kept
            slow = c.post(
                "/v1/sweeps", json={"scenario": short_scenario(SLOW_DURATION), "include_nominal": False}
            )
            assert wait_for(c, slow.json()["id"], timeout=60)["status"] == "succeeded"
            assert (
                alive(before["pid"])
                and c.get("/v1/health").json()["worker_states"][0]["pid"] == before["pid"]
            )
            wedged = c.post(
                "/v1/sweeps", json={"scenario": short_scenario(WEDGE_DURATION), "include_nominal": False}
            ).json()["id"]
            healthy = c.post("/v1/sweeps", json={"scenario": short_scenario(), "include_nominal": False})
            healthy = healthy.json()["id"]  # claimed in the same batch, behind the wedged run
            seen: list[tuple[str, str | None]] = []

            def failed() -> bool:
                for w in c.get("/v1/health").json()["worker_states"]:
                    seen.append((w["state"], w["run_id"]))
                return c.get(f"/v1/sweeps/{wedged}").json()["status"] == "failed"

            wait_until(failed, 60, "the wedged run failed")
            [run] = all_runs(c, wedged)
            assert run["terminated_by"] == "budget" and run["attempts"] == 1, run
            assert f"did not stop within {STOP_GRACE_SECONDS:g} s" in run["error"]
            assert "worker process was replaced" in run["error"]
            assert ("computing", run["id"]) in seen and ("over budget", run["id"]) in seen, seen
            assert wait_for(c, healthy, timeout=60)["status"] == "succeeded"
            [ok] = all_runs(c, healthy)
            assert ok["attempts"] == 1  # given back, not charged
            wait_until(lambda: not alive(before["pid"]), 10, "the wedged worker exited")

            def replaced() -> bool:  # (its state can still say "computing" the healthy run a moment)
                [after] = c.get("/v1/health").json()["worker_states"]
                return after["pid"] != before["pid"] and after["state"] in ("idle", "warming")

            wait_until(replaced, 30, "a new worker in the wedged one's place, idle")
    finally:
        svc.stop()
