"""Every run's exported history holds each grid time once (issue 23).

In the Apollo study 40 runs separate at a grid time (36 at 2.0 s, when the first firing
ends; 4 at 25.0 s): their full histories hold two samples there, the state reached and
the state after the separation. `histories.nc` refused the whole study ("not on the other
runs' output grid") and `histories.parquet` held the time twice.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from slosh.app import create_app
from slosh.app.services import submission
from slosh.engine import simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.settings import Settings
from slosh.sweeps import Grid, SweepRequest
from slosh.sweeps.grid import expand
from tests.service_helpers import InProcess, claimed, synchronous_worker

DURATION = 4.0
# Run 66 of the Apollo grid separates from its wall at 2.0 s, as the first firing ends.
SEPARATES_AT_TWO = {"sequence": "original", "fill": "1", "position": "mid:0.9@45", "C_f": 100.0}


def _separating_scenario() -> dict:
    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=2000).runs
    [run] = [r for r in runs if r.factors == SEPARATES_AT_TWO]
    return {**run.scenario, "duration": DURATION}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[InProcess, str, float]:
    """A sweep of that run (and its no-slosh baseline, which has no event) computed here."""
    warm_up()
    db = tmp_path_factory.mktemp("grid") / "slosh.db"
    settings = Settings(db=str(db), workers=0)
    worker = synchronous_worker(settings)
    request = SweepRequest.model_validate({"scenario": _separating_scenario(), "include_nominal": True})
    sweep, _ = submission.submit_sweep(worker.store, settings, request, None)
    worker.process_batch(claimed(worker, 8))
    worker._pool.shutdown()
    interval = float(_separating_scenario()["output"]["interval"])
    return InProcess(create_app(settings), db), sweep["id"], interval


def test_the_run_does_hold_two_samples_at_the_grid_time_of_its_separation():
    """The case is what it is meant to be: the run's own history keeps both samples."""
    warm_up()
    history = simulate(Scenario.model_validate(_separating_scenario()), history=True).history
    at_two = np.flatnonzero(history.t == 2.0)
    assert len(at_two) == 2
    assert list(history.channels["contact"][at_two]) == [1.0, 0.0]  # on the wall, then free


def test_histories_nc_stacks_the_run_on_one_grid(finished):
    xr = pytest.importorskip("xarray")
    local, sweep, interval = finished
    answer = local.get(f"/v1/sweeps/{sweep}/histories.nc")
    assert answer.status_code == 200, answer.text
    data = xr.open_dataset(io.BytesIO(answer.content), engine="scipy")
    grid = np.arange(0.0, DURATION + interval / 2, interval)
    assert data.sizes["run"] == 2  # the run and its baseline
    assert np.array_equal(data["time"].values, grid)
    # the grid's sample at 2.0 s is the state the run reached: still on its wall
    grid_run = int(np.flatnonzero(~data["nominal"].values.astype(bool))[0])
    assert data["contact"].values[grid_run, list(grid).index(2.0)] == 1.0


def test_histories_parquet_holds_each_time_once(finished):
    pd = pytest.importorskip("pandas")
    local, sweep, interval = finished
    answer = local.get(f"/v1/sweeps/{sweep}/histories.parquet")
    assert answer.status_code == 200, answer.text
    table = pd.read_parquet(io.BytesIO(answer.content))
    assert not table.duplicated(["run_id", "t"]).any()
    assert sorted(table["t"].unique()) == list(np.arange(0.0, DURATION + interval / 2, interval))
