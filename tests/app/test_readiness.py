"""Whether a queued run can start is said, not left to be guessed: /v1/health's `compute`,
and a warning on a sweep accepted while no worker takes work (issue 22)."""

from __future__ import annotations

import pytest

from slosh.app import create_app
from slosh.execution.leases import COMPUTING, IDLE, WARMING
from slosh.settings import Settings
from slosh.store import Store
from tests.service_helpers import InProcess, short_scenario, small_grid


@pytest.fixture
def local(tmp_path) -> InProcess:
    db = tmp_path / "slosh.db"
    return InProcess(create_app(Settings(db=str(db), workers=0)), db)


def _worker(local: InProcess, name: str, state: str) -> None:
    store = Store(str(local.db))
    store.register_worker(name, 42, "host-a", state=WARMING)
    if state != WARMING:
        store.heartbeat(name, [], lease_seconds=30, activity=(state, None, None))


def _post(local: InProcess) -> dict:
    answer = local.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid()})
    assert answer.status_code == 202, answer.text
    return answer.json()


def test_no_worker_at_all_is_said_by_health_and_on_the_accepted_sweep(local):
    assert local.get("/v1/health").json()["compute"] == "no workers"
    sweep = _post(local)
    assert [w for w in sweep["warnings"] if "no worker is running" in w], sweep["warnings"]
    # said on the answer to the POST, not stored: the sweep itself has not ended early
    assert local.get(f"/v1/sweeps/{sweep['id']}").json()["warnings"] == []


def test_workers_still_warming_are_said_with_since_when(local):
    _worker(local, "w1", WARMING)
    _worker(local, "w2", WARMING)
    health = local.get("/v1/health").json()
    assert health["compute"] == "warming"
    since = min(w["started_at"] for w in health["worker_states"])
    [line] = [w for w in _post(local)["warnings"] if "no worker is ready" in w]
    assert "2 readying the fast engine" in line and since in line, line


@pytest.mark.parametrize("state", [IDLE, COMPUTING])
def test_one_worker_taking_work_makes_the_service_ready(local, state):
    _worker(local, "w1", WARMING)
    _worker(local, "w2", state)
    assert local.get("/v1/health").json()["compute"] == "ready"
    assert _post(local)["warnings"] == []
