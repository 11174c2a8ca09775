"""Full-study agreement: the Apollo grid under two engine settings, flag by flag.

Runs all 1,260 runs of the `apollo-sm-jettison` grid twice, in this machine's
processes, and prints the retrograde counts per sequence x fill level side by side,
their relative difference (the acceptance bound is 5 %), and every run whose
retrograde flag differs, with its minimum separation speed under each setting and the
first event where the two runs diverge.

    .venv/bin/python bench/agreement.py                       # reference-equivalent vs fast default
    .venv/bin/python bench/agreement.py --a reference:1e-10   # the SciPy engine itself (about 1.5 h)

A setting is ENGINE:RTOL, or ENGINE alone for the engine's default tolerance. The
default `--a fast:1e-10` is the fast engine at the reference's tolerance: it takes the
reference's steps (tests/engine/test_cross_validation.py), so it stands for the
reference at about 1/200 of the cost.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

from slosh.engine import simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid

EVENT_TIME_TOLERANCE = 1e-6  # s: events further apart than this count as diverged


def parse(setting: str) -> tuple[str, float | None]:
    engine, _, rtol = setting.partition(":")
    return engine, float(rtol) if rtol else None


def run_one(job: tuple[int, dict, str, float | None]) -> tuple[int, dict, list[tuple[str, float]]]:
    index, document, engine, rtol = job
    data = copy.deepcopy(document)
    if rtol is not None:
        data["solver"] = {**data.get("solver", {}), "rtol": rtol}
    result = simulate(Scenario.model_validate(data), history=True, engine=engine)
    events = [(e["kind"], e["t"]) for e in result.history.events]
    return index, result.summary, events


def run_all(runs, engine: str, rtol: float | None, jobs: int) -> dict[int, tuple[dict, list]]:
    work = [(run.index, run.scenario, engine, rtol) for run in runs]
    with ProcessPoolExecutor(max_workers=jobs, initializer=warm_up) as pool:
        return {i: (s, e) for i, s, e in pool.map(run_one, work, chunksize=8)}


def first_divergence(a: list[tuple[str, float]], b: list[tuple[str, float]]) -> str:
    for n, (x, y) in enumerate(zip(a, b, strict=False)):
        if x[0] != y[0] or abs(x[1] - y[1]) > EVENT_TIME_TOLERANCE:
            return f"event {n}: {x[0]} at {x[1]:.6f} s vs {y[0]} at {y[1]:.6f} s"
    if len(a) != len(b):
        longer, which = (a, "A") if len(a) > len(b) else (b, "B")
        kind, t = longer[min(len(a), len(b))]
        return f"event {min(len(a), len(b))}: only {which} has {kind} at {t:.6f} s"
    return "same events (to 1e-6 s); flags differ on the continuous motion after the last one"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a", default="fast:1e-10", help="first setting, ENGINE[:RTOL]")
    parser.add_argument("--b", default="fast", help="second setting, ENGINE[:RTOL]")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=10_000).runs

    results = {}
    for label, setting in (("A", args.a), ("B", args.b)):
        started = time.perf_counter()
        results[label] = run_all(runs, *parse(setting), args.jobs)
        print(f"{label} = {setting}: {len(runs)} runs in {time.perf_counter() - started:.1f} s", flush=True)

    counts = {label: Counter() for label in results}
    for run in runs:
        key = (run.factors["sequence"], run.factors["fill"])
        for label in results:
            counts[label][key] += bool(results[label][run.index][0]["retrograde"])
    print(f"\n{'sequence':10s} {'fill':>4s} {'runs':>5s} {'A':>5s} {'B':>5s} {'diff':>7s}")
    worst = 0.0
    for key in sorted({(r.factors["sequence"], r.factors["fill"]) for r in runs}):
        n = sum((r.factors["sequence"], r.factors["fill"]) == key for r in runs)
        a, b = counts["A"][key], counts["B"][key]
        diff = abs(a - b) / max(a, b) if max(a, b) else 0.0
        worst = max(worst, diff)
        print(f"{key[0]:10s} {key[1]:>4s} {n:5d} {a:5d} {b:5d} {100 * diff:6.1f}%")
    total_a = sum(counts["A"].values())
    total_b = sum(counts["B"].values())
    print(f"{'all':10s} {'':>4s} {len(runs):5d} {total_a:5d} {total_b:5d}   worst cell {100 * worst:.1f}%")

    print("\nruns whose retrograde flag differs:")
    print(f"index  {'factors':44s} A retro  B retro  A min sdot  B min sdot  divergence")
    for run in runs:
        (sa, ea), (sb, eb) = results["A"][run.index], results["B"][run.index]
        if sa["retrograde"] != sb["retrograde"]:
            f = run.factors
            label = f"{f['sequence']} fill {f['fill']} {f['position']} C_f {f['C_f']:g}"
            flags = f"{sa['retrograde']!s:>7s}  {sb['retrograde']!s:>7s}"
            margins = f"{sa['min_separation_speed']:11.4f} {sb['min_separation_speed']:11.4f}"
            print(f"{run.index:5d}  {label:44s} {flags} {margins}  {first_divergence(ea, eb)}")


if __name__ == "__main__":
    main()
