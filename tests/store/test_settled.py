"""Settled runs (issue 23): each grid run against its verify re-run, and the tally that counts
the runs whose answer the re-run did not confirm apart, widening the interval by them."""

from __future__ import annotations

import pytest

from slosh.app.services import tallies
from slosh.store import NewRun, Store
from slosh.store.reports import TallyCounts
from slosh.store.schema import RunRole
from slosh.store.settled import compare
from slosh.sweeps import intervals

LEASE = dict(lease_seconds=60.0, max_attempts=3)


def _summary(retrograde: bool, contacts: int = 3, closest: float | None = 10.0) -> dict:
    return {
        "retrograde": retrograde,
        "terminated_by": "duration",
        "incomplete": False,
        "contacts": contacts,
        "separations": 2,
        "closest_approach": closest,
    }


# grid run: (its summary, its verify re-run's summary, or "failed")
CASES = [
    (_summary(True), _summary(True, closest=10.5)),  # 0 settled, retrograde
    (_summary(True), _summary(False)),  # 1 the flag flips: unsettled
    (_summary(False), _summary(False, contacts=4)),  # 2 flag holds, contacts move
    (_summary(False), _summary(True)),  # 3 the flag flips the other way
    (_summary(False), "failed"),  # 4 no re-run to compare: taken as computed
    (_summary(True), None),  # 5 not re-run at all
]


@pytest.fixture
def sweep(tmp_path) -> tuple[Store, dict]:
    store = Store(str(tmp_path / "s.db"))
    runs = [NewRun(i, False, {"C_f": 100 * i}, [i], {"run": i}) for i in range(len(CASES))]
    runs += [
        NewRun(i, False, {"C_f": 100 * i}, [i], {"verify": i}, verify=True)
        for i, (_, tight) in enumerate(CASES)
        if tight is not None
    ]
    store.create_sweep(
        sweep_id="s",
        name=None,
        request={},
        factors=[{"name": "C_f", "kind": "values", "levels": [100 * i for i in range(len(CASES))]}],
        store_history=False,
        engine="fast",
        runs=runs,
    )
    for claim in store.claim("W", batch=100, **LEASE):
        tail = claim.run_id.rsplit("-", 1)[1]
        verify, i = tail.startswith("v"), int(tail.lstrip("v"))
        outcome = CASES[i][1] if verify else CASES[i][0]
        if outcome == "failed":
            assert store.fail(claim, "W", "ValueError: boom")
        else:
            assert store.complete(claim, "W", outcome, None)
    return store, store.get_sweep("s")


def test_compare_names_what_changed_and_the_spread():
    assert compare(_summary(True), _summary(True, closest=10.5)) == {
        "settled": True,
        "changed": [],
        "closest_approach_spread": 0.5,
    }
    assert compare(_summary(True, contacts=2), _summary(False, closest=None)) == {
        "settled": False,
        "changed": ["retrograde", "contacts"],
        "closest_approach_spread": None,
    }
    assert compare(_summary(True), None) is None


def test_each_grid_run_says_whether_it_is_settled(sweep):
    store, row = sweep
    got = {r["index"]: r["verification"] for r in store.list_runs(row["seq"])}
    assert got[0] == {"settled": True, "changed": [], "closest_approach_spread": 0.5}
    assert got[1]["changed"] == ["retrograde"] and got[3]["changed"] == ["retrograde"]
    assert got[2] == {"settled": False, "changed": ["contacts"], "closest_approach_spread": 0.0}
    assert got[4] is None and got[5] is None  # its re-run failed; never re-run
    # a verify run carries the same comparison, against its grid run
    [rerun] = [r for r in store.list_runs(row["seq"], role=RunRole.VERIFY) if r["index"] == 1]
    assert rerun["verification"]["changed"] == ["retrograde"]
    assert store.get_run("s-1")["verification"]["changed"] == ["retrograde"]


def test_the_tally_counts_a_run_whose_flag_the_rerun_flipped_apart(sweep):
    store, row = sweep
    total = store.tally(row["seq"], [])["total"]
    # retrograde: runs 0 and 5; not retrograde: 2 and 4 (4's re-run failed); unsettled: 1 and 3
    assert total == TallyCounts(runs=6, retrograde=2, incomplete=0, not_retrograde=2, failed=0, unsettled=2)
    tally = tallies.tally(store, row, ["C_f"])
    assert tally["fraction"] == 0.5
    widened = intervals.retrograde_interval(2, 2, 2).as_dict()
    assert tally["interval"] == widened != intervals.retrograde_interval(3, 3, 0).as_dict()
    assert [cell["unsettled"] for cell in tally["by"]["C_f"]] == [0, 1, 0, 1, 0, 0]
    verify = tally["verify"]
    assert (verify["verified"], verify["flag_changes"], verify["settled"], verify["event_count_changes"]) == (
        4,
        2,
        1,
        1,
    )
    assert verify["closest_approach_spread"] == {"runs": 4, "median": 0.0, "max": 0.5}


def test_the_runs_table_has_a_settled_column(sweep, tmp_path):
    import csv
    import io

    from slosh.app import create_app
    from slosh.settings import Settings
    from tests.service_helpers import InProcess

    store, row = sweep
    local = InProcess(create_app(Settings(db=store.path, workers=0)))
    answer = local.get(f"/v1/sweeps/{row['id']}/runs.csv")
    assert answer.status_code == 200, answer.text
    rows = list(csv.DictReader(io.StringIO(answer.text)))
    assert [r["settled"] for r in rows] == ["True", "False", "False", "False", "", ""]


def test_a_retrograde_run_whose_rerun_has_no_answer_stays_retrograde(tmp_path):
    """A re-run that ended early without the flag (its answer unknown, `retrograde` null)
    confirms nothing and refutes nothing: the grid run counts by its own flag."""
    store = Store(str(tmp_path / "s.db"))
    runs = [NewRun(0, False, {}, [], {"run": 0}), NewRun(0, False, {}, [], {"verify": 0}, verify=True)]
    store.create_sweep(
        sweep_id="n", name=None, request={}, factors=[], store_history=False, engine="fast", runs=runs
    )
    unknown = {"retrograde": None, "terminated_by": "event_limit", "incomplete": True}
    for claim in store.claim("W", batch=2, **LEASE):
        assert store.complete(claim, "W", unknown if "-v" in claim.run_id else _summary(True), None)
    row = store.get_sweep("n")
    assert store.tally(row["seq"], [])["total"] == TallyCounts(1, 1, 0, 0, 0, 0)


def test_the_tally_is_complete_only_once_the_reruns_are_done(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    runs = [NewRun(0, False, {}, [], {"run": 0}), NewRun(0, False, {}, [], {"verify": 0}, verify=True)]
    store.create_sweep(
        sweep_id="p", name=None, request={}, factors=[], store_history=False, engine="fast", runs=runs
    )
    grid, rerun = sorted(store.claim("W", batch=2, **LEASE), key=lambda c: "-v" in c.run_id)
    assert store.complete(grid, "W", _summary(True), None)
    assert tallies.tally(store, store.get_sweep("p"), [])["complete"] is False  # its re-run may flip it
    assert store.complete(rerun, "W", _summary(False), None)
    tally = tallies.tally(store, store.get_sweep("p"), [])
    assert tally["complete"] is True and (tally["retrograde"], tally["unsettled"]) == (0, 1)
