"""Which runs' event counts are settled: the Apollo grid at four solver settings.

Every run of the `apollo-sm-jettison` grid, shortened to `--duration` (60 s by default), is
run with the fast engine at

- `default`: the scenario's own settings (rtol 1e-8, max_step 0.1 s),
- `step`: max_step 0.002 s at the default rtol,
- `finest`: rtol 1e-10 and max_step 0.002 s,
- `verify`: what a sweep's default `verify` re-runs it at (rtol x 0.01, max_step x 0.25),

and prints, for each other setting against `default`, the runs whose contact or
separation count (what `slosh.store.settled` compares, with the retrograde flag) differs;
then which of those sets are equal, and the runs in which each setting disagrees with
`finest`. The answer to "are the unsettled runs exactly the runs that differ?" is read
off it (docs/model.md, "Settled runs"). Run by hand (about a minute on two cores):

    .venv/bin/python bench/settled_events.py [--duration 60] [--jobs 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from concurrent.futures import ProcessPoolExecutor

SETTINGS = {
    "default": {},
    "step": {"max_step": 0.002},
    "finest": {"rtol": 1e-10, "max_step": 0.002},
    "verify": {"rtol": 1e-10, "max_step": 0.025},
}
COMPARED = ("retrograde", "contacts", "separations")


def one_run(doc: dict) -> dict[str, tuple]:
    """The compared summary fields of one run at each setting."""
    from slosh.engine import simulate
    from slosh.scenario import Scenario

    out = {}
    for name, solver in SETTINGS.items():
        run = copy.deepcopy(doc)
        run.setdefault("solver", {}).update(solver)
        summary = simulate(Scenario.model_validate(run), history=False).summary
        out[name] = tuple(summary[field] for field in COMPARED)
    return out


def grid_documents(duration: float) -> list[tuple[int, dict, dict]]:
    from slosh.presets import get_preset
    from slosh.sweeps.grid import expand
    from slosh.sweeps.models import Grid

    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=100_000)
    docs = []
    for run in runs.runs:
        doc = copy.deepcopy(run.scenario)
        doc["duration"], doc["output"] = duration, {"interval": duration}
        docs.append((run.index, run.factors, doc))
    return docs


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", help="write every run's figures here")
    args = parser.parse_args()
    docs = grid_documents(args.duration)
    started = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(one_run, [doc for _, _, doc in docs], chunksize=8))
    took = time.perf_counter() - started
    print(f"{len(docs)} runs of {args.duration:g} s at {len(SETTINGS)} settings: {took:.1f} s")
    index = [i for i, _, _ in docs]
    differ = {}
    for name in SETTINGS:
        if name == "default":
            continue
        differ[name] = {i for i, r in zip(index, results, strict=True) if r[name] != r["default"]}
        flags = sum(r[name][0] != r["default"][0] for r in results)
        print(
            f"  {name:>7} vs default: {len(differ[name]):4d} runs differ ({flags} retrograde flags):"
            f" {sorted(differ[name])}"
        )
    for a, b in (("verify", "step"), ("verify", "finest")):
        print(
            f"  {a} differs exactly where {b} does: {differ[a] == differ[b]}"
            f" (only {a}: {sorted(differ[a] - differ[b])}, only {b}: {sorted(differ[b] - differ[a])})"
        )
    for name in ("default", "step", "verify"):
        off = [i for i, r in zip(index, results, strict=True) if r[name][1:] != r["finest"][1:]]
        print(f"  {name:>7}'s event counts differ from finest's in {len(off)} runs: {off}")
    if args.json:
        with open(args.json, "w") as out:
            rows = [{"index": i, "factors": f, **r} for (i, f, _), r in zip(docs, results, strict=True)]
            json.dump(rows, out)


if __name__ == "__main__":
    main()
