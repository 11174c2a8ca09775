"""Cost counters that do not drift with the machine, pinned with a small margin.

Wall-clock figures live in bench/ (this machine's speed drifts by tens of per cent); these
are counts, the same on any machine, so a change that doubles one fails here instead of
"measuring within noise". Each figure is the one measured at the last release (6fc2375)
and at this commit; a change that lowers one should lower its pin too.
"""

from __future__ import annotations

import json
import subprocess
import sys

from fastapi.testclient import TestClient

import slosh.engine as engine
from slosh.app import create_app
from slosh.app.services import submission
from slosh.engine import simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.settings import Settings
from slosh.store import Store
from slosh.store.blobs import encode
from slosh.store.database import Database
from slosh.sweeps import SweepRequest
from tests.engine.inline_size import expanded_statements
from tests.service_helpers import claimed, short_scenario, small_grid, synchronous_worker
from tests.store.test_store_queue import make_sweep, summary

# The Apollo base case on the fast engine (history off): accepted steps and right-hand-side
# evaluations, exactly (a change of either changes the run). 23,333 and 298,818 before light
# contacts, which end one segment 0.16 ms before the release it led to.
BASE_CASE_STEPS = 23_331
BASE_CASE_RHS_EVALUATIONS = 298_631
# SQL statements a worker sends for a batch of 8 runs (claim, begin each, store them
# together): 82 measured; BEGIN/COMMIT included.
BATCH = 8
BATCH_STATEMENTS = 84
# SQL statements of one status poll (GET /v1/sweeps/{id}): 6 measured, BEGIN/COMMIT included.
POLL_STATEMENTS = 6
# What compiling the fast engine type-infers (tests/engine/inline_size.py): 1,839 statements
# with numba's inlined copies counted at each call site (1,674 before light contacts), 2,743 at
# 6fc2375 (a 108.8-s compile; into a fresh cache, in one sitting of bench/compile.py, 50.8 CPU-s
# now against 49.9 for the tree before light contacts, 18e4aa9). And the functions Python calls
# in it, compiled one signature each (14: `wall_release` joined for the light contact's start).
INLINE_EXPANDED_STATEMENTS = 1_930
COMPILED_ENTRY_SIGNATURES = 14
# The Apollo base case's stored history (preset's 1 s grid, every channel: 606 samples) and its
# summary JSON, in bytes: 59,922 and 1,950 measured (62,270-byte blob in the SLH1 layout; 59,754
# and 1,859 before light contacts added two events and two summary fields).
BASE_CASE_HISTORY_BYTES = 61_000
BASE_CASE_SUMMARY_BYTES = 2_050
# Python function calls (and C calls from Python) a worker makes per run outside `simulate`,
# over a batch of 8 short runs with histories: 850 measured (729 at 6fc2375).
CALLS_PER_RUN_OUTSIDE_THE_ENGINE = 900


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


def test_the_fast_engine_compiles_no_more_source_than_it_did():
    """A large function made `inline="always"` and called from several kernels is compiled
    once per caller; this count grows with each copy (and the compile time with it)."""
    total, per_function = expanded_statements()
    largest = sorted(per_function.items(), key=lambda item: -item[1])[:5]
    assert total <= INLINE_EXPANDED_STATEMENTS, (total, largest)
    warm_up()
    signatures = sum(len(d.signatures) for d in engine._fast_entry_points())
    assert signatures <= COMPILED_ENTRY_SIGNATURES, signatures


def test_the_base_case_stores_its_recorded_bytes():
    warm_up()
    result = simulate(Scenario.model_validate(get_preset("apollo-sm-jettison")["scenario"]), history=True)
    h = result.history
    blob = encode(h.t, h.channels, h.units, h.events)
    assert len(blob) <= BASE_CASE_HISTORY_BYTES, len(blob)
    assert len(json.dumps(result.summary)) <= BASE_CASE_SUMMARY_BYTES


def _calls_outside(work, skipped) -> int:
    """Python and C function calls made while `work()` runs, not counting those inside `skipped`."""
    calls, depth = [0], [0]

    def profile(frame, event, arg):
        if event == "call":
            if frame.f_code is skipped:
                depth[0] += 1
            elif depth[0] == 0:
                calls[0] += 1
        elif event == "return" and frame.f_code is skipped:
            depth[0] -= 1
        elif event == "c_call" and depth[0] == 0:
            calls[0] += 1

    sys.setprofile(profile)
    try:
        work()
    finally:
        sys.setprofile(None)
    return calls[0]


def test_a_worker_makes_few_calls_per_run_outside_the_engine(tmp_path):
    """Validation, summary, history encoding and the store's fenced writes, counted per run
    (the compute thread's work done in this thread, so that the profile sees it)."""
    warm_up()
    settings = Settings(db=str(tmp_path / "s.db"), workers=0)
    worker = synchronous_worker(settings)
    grid = small_grid(cf=[100.0, 200.0, 300.0, 400.0])  # x 2 fills: 8 runs
    request = SweepRequest.model_validate({"scenario": short_scenario(), "grid": grid})
    submission.submit_sweep(worker.store, settings, request, None)
    claims = claimed(worker, BATCH)
    calls = _calls_outside(lambda: worker.process_batch(claims), engine.simulate.__code__)
    worker._pool.shutdown()
    stored = worker.store._conn().execute("SELECT count(*) FROM results").fetchone()[0]
    assert len(claims) == BATCH and stored == BATCH
    assert calls / BATCH <= CALLS_PER_RUN_OUTSIDE_THE_ENGINE, calls / BATCH


def test_a_slosh_command_imports_no_scipy_numba_or_matplotlib():
    """`slosh submit`, `tally`, `list` and the rest start in a fifth of a second (0.18 s of
    imports measured; 0.53 s at 6fc2375, where the scenario package imported SciPy for
    tank sizing). The libraries of the engine, the statistics and the plots are imported
    where they are used."""
    code = "import sys, slosh.cli; print(sorted({m.split('.')[0] for m in sys.modules} & set(sys.argv[1:])))"
    heavy = ["matplotlib", "numba", "pandas", "pyarrow", "scipy", "xarray"]
    done = subprocess.run([sys.executable, "-c", code, *heavy], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout
