"""Two review findings pinned through the API, neither needing the engine: the tally's verify
block reports the true median of an even count of closest-approach spreads, and an
Idempotency-Key compares the grid of the request it was used with."""

from __future__ import annotations

import pytest

from slosh.app import create_app
from slosh.settings import Settings
from slosh.store import NewRun, Store
from tests.app.test_api_contract import assert_problem, locs
from tests.service_helpers import InProcess, short_scenario, small_grid

LEASE = dict(lease_seconds=60.0, max_attempts=3)
# Closest approaches (m) of the grid runs and their verify re-runs; binary fractions, so that
# each spread |grid - verify| is exact. The last grid run never came back: no spread.
GRID_CLOSEST = [8.0, 8.0, 8.0, 8.0, None]
VERIFY_CLOSEST = [8.25, 8.5, 9.0, 10.0, 3.0]
SPREADS = [0.25, 0.5, 1.0, 2.0]  # an even count: the median is the mean of 0.5 and 1.0


def _summary(closest: float | None) -> dict:
    return {
        "retrograde": False,
        "terminated_by": "duration",
        "incomplete": False,
        "contacts": 1,
        "separations": 1,
        "closest_approach": closest,
    }


@pytest.fixture
def verified(tmp_path) -> tuple[InProcess, str]:
    """A finished sweep of five grid runs, each re-run once, every pair succeeded and settled
    (same flag and event counts), served by an app over its store."""
    store = Store(str(tmp_path / "s.db"))
    n = len(GRID_CLOSEST)
    runs = [NewRun(i, False, {"C_f": 100 * i}, [i], {"run": i}) for i in range(n)]
    runs += [NewRun(i, False, {"C_f": 100 * i}, [i], {"verify": i}, verify=True) for i in range(n)]
    store.create_sweep(
        sweep_id="m",
        name=None,
        request={},
        factors=[{"name": "C_f", "kind": "values", "levels": [100 * i for i in range(n)]}],
        store_history=False,
        engine="fast",
        runs=runs,
    )
    for claim in store.claim("W", batch=100, **LEASE):
        tail = claim.run_id.rsplit("-", 1)[1]
        i = int(tail.lstrip("v"))
        closest = VERIFY_CLOSEST[i] if tail.startswith("v") else GRID_CLOSEST[i]
        assert store.complete(claim, "W", _summary(closest), None)
    return InProcess(create_app(Settings(db=store.path, workers=0))), "m"


def test_the_verify_block_reports_the_true_median_of_an_even_count_of_spreads(verified):
    """With an even count of closest-approach spreads the median is the mean of the two middle
    ones (0.75 here), neither middle element (0.5, 1.0); the pair without a closest approach
    is verified but has no spread."""
    api, sweep_id = verified
    r = api.get(f"/v1/sweeps/{sweep_id}/tally")
    assert r.status_code == 200, r.text
    verify = r.json()["verify"]
    assert (verify["runs"], verify["pending"], verify["verified"], verify["settled"]) == (5, 0, 5, 5)
    assert verify["flag_changes"] == verify["event_count_changes"] == 0
    spread = verify["closest_approach_spread"]
    assert spread == {"runs": len(SPREADS), "median": 0.75, "max": 2.0}
    assert spread["median"] not in SPREADS


@pytest.fixture
def api(tmp_path) -> InProcess:
    db = tmp_path / "slosh.db"
    return InProcess(create_app(Settings(db=str(db), workers=0)), db)


def test_an_idempotency_key_reused_with_another_grid_is_a_422(api):
    """The grid is part of the request a key stands for: the same key with the same scenario
    but other factor values (the same number of runs) is refused, and stores nothing."""
    key = {"Idempotency-Key": "grid-key"}
    body = {"scenario": short_scenario(), "grid": small_grid(cf=[100.0, 300.0]), "history": "summary"}
    first = api.post("/v1/sweeps", json=body, headers=key)
    assert first.status_code == 202, first.text
    stored = api.stored()
    other = api.post("/v1/sweeps", json={**body, "grid": small_grid(cf=[100.0, 200.0])}, headers=key)
    problem = assert_problem(other, 422)
    assert problem["type"].endswith(":idempotency-key-reused")
    assert locs(problem) == [["header", "Idempotency-Key"]]
    assert api.stored() == stored


def test_an_idempotency_key_replayed_with_the_same_body_returns_the_same_sweep(api):
    """Posting the same body under the same key again answers 202 with the sweep the first
    post created, its grid as first sent, and creates no second sweep."""
    key = {"Idempotency-Key": "replay-key"}
    body = {"scenario": short_scenario(), "grid": small_grid(cf=[100.0, 300.0]), "history": "summary"}
    first = api.post("/v1/sweeps", json=body, headers=key)
    assert first.status_code == 202, first.text
    stored = api.stored()
    again = api.post("/v1/sweeps", json=body, headers=key)
    assert again.status_code == 202, again.text
    assert again.json()["id"] == first.json()["id"]
    assert again.json()["request"]["grid"] == body["grid"]
    assert api.stored() == stored == (1, 6)  # 2 C_f x 2 fills, and 2 nominal baselines
