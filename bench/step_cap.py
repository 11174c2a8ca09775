"""How much of the Apollo study the step cap decides: its runs' steps against the cap's floor.

Runs every grid run of `apollo-sm-jettison` on the fast engine in two processes (history
off) and prints the steps taken in all, the fewest the step cap allows (duration /
solver.max_step for each run) and their ratio, and the median run's steps. Run by hand
(about 15 s on two cores):

    .venv/bin/python bench/step_cap.py
"""

from __future__ import annotations

import statistics
from concurrent.futures import ProcessPoolExecutor

from slosh.engine import simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid


def steps_and_floor(data: dict) -> tuple[int, float]:
    scenario = Scenario.model_validate(data)
    steps = simulate(scenario, history=False).summary["steps"]
    return steps, scenario.duration / scenario.solver.max_step


def main() -> None:
    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=10_000).runs
    with ProcessPoolExecutor(2, initializer=warm_up) as pool:
        counts = list(pool.map(steps_and_floor, [run.scenario for run in runs], chunksize=20))
    taken = sum(steps for steps, _ in counts)
    floor = sum(least for _, least in counts)
    median = statistics.median(steps for steps, _ in counts)
    print(f"{len(counts)} runs: {taken:,} steps; the step cap alone asks {floor:,.0f} ({floor / taken:.1%})")
    print(f"median run: {median:,.0f} steps")


if __name__ == "__main__":
    main()
