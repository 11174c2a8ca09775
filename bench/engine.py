"""Engine benchmark: the Apollo base case and the grid's corners, one line per case.

Corners: each fill level x C_f in {100, 600} x both sequences, particle at the aft end
(the base position). Prints wall time, steps, right-hand-side evaluations, contacts,
separations, largest |C|, retrograde and closest approach. Run by hand:

    .venv/bin/python bench/engine.py [--engine reference] [--jobs 2] [--duration 600]
"""

from __future__ import annotations

import argparse
import copy
import time
from concurrent.futures import ProcessPoolExecutor

from slosh.engine import ENGINES, simulate, warm_up
from slosh.presets import apollo, get_preset
from slosh.scenario import Scenario


def cases(duration: float) -> list[tuple[str, dict]]:
    base = get_preset("apollo-sm-jettison")["scenario"]
    base["duration"] = duration
    out = [("base (original, fill 3, C_f 300)", copy.deepcopy(base))]
    for sequence, firings in apollo.SEQUENCES.items():
        for fill, (mass, a1, a2) in apollo.FILL_LEVELS.items():
            for friction in (100.0, 600.0):
                data = copy.deepcopy(base)
                data["schedule"] = [dict(f) for f in firings]
                tank = data["tanks"][0]
                tank["particle"]["mass"], tank["semi_axes"] = mass, [a1, a2]
                tank["friction_coefficient"] = friction
                out.append((f"{sequence}, fill {fill}, C_f {friction:g}", data))
    return out


def run_case(args: tuple[str, dict, str]) -> tuple[str, dict, float]:
    name, data, engine = args
    scenario = Scenario.model_validate(data)
    started = time.perf_counter()
    summary = simulate(scenario, history=True, engine=engine).summary
    return name, summary, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", default="reference", choices=sorted(ENGINES))
    parser.add_argument("--jobs", type=int, default=1, help="cases run in parallel (processes)")
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds per case")
    args = parser.parse_args()
    work = [(name, data, args.engine) for name, data in cases(args.duration)]
    header = (
        f"{'case':36s} {'wall ms':>8s} {'steps':>7s} {'rhs':>8s} {'cont':>5s} {'sep':>4s} "
        f"{'max|C|':>9s} {'retro':>5s} {'t_retro s':>9s} {'closest ft':>10s}"
    )
    print(f"engine={args.engine} duration={args.duration:g} s jobs={args.jobs}")
    print(header)
    started = time.perf_counter()
    # Each process compiles (or loads) the fast engine before its first timed case.
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=warm_up) as pool:
        for name, s, wall in pool.map(run_case, work):
            closest = f"{s['closest_approach']:10.2f}" if s["closest_approach"] is not None else f"{'-':>10s}"
            t_retro = f"{s['retrograde_time']:9.2f}" if s["retrograde_time"] is not None else f"{'-':>9s}"
            counts = f"{s['steps']:7d} {s['rhs_evaluations']:8d} {s['contacts']:5d} {s['separations']:4d}"
            flag = f"{s['max_constraint_violation']:9.2e} {s['retrograde']!s:>5s}"
            print(
                f"{name:36s} {1e3 * wall:8.1f} {counts} {flag} {t_retro} {closest}",
                flush=True,
            )
    print(f"total wall time {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
