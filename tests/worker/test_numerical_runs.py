"""Issue 21's first reproduction through a real `slosh serve`: refused at POST now, and the
engine's numerical failure, where it still happens, is a named failure, not a wedge.

- The body that hung a worker for good (the Apollo preset's scenario, particle mass
  1e-20 lbm, history summary, no nominal) is a 422 naming the field; nothing is stored.
- The same physics past validation (a `sitecustomize` on the workers' PYTHONPATH hands
  the engine, for runs lasting NAN_DURATION, the scenario with that particle mass, as
  only a bug of validation could): the run fails with terminated_by "numerical" and an
  error saying what went non-finite and when, the runs filter finds it, and the same
  worker computes the next run.
"""

from __future__ import annotations

import copy

from slosh.presets import get_preset
from tests.service_helpers import Service, all_runs, short_scenario, sitecustomize_path, wait_for

NAN_DURATION = 6.543  # s: the scenario's duration that marks a run to compute with 1e-20 lbm

SITECUSTOMIZE = f"""
import slosh.engine as engine

_simulate = engine.simulate


def simulate(scenario, **kwargs):
    if scenario.duration == {NAN_DURATION!r}:  # past validation, as only a bug of it could
        si = scenario.to_si()
        tank = si.tanks[0]
        particle = tank.particle.model_copy(update={{"mass": 1e-20}})
        scenario = si.model_copy(update={{"tanks": [tank.model_copy(update={{"particle": particle}})]}})
    return _simulate(scenario, **kwargs)


engine.simulate = simulate
"""


def test_the_issue_body_is_refused_and_a_numerical_failure_is_named(tmp_path):
    path = sitecustomize_path(tmp_path, SITECUSTOMIZE)
    svc = Service(tmp_path / "slosh.db", workers=1, PYTHONPATH=path).start()
    try:
        with svc.client() as c:
            scenario = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
            scenario["tanks"][0]["particle"]["mass"] = 1e-20
            body = {"scenario": scenario, "history": "summary", "include_nominal": False}
            refused = c.post("/v1/sweeps", json=body)
            assert refused.status_code == 422, refused.text
            [error] = refused.json()["errors"]
            assert error["loc"] == ["body", "scenario", "tanks", 0, "particle", "mass"]
            assert "1e-13" in error["msg"] and "lbm" in error["msg"]
            assert c.get("/v1/sweeps").json()["sweeps"] == []

            [pid] = [w["pid"] for w in c.get("/v1/health").json()["worker_states"]]
            sid = c.post(
                "/v1/sweeps", json={"scenario": short_scenario(NAN_DURATION), "include_nominal": False}
            )
            sid = sid.json()["id"]
            assert wait_for(c, sid, timeout=60)["status"] == "failed"
            [run] = all_runs(c, sid)
            assert run["terminated_by"] == "numerical" and run["summary"] is None and run["attempts"] == 1
            assert run["error"].startswith("numerical: the error estimate of every step size tried")
            assert "at t = 3.31543 s" in run["error"]
            assert [r["id"] for r in all_runs(c, sid, terminated_by="numerical")] == [run["id"]]
            healthy = c.post("/v1/sweeps", json={"scenario": short_scenario(), "include_nominal": False})
            assert wait_for(c, healthy.json()["id"], timeout=60)["status"] == "succeeded"
            assert [w["pid"] for w in c.get("/v1/health").json()["worker_states"]] == [pid]
    finally:
        svc.stop()
