"""Cost counters that do not drift with the machine, pinned with a small margin.

Wall-clock figures live in bench/ (this machine's speed drifts by tens of per cent); these
are counts, the same on any machine, so a change that doubles one fails here instead of
"measuring within noise". Each figure is the one measured at the last release (6fc2375)
and at this commit; a change that lowers one should lower its pin too.
"""

from __future__ import annotations

from fastapi.testclient import TestClient

from slosh.app import create_app
from slosh.engine import simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.settings import Settings
from slosh.store import Store
from slosh.store.database import Database
from tests.store.test_store_queue import make_sweep, summary

# The Apollo base case on the fast engine (history off): accepted steps and right-hand-side
# evaluations, exactly (a change of either changes the run).
BASE_CASE_STEPS = 23_333
BASE_CASE_RHS_EVALUATIONS = 298_818
# SQL statements a worker sends for a batch of 8 runs (claim, begin each, store them
# together): 82 measured; BEGIN/COMMIT included.
BATCH = 8
BATCH_STATEMENTS = 84
# SQL statements of one status poll (GET /v1/sweeps/{id}): 6 measured, BEGIN/COMMIT included.
POLL_STATEMENTS = 6


def test_the_base_case_takes_its_recorded_steps_and_right_hand_side_evaluations():
    warm_up()
    scenario = Scenario.model_validate(get_preset("apollo-sm-jettison")["scenario"])
    summary_ = simulate(scenario, history=False).summary
    assert (summary_["steps"], summary_["rhs_evaluations"]) == (BASE_CASE_STEPS, BASE_CASE_RHS_EVALUATIONS)


def _statements(conn, into: list[str]) -> None:
    conn.set_trace_callback(into.append)


def test_a_worker_batch_costs_about_ten_statements_a_run(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 2 * BATCH)
    sent: list[str] = []
    _statements(store._conn(), sent)
    claims = store.claim("W", batch=BATCH, lease_seconds=30, max_attempts=3)
    previous = None
    for claim in claims:
        assert store.begin(claim, "W", previous)
        previous = claim
    assert all(store.complete_many([(c, summary(i), b"h" * 100) for i, c in enumerate(claims)], "W"))
    assert len(claims) == BATCH and len(sent) <= BATCH_STATEMENTS, (len(sent), sent)


def test_a_status_poll_is_a_few_statements(tmp_path, monkeypatch):
    db = tmp_path / "s.db"
    make_sweep(Store(str(db)), 4)
    client = TestClient(create_app(Settings(db=str(db), workers=0)))
    assert client.get("/v1/sweeps/s1").status_code == 200  # the schema read, connections open
    sent: list[str] = []
    connection = Database._conn

    def traced(self):  # whichever thread's connection the request uses
        conn = connection(self)
        _statements(conn, sent)
        return conn

    monkeypatch.setattr(Database, "_conn", traced)
    assert client.get("/v1/sweeps/s1").status_code == 200
    assert 0 < len(sent) <= POLL_STATEMENTS, sent
