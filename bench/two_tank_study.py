"""One particle against two: the Apollo study's fill 1 (1,220 lbm) lumped, and split into oxidizer
(850 lbm) and fuel (370 lbm) in two tanks (`apollo-sm-two-tank`, docs/apollo.md).

Expands the grids with the service's own expansion (sequences x 35 positions x 6 C_f = 420
runs each), runs them with the fast engine on a process pool, and prints the retrograde count
and fraction of each, overall and by sequence, with a 95 % Wilson interval, and the median
engine time per run of each. Three studies:

- the one-tank preset's fill 1: one particle, the table's semi-axes;
- the same 1,220 lbm as one particle in the two-tank preset's assumed oxidizer capsule (its
  fuel tank removed, semi-axes by tank sizing at the propellants' mean density): what the
  split changes, apart from the semi-axes;
- `apollo-sm-two-tank`: two particles.

    .venv/bin/python bench/two_tank_study.py [--processes 2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from multiprocessing import Pool

from scipy.stats import binomtest

from slosh.engine import simulate, warm_up
from slosh.presets import apollo, get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid


def _run(item: tuple[str, str, dict]) -> tuple[str, str, bool, bool, float]:
    study, sequence, scenario = item
    summary = simulate(Scenario.model_validate(scenario), history=False).summary
    return study, sequence, summary["retrograde"], summary["incomplete"], summary["wall_time"]


def _runs(preset: str | dict, study: str, keep) -> list[tuple[str, str, dict]]:
    data = get_preset(preset) if isinstance(preset, str) else preset
    grid = Grid.model_validate(data["grid"])
    expansion = expand(data["scenario"], grid, include_nominal=False, max_runs=10_000)
    return [(study, run.factors["sequence"], run.scenario) for run in expansion.runs if keep(run)]


def _lumped_in_the_capsule() -> dict:
    """`apollo-sm-two-tank` with one tank: all 1,220 lbm in the oxidizer's capsule, at the two
    propellants' mass-weighted mean density (so at their summed volume)."""
    data = get_preset("apollo-sm-two-tank")
    (m_ox, rho_ox, _), (m_fu, rho_fu, _) = apollo.TWO_TANK_PROPELLANTS.values()
    tank = data["scenario"]["tanks"][0]
    tank["particle"]["mass"] = m_ox + m_fu
    tank["density"] = (m_ox + m_fu) / (m_ox / rho_ox + m_fu / rho_fu)
    data["scenario"]["tanks"] = [tank]
    for factor in data["grid"]["factors"]:
        for level in factor.get("levels", []):
            level["set"] = {
                path: value for path, value in level["set"].items() if not path.startswith("tanks.1.")
            }
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=2)
    args = parser.parse_args()
    items = _runs("apollo-sm-jettison", "one particle (fill 1)", lambda run: run.factors["fill"] == "1")
    items += _runs(_lumped_in_the_capsule(), "one particle (capsule)", lambda run: True)
    items += _runs("apollo-sm-two-tank", "two particles", lambda run: True)
    started = time.perf_counter()
    with Pool(args.processes, initializer=warm_up) as pool:
        results = pool.map(_run, items, chunksize=8)
    print(f"{len(results)} runs in {time.perf_counter() - started:.1f} s on {args.processes} processes")
    tallies: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])
    times: dict[str, list[float]] = defaultdict(list)
    for study, sequence, retrograde, incomplete, wall in results:
        for key in ((study, "all"), (study, sequence)):
            tallies[key][0] += retrograde
            tallies[key][1] += 1
            tallies[key][2] += incomplete
        times[study].append(wall)
    for (study, sequence), (hits, runs, incomplete) in sorted(tallies.items()):
        low, high = binomtest(hits, runs).proportion_ci(0.95, method="wilson")
        print(
            f"{study:24s} {sequence:9s} retrograde {hits:4d} of {runs}  {hits / runs:6.1%}"
            f"  [{low:.1%}, {high:.1%}]  incomplete {incomplete}"
        )
    for study, walls in sorted(times.items()):
        print(f"{study:24s} engine time per run: median {1e3 * statistics.median(walls):.1f} ms")


if __name__ == "__main__":
    main()
