"""Submissions bounded before they cost: the body limit (SLOSH_MAX_BODY_BYTES), the
expansion's cost (SLOSH_MAX_EXPANSION_VALUES), and runs streamed into the store that are
the runs the in-memory expansion stored (tests/app/golden_expansion.py)."""

from __future__ import annotations

import json

import httpx
import pytest

from slosh.app.factory import create_app
from slosh.scenario import Scenario
from slosh.settings import Settings
from slosh.sweeps import Grid
from slosh.sweeps.grid import expansion_cost, json_values
from tests.app import golden_expansion
from tests.app.test_api_contract import assert_problem, locs
from tests.service_helpers import InProcess, Service, short_scenario, small_grid

BODY_LIMIT = 20_000  # bytes: a short scenario's body is about 1.5 kB
VALUE_LIMIT = 10_000  # scenario values: 4 runs of the short scenario with nominal (about 1,600) fit

# What the sweeps of golden_expansion.bodies() stored before expansion streamed: (rows, digest).
BEFORE_STREAMING = {
    "grid": (6, "5299d06392e3f412cb7d439e7eb9ace92b1b2b229e1139cce2714f5325c0ceb5"),
    "distinct_nominal": (12, "1b5eecc722c5b1d9fd818b23f395afd617e839bc3b7bc2ba94a8d42380fb2e12"),
    "monte_carlo": (15, "4df97a4ec959eddee8e6ff76035af6494a8c376fb063164f88611cac845cea41"),
}
JSON = {"Content-Type": "application/json"}


@pytest.fixture
def api(tmp_path) -> InProcess:
    db = tmp_path / "slosh.db"
    settings = Settings(db=str(db), workers=0, max_body_bytes=BODY_LIMIT, max_expansion_values=VALUE_LIMIT)
    return InProcess(create_app(settings), db)


def _padded(size: int) -> bytes:
    """A valid sweep body of `size` bytes (whitespace after its last value)."""
    small = json.dumps({"scenario": short_scenario(), "history": "summary"}).encode()
    return small[:-1] + b" " * (size - len(small)) + b"}"


async def _chunks(data: bytes, size: int = 4096):
    for i in range(0, len(data), size):
        yield data[i : i + size]


def _assert_body_refused(r: httpx.Response) -> dict:
    problem = assert_problem(r, 413)
    assert "SLOSH_MAX_BODY_BYTES" in problem["detail"] and str(BODY_LIMIT) in problem["detail"]
    assert problem["type"].endswith(":too-large") and locs(problem) == [["body"]]
    return problem


def test_a_body_over_the_limit_is_a_413_by_its_length_and_nothing_is_stored(api):
    r = api.post("/v1/sweeps", content=_padded(BODY_LIMIT + 1), headers=JSON)
    problem = _assert_body_refused(r)
    assert f"its Content-Length is {BODY_LIMIT + 1}" in problem["detail"]
    assert api.stored() == (0, 0)


def test_a_chunked_body_over_the_limit_is_a_413_as_its_bytes_arrive(api):
    r = api.post("/v1/sweeps", content=_chunks(_padded(BODY_LIMIT + 1)), headers=JSON)  # no length
    problem = _assert_body_refused(r)
    assert "bytes had come when it was cut off" in problem["detail"]
    assert api.stored() == (0, 0)


def test_a_body_at_the_limit_is_read_either_way(api):
    body = _padded(BODY_LIMIT)
    assert api.post("/v1/sweeps", content=body, headers=JSON).status_code == 202
    assert api.post("/v1/sweeps", content=_chunks(body), headers=JSON).status_code == 202
    assert api.stored() == (2, 4)  # each: its run and its nominal baseline


def test_a_chunked_body_over_the_limit_through_slosh_serve(tmp_path):
    """uvicorn passes a body without Content-Length in chunks; the count stops it."""
    svc = Service(tmp_path / "slosh.db", workers=0, SLOSH_MAX_BODY_BYTES=str(BODY_LIMIT)).start()
    try:
        with svc.client() as c:
            r = c.post("/v1/sweeps", content=iter([_padded(BODY_LIMIT + 1)]), headers=JSON)
            assert "bytes had come when it was cut off" in _assert_body_refused(r)["detail"]
            r = c.post("/v1/sweeps", content=_padded(10 * BODY_LIMIT), headers=JSON)
            assert "Content-Length" in _assert_body_refused(r)["detail"]
            assert c.post("/v1/sweeps", json={"scenario": short_scenario()}).status_code == 202
    finally:
        svc.stop()


def _pulses(n: int) -> dict:
    scenario = short_scenario()
    scenario["schedule"] = [{"thruster": "roll", "on": 0.01 * i, "off": 0.01 * i + 0.005} for i in range(n)]
    return scenario


def test_an_expansion_over_the_cost_limit_is_a_413_naming_limit_and_estimate(api):
    body = {"scenario": _pulses(300), "grid": small_grid(), "history": "summary"}  # 12 documents x ~1,330
    r = api.post("/v1/sweeps", json=body)
    problem = assert_problem(r, 413)
    base = Scenario.model_validate(body["scenario"]).model_dump(mode="json")  # as the service has it
    cost = expansion_cost(base, Grid.model_validate(body["grid"]), include_nominal=True)
    assert cost.values > VALUE_LIMIT
    assert f"about {cost.values} scenario values" in problem["detail"]
    assert f"the limit is {VALUE_LIMIT} (SLOSH_MAX_EXPANSION_VALUES)" in problem["detail"]
    assert f"{cost.documents} scenario documents for 4 runs" in problem["detail"]
    assert problem["type"].endswith(":too-large") and locs(problem) == [["body"]]
    assert api.stored() == (0, 0)
    # the same scenario fits with fewer runs, or without the nominal baselines
    assert api.post("/v1/sweeps", json={**body, "grid": small_grid(fills=1)}).status_code == 202
    assert api.post("/v1/sweeps", json={**body, "include_nominal": False}).status_code == 202


def test_the_cost_counts_what_expansion_builds():
    """Documents: each run, twice more for its nominal baseline, twice for a verify re-run;
    values: the base's plus the largest level of each factor (a level may set a schedule)."""
    base = _pulses(10)
    grid = Grid.model_validate(small_grid())
    plain = expansion_cost(base, grid, include_nominal=False)
    assert (plain.runs, plain.documents) == (4, 4)
    assert expansion_cost(base, grid, include_nominal=True).documents == 12
    assert expansion_cost(base, grid, include_nominal=False, verify_fraction=0.5).documents == 8
    schedule = [{"thruster": "roll", "on": 1.0 * i, "off": 1.0 * i + 0.5} for i in range(50)]
    levels = {"factors": [{"name": "s", "path": "schedule", "values": [[], schedule]}]}
    longer = expansion_cost(base, Grid.model_validate(levels), include_nominal=False)
    assert longer.values_per_run == json_values(base) + 1 + 50 * 4  # the list and its 50 firings
    assert (
        expansion_cost(_pulses(20), grid, include_nominal=False).values_per_run == plain.values_per_run + 40
    )


def test_the_shipped_presets_are_far_below_the_default_cost_limit(tmp_path):
    api = InProcess(create_app(Settings(db=str(tmp_path / "slosh.db"), workers=0)), tmp_path / "slosh.db")
    for preset in ("apollo-sm-jettison", "apollo-sm-jettison-mc", "apollo-sm-two-tank"):
        r = api.post("/v1/sweeps", json={"preset": preset, "history": "summary"})
        assert r.status_code == 202, r.text


@pytest.mark.parametrize("name", list(BEFORE_STREAMING))
def test_streamed_runs_are_the_runs_stored_before(tmp_path, name):
    db = tmp_path / "slosh.db"
    api = InProcess(create_app(Settings(db=str(db), workers=0)), db)
    r = api.post("/v1/sweeps", json=golden_expansion.bodies()[name])
    assert r.status_code == 202, r.text
    assert golden_expansion.stored_digest(db, r.json()["id"]) == BEFORE_STREAMING[name]


def test_an_invalid_run_late_in_the_stream_stores_nothing(tmp_path):
    """The last grid cell is invalid: the runs before it were inserted, and rolled back."""
    db = tmp_path / "slosh.db"
    api = InProcess(create_app(Settings(db=str(db), workers=0)), db)
    grid = {
        "factors": [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": [100.0, 200.0, -1.0]}]
    }
    problem = assert_problem(api.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid}), 422)
    assert locs(problem) == [["body", "grid", "factors", 0, "values", 2]]
    assert api.stored() == (0, 0)


def test_a_storage_refusal_after_the_last_run_stores_nothing(tmp_path):
    db = tmp_path / "slosh.db"
    api = InProcess(create_app(Settings(db=str(db), workers=0, max_sweep_bytes=10_000)), db)
    problem = assert_problem(
        api.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid()}), 413
    )
    assert "SLOSH_MAX_SWEEP_BYTES" in problem["detail"]
    assert "6 runs with history" in problem["detail"]  # 4 grid runs and 2 nominal baselines
    assert api.stored() == (0, 0)


def test_idempotency_keys_with_streamed_runs(tmp_path):
    """A replay gives the first sweep; another body under the key is refused, an invalid one
    as invalid (its own 422 first, as when every run was made before the insert)."""
    db = tmp_path / "slosh.db"
    api = InProcess(create_app(Settings(db=str(db), workers=0)), db)
    key = {"Idempotency-Key": "k-1"}
    body = {"scenario": short_scenario(), "grid": small_grid(), "history": "summary"}
    first = api.post("/v1/sweeps", json=body, headers=key)
    assert first.status_code == 202 and api.stored() == (1, 6)
    assert api.post("/v1/sweeps", json=body, headers=key).json()["id"] == first.json()["id"]
    other = api.post("/v1/sweeps", json={**body, "grid": small_grid(fills=1)}, headers=key)
    assert assert_problem(other, 422)["type"].endswith(":idempotency-key-reused")
    bad = {**body, "grid": small_grid(cf=[100.0, -1.0])}
    assert locs(assert_problem(api.post("/v1/sweeps", json=bad, headers=key), 422)) == [
        ["body", "grid", "factors", 0, "values", 1]
    ]
    assert api.stored() == (1, 6)
