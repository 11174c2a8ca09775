"""Stop rules on a real store: the check the worker makes after each write, and the stop."""

from __future__ import annotations

import time

from slosh.app.services.sweeps import sweep_resource
from slosh.execution.leases import apply_stop_rules
from slosh.store import NewRun, RunStatus, Store
from slosh.store.blobs import encode
from tests.service_helpers import db_rows

LEASE = dict(lease_seconds=60.0, max_attempts=3)


def make_sweep(store: Store, grid: int, rule: dict, verify: tuple[int, ...] = (), nominal: int = 0) -> int:
    runs = [NewRun(i, False, {}, [], {"run": i}, sample={"C_f": 100.0 + i}) for i in range(grid)]
    runs += [NewRun(j, True, {}, [], {"nominal": j}) for j in range(nominal)]
    runs += [NewRun(i, False, {}, [], {"verify": i}, sample={"C_f": 100.0 + i}, verify=True) for i in verify]
    store.create_sweep(
        sweep_id="mc",
        name=None,
        request={},
        factors=[],
        store_history=True,
        engine="reference",
        runs=runs,
        stop_rule=rule,
        variables=[{"name": "C_f", "path": "tanks.0.friction_coefficient", "kind": "uniform", "mode": "set"}],
    )
    return store.get_sweep("mc")["seq"]


def summary(retrograde: bool = False) -> dict:
    return {
        "retrograde": retrograde,
        "terminated_by": "duration",
        "incomplete": False,
        "closest_approach": 1.0,
    }


def history() -> bytes:
    import numpy as np

    t = np.linspace(0.0, 1.0, 5)
    return encode(t, {"separation_distance": t}, {"t": "s", "separation_distance": "ft"}, [])


def complete(store: Store, claims: list, worker: str = "w") -> list[bool]:
    """Store these claims' results as a worker does, then check the stop rules as it does."""
    stored = store.complete_many([(c, summary(), history()) for c in claims], worker)
    apply_stop_rules(store, [c.run_seq for c, ok in zip(claims, stored, strict=True) if ok])
    return stored


def index(claim) -> tuple[str, int]:
    """(role prefix, index) from a run id "mc-17", "mc-n0", "mc-v3"."""
    tail = claim.run_id.rsplit("-", 1)[1]
    return (tail[0], int(tail[1:])) if tail[0] in "nv" else ("", int(tail))


def stop_checked(store: Store) -> int:
    return db_rows(store.path, "SELECT stop_checked FROM sweeps WHERE id = 'mc'")[0][0]


def test_runs_beyond_the_stop_that_already_succeeded_end_up_cancelled_without_a_result(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    # No run comes back: in each of the 4 cells (index mod 4), Wilson's half width is <= 0.25
    # first at 4 runs (z^2 / (2 (n + z^2)) = 0.245), so at 16 runs.
    rule = {"interval_half_width": 0.25, "method": "wilson", "confidence": 0.95, "min_runs": 10, "step": 4}
    seq = make_sweep(store, 40, rule, verify=(3, 20, 35), nominal=2)
    claims = store.claim("w", batch=100, **LEASE)
    grid = {index(c)[1]: c for c in claims if index(c)[0] == ""}
    others = [c for c in claims if index(c)[0] != ""]

    # The later runs (but run 39), the verify and nominal runs finish first: run 0 is still
    # running, so the finished prefix is empty and no length is checked.
    complete(store, [grid[i] for i in range(16, 39)] + others)
    assert store.get_sweep("mc")["stopped_at"] is None and stop_checked(store) == 0
    assert len(store.result_rows(seq)) == 23 + 5
    # Runs 0-7: lengths 4 and 8 are checked (below min_runs), nothing more (8 is running).
    complete(store, [grid[i] for i in range(8)])
    assert store.get_sweep("mc")["stopped_at"] is None and stop_checked(store) == 8
    # Runs 8-15: every run has finished; the first length that meets the rule is 16.
    complete(store, [grid[i] for i in range(8, 16)])

    row = store.get_sweep("mc")
    assert row["stopped_at"] == 16 and stop_checked(store) == 16
    assert row["finished_at"] is not None  # the stop cancelled its last active run, 39
    assert row["not_needed"] == {"runs": 24, "verify": 2}
    assert row["counts"]["runs"]["succeeded"] == 16 and row["counts"]["runs"]["cancelled"] == 24
    assert row["counts"]["verify"] == {**row["counts"]["verify"], "succeeded": 1, "cancelled": 2}
    assert row["counts"]["nominal"]["succeeded"] == 2
    # Every grid and verify run of index >= 16 is cancelled, with no result or history left,
    # and reads as if it had never been claimed; those below and the nominal runs are kept.
    assert {r["run_id"] for r in store.result_rows(seq)} == {f"mc-{i}" for i in range(16)} | {
        "mc-v3",
        "mc-n0",
        "mc-n1",
    }
    for run_id in ("mc-16", "mc-39", "mc-v20", "mc-v35"):
        run = store.get_run(run_id)
        assert run["status"] == RunStatus.CANCELLED and run["summary"] is None
        assert run["attempts"] == 0 and run["error"] is run["started_at"] is run["terminated_by"] is None
        assert store.get_history_blob(run_id) is None
    assert store.get_history_blob("mc-15") is not None and store.get_history_blob("mc-v3") is not None
    assert db_rows(store.path, "SELECT COUNT(*) FROM histories")[0][0] == 16 + 1 + 2
    outcomes = store.outcome_rows(seq)
    assert [o["status"] for o in outcomes] == ["succeeded"] * 16 + ["cancelled"] * 24
    assert all(o["retrograde"] is None for o in outcomes[16:])
    assert store.tally(seq, [])["total"].runs == 16
    # The resource: succeeded (the cancelled runs were not needed), and what the rule did.
    resource = sweep_resource(row)
    assert resource["status"] == RunStatus.SUCCEEDED
    assert resource["stop"] == {"rule": rule, "stopped_at": 16, "not_needed": 24}
    # Once stopped, a check has nothing to do; stopping again writes nothing.
    assert store.stop_pending([grid[0].run_seq]) == []
    assert apply_stop_rules(store, [grid[0].run_seq]) == {}
    assert store.stop_sweep(seq, 20) is False
    assert store.get_sweep("mc")["stopped_at"] == 16


def test_a_running_run_bounds_the_check_and_one_beyond_the_stop_loses_its_lease(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    # No run comes back, but run 2 fails (unknown: the interval's high end counts it as
    # retrograde): Wilson's half width is <= 0.15 first at 15 runs (1 of 15: 0.149).
    rule = {"interval_half_width": 0.15, "method": "wilson", "confidence": 0.95, "min_runs": 10, "step": 1}
    seq = make_sweep(store, 20, rule, verify=(4,))
    claims = {index(c): c for c in store.claim("w", batch=100, **LEASE)}
    grid = [claims[("", i)] for i in range(20)]
    # Run 2 fails: in the prefix (min_runs counts it), unknown in the interval.
    assert store.fail(grid[2], "w", "ValueError: boom")
    apply_stop_rules(store, [grid[2].run_seq])
    assert stop_checked(store) == 0  # runs 0 and 1 are still running
    # Run 5 still running: lengths up to 5 are checked, none stops (below min_runs).
    complete(store, grid[:2] + grid[3:5] + grid[6:15])
    assert store.get_sweep("mc")["stopped_at"] is None and stop_checked(store) == 5
    # Run 5 done: runs 0-14 have finished, and 15 of them meet the rule.
    complete(store, [grid[5]])
    row = store.get_sweep("mc")
    assert row["stopped_at"] == 15
    # Runs 15-19 were running: now cancelled, their worker sees them go, their results are dropped.
    held = [(c.run_seq, c.attempt) for c in grid[15:]]
    assert store.lost_runs("w", held) == dict.fromkeys([c.run_seq for c in grid[15:]], "cancelled")
    assert store.complete_many([(c, summary(True), history()) for c in grid[15:]], "w") == [False] * 5
    assert store.get_run("mc-17")["summary"] is None
    # The verify run of index 4 (below the stop) is still running: the sweep goes on.
    assert row["finished_at"] is None and sweep_resource(row)["status"] == RunStatus.RUNNING
    complete(store, [claims[("v", 4)]])
    row = store.get_sweep("mc")
    assert row["finished_at"] is not None
    assert row["not_needed"] == {"runs": 5, "verify": 0}
    # Run 2 failed: the sweep failed, as any sweep with a failed run does.
    assert sweep_resource(row)["status"] == RunStatus.FAILED
    assert store.tally(seq, [])["total"] == (14, 0, 0, 14, 1, 0)  # 14 succeeded, run 2 failed


def test_a_sweep_without_a_rule_is_never_stopped(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    seq = make_sweep(store, 20, rule=None)
    claims = store.claim("w", batch=100, **LEASE)
    complete(store, claims)
    row = store.get_sweep("mc")
    assert row["stopped_at"] is None and row["stop_rule"] is None
    assert store.stop_pending([c.run_seq for c in claims]) == []
    assert sweep_resource(row)["stop"] is None and sweep_resource(row)["status"] == RunStatus.SUCCEEDED
    assert store.tally(seq, [])["total"].runs == 20


def test_a_failed_run_is_unknown_in_the_tallys_interval(tmp_path):
    """3 runs came back, 5 did not, 2 failed: between 3 and 5 of the 10 came back."""
    from slosh.app.services.tallies import tally
    from slosh.sweeps.intervals import proportion_interval

    store = Store(str(tmp_path / "s.db"))
    make_sweep(store, 10, rule=None)
    claims = sorted(store.claim("w", batch=100, **LEASE), key=lambda c: index(c)[1])
    store.complete_many([(c, summary(i < 3), history()) for i, c in enumerate(claims[:8])], "w")
    for c in claims[8:]:
        assert store.fail(c, "w", "budget", terminated_by="budget")
    t = tally(store, store.get_sweep("mc"), [])
    assert (t["runs"], t["retrograde"], t["not_retrograde"], t["failed"]) == (8, 3, 5, 2)
    assert t["fraction"] == 3 / 8
    assert (t["interval"]["low"], t["interval"]["high"]) == (
        proportion_interval(3, 10)[0],
        proportion_interval(5, 10)[1],
    )
    from slosh.client import format_tally

    assert "failed (no result; unknown in every interval): 2" in format_tally(t).splitlines()


def test_a_rule_whose_last_run_failed_without_a_workers_write_is_still_judged(tmp_path):
    """The last grid run to end fails when its lease expires for the last time (in a claim:
    no worker writes its failure, so no check follows it). The sweep is not finished, nor
    failed, until a worker's sweep of every pending rule (apply_stop_rules with None)
    judges it; the judgement then stops it, and nothing was read as final before."""
    store = Store(str(tmp_path / "s.db"))
    rule = {"interval_half_width": 0.3, "method": "wilson", "confidence": 0.95, "min_runs": 5, "step": 1}
    seq = make_sweep(store, 12, rule)
    claims = sorted(store.claim("w", batch=100, **LEASE), key=lambda c: index(c)[1])
    store.begin(claims[0], "w")  # the worker computes run 0, then dies
    store.complete_many([(c, summary(), history()) for c in claims[1:]], "w")  # no check made
    store.requeue_expired(max_attempts=1, now=time.time() + 3600)
    assert store.get_run("mc-0")["status"] == RunStatus.FAILED
    row = store.get_sweep("mc")
    assert row["finished_at"] is None and sweep_resource(row)["status"] == RunStatus.RUNNING
    assert apply_stop_rules(store, []) == {}  # what a write of nothing checks
    assert apply_stop_rules(store, None) == {seq: 6}  # 1 of 6 unknown: half width 0.28
    row = store.get_sweep("mc")
    assert row["stopped_at"] == 6 and row["finished_at"] is not None
    assert sweep_resource(row)["status"] == RunStatus.FAILED  # run 0 failed
    assert store.tally(seq, [])["total"] == (5, 0, 0, 5, 1, 0)


def test_a_rule_never_met_finishes_the_sweep_once_every_length_is_judged(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    rule = {"interval_half_width": 0.01, "method": "wilson", "confidence": 0.95, "min_runs": 5, "step": 2}
    make_sweep(store, 8, rule)
    claims = store.claim("w", batch=100, **LEASE)
    store.complete_many([(c, summary(), history()) for c in claims], "w")
    assert store.get_sweep("mc")["finished_at"] is None  # not judged yet
    assert apply_stop_rules(store, [c.run_seq for c in claims]) == {}
    row = store.get_sweep("mc")
    assert row["stopped_at"] is None and row["finished_at"] is not None
    assert sweep_resource(row)["status"] == RunStatus.SUCCEEDED


def test_each_cell_is_judged_on_its_own_runs(tmp_path):
    """Step 2: even runs never come back, odd ones always: each cell's interval is the
    one-sided 0-of-n (or n-of-n) one, and the stop is where the definition puts it."""
    from slosh.sweeps.stopping import StopRule
    from tests.sweeps.test_stopping import brute_force

    store = Store(str(tmp_path / "s.db"))
    rule = {"interval_half_width": 0.1, "method": "wilson", "confidence": 0.95, "min_runs": 4, "step": 2}
    seq = make_sweep(store, 60, rule)
    claims = sorted(store.claim("w", batch=100, **LEASE), key=lambda c: index(c)[1])
    for piece in (claims[:7], claims[7:21], claims[21:]):  # checks start at odd lengths too
        stored = store.complete_many([(c, summary(index(c)[1] % 2 == 1), history()) for c in piece], "w")
        apply_stop_rules(store, [c.run_seq for c, ok in zip(piece, stored, strict=True) if ok])
    rows = [{"status": "succeeded", "retrograde": i % 2 == 1, "incomplete": False} for i in range(60)]
    expected = brute_force(StopRule.from_dict(rule), rows)
    assert expected == 32  # 16 in each cell
    assert store.get_sweep("mc")["stopped_at"] == expected
    cells = store.tally(seq, [])["total"]
    assert (cells.runs, cells.retrograde) == (32, 16)
