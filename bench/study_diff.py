"""Study diff: the whole Apollo study under two code trees, run by run.

`--dump FILE` runs every run of the `apollo-sm-jettison` grid (1,260 runs, the
preset's settings, fast engine, no histories) plus its nominal (no-slosh) baselines,
in a pool of worker processes, writes one JSON line per run (index, whether it is a
nominal baseline, its factor levels, and the summary fields below that this code
tree's engine reports) and prints the tally: runs, retrograde and incomplete (a
`terminated_by` other than "duration" / "stop_radius"), per sequence x fill, and the
total engine time.

`--compare BEFORE AFTER` prints both tallies side by side, then every run whose
retrograde flag differs with the evidence for why (events, retrograde time, minimum
separation speed, how it ended), and counts the runs whose contact or separation
counts differ.

Which code tree runs is whichever `import slosh` loads, so point PYTHONPATH at it and
run from a directory that does not shadow it:

    cd /tmp
    PYTHONPATH=/tmp/before /work/main/.venv/bin/python /work/main/bench/study_diff.py --dump /tmp/before.jsonl
    PYTHONPATH=/work/main /work/main/.venv/bin/python /work/main/bench/study_diff.py --dump /tmp/after.jsonl
    /work/main/.venv/bin/python /work/main/bench/study_diff.py --compare /tmp/before.jsonl /tmp/after.jsonl

(`--compare` does not import slosh.)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

FIELDS = (
    "retrograde",
    "incomplete",
    "terminated_by",
    "contacts",
    "separations",
    "grazes",
    "chatter_guard_trips",
    "closest_approach",
    "min_separation_speed",
    "retrograde_time",
    "steps",
    "wall_time",
    "max_constraint_violation",
)
COMPLETE = ("duration", "stop_radius")


# ---------------------------------------------------------------- dump


def run_one(job: tuple[str, int, dict]) -> tuple[str, int, dict]:
    from slosh.engine import simulate
    from slosh.scenario import Scenario

    kind, index, document = job
    result = simulate(Scenario.model_validate(document), history=False, engine="fast")
    return kind, index, {k: result.summary[k] for k in FIELDS if k in result.summary}


def dump(path: Path, jobs: int) -> None:
    from concurrent.futures import ProcessPoolExecutor

    import slosh
    from slosh.engine import warm_up
    from slosh.presets import get_preset
    from slosh.sweeps.grid import expand
    from slosh.sweeps.models import Grid

    preset = get_preset("apollo-sm-jettison")
    expansion = expand(
        preset["scenario"], Grid.model_validate(preset["grid"]), include_nominal=True, max_runs=10_000
    )
    runs = {("run", r.index): r for r in expansion.runs}
    runs |= {("nominal", r.index): r for r in expansion.nominal}
    work = [(kind, index, run.scenario) for (kind, index), run in runs.items()]
    print(
        f"slosh from {Path(slosh.__file__).parent}: {len(expansion.runs)} runs + "
        f"{len(expansion.nominal)} nominal, {jobs} workers",
        flush=True,
    )
    started = time.perf_counter()
    records = []
    with ProcessPoolExecutor(max_workers=jobs, initializer=warm_up) as pool:
        for kind, index, summary in pool.map(run_one, work, chunksize=8):
            run = runs[(kind, index)]
            records.append({"kind": kind, "index": index, "factors": run.factors, "summary": summary})
    elapsed = time.perf_counter() - started
    with path.open("w") as out:
        for record in records:
            out.write(json.dumps(record) + "\n")
    print(f"wrote {len(records)} lines to {path} in {elapsed:.1f} s (pool wall time, incl. compile)")
    print_tallies({"": tally(records)})


# ---------------------------------------------------------------- tally / compare


def incomplete(summary: dict) -> bool:
    return summary.get("terminated_by") not in COMPLETE


def tally(records: list[dict]) -> dict:
    cells: dict[tuple, Counter] = {}
    total = Counter()
    nominal = Counter()
    for r in records:
        s = r["summary"]
        counts = Counter(runs=1, retrograde=bool(s["retrograde"]), incomplete=incomplete(s))
        counts["wall"] = s.get("wall_time", 0.0)
        if r["kind"] == "nominal":
            nominal.update(counts)
            continue
        key = (r["factors"]["sequence"], str(r["factors"]["fill"]))
        cells.setdefault(key, Counter()).update(counts)
        total.update(counts)
    endings = Counter(r["summary"].get("terminated_by") for r in records if r["kind"] == "run")
    return {"cells": cells, "total": total, "nominal": nominal, "endings": endings}


def print_tallies(tallies: dict[str, dict]) -> None:
    labels = list(tallies)
    keys = sorted(set().union(*(t["cells"] for t in tallies.values())))
    head = "".join(f" {(lb + ' ') if lb else ''}{'retro':>5s} {'incompl':>7s}" for lb in labels)
    print(f"\n{'sequence':10s} {'fill':>5s} {'runs':>5s}{head}")

    def row(name: str, fill: str, get) -> None:
        cells = [get(tallies[lb]) for lb in labels]
        runs = max(c["runs"] for c in cells)
        body = "".join(
            f" {' ' * (len(lb) + 1) if lb else ''}{c['retrograde']:5d} {c['incomplete']:7d}"
            for lb, c in zip(labels, cells, strict=True)
        )
        print(f"{name:10s} {fill:>5s} {runs:5d}{body}")

    for key in keys:
        row(key[0], key[1], lambda t, key=key: t["cells"].get(key, Counter()))
    row("all grid", "", lambda t: t["total"])
    if any(t["nominal"]["runs"] for t in tallies.values()):
        row("nominal", "", lambda t: t["nominal"])
    for lb in labels:
        t = tallies[lb]
        wall = t["total"]["wall"] + t["nominal"]["wall"]
        endings = ", ".join(f"{k}={v}" for k, v in sorted(t["endings"].items(), key=str))
        print(f"{lb or 'total'}: engine time {wall:.1f} s summed over runs; grid endings: {endings}")


def load(path: str) -> dict[tuple[str, int], dict]:
    with open(path) as f:
        records = [json.loads(line) for line in f if line.strip()]
    return {(r["kind"], r["index"]): r for r in records}


def fmt(value, spec: str = "") -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return format(value, spec or ".4g")
    return str(value)


def pair(a: dict, b: dict, key: str, spec: str = "") -> str:
    return f"{fmt(a.get(key), spec)}->{fmt(b.get(key), spec)}"


def compare(before_path: str, after_path: str) -> None:
    before, after = load(before_path), load(after_path)
    print(f"BEFORE = {before_path} ({len(before)} lines), AFTER = {after_path} ({len(after)} lines)")
    print_tallies({"BEFORE": tally(list(before.values())), "AFTER": tally(list(after.values()))})
    missing = sorted(set(before) ^ set(after))
    if missing:
        print(f"\n{len(missing)} runs are in only one file: {missing[:20]}")
    common = sorted(set(before) & set(after))

    flipped = [
        k
        for k in common
        if bool(before[k]["summary"]["retrograde"]) != bool(after[k]["summary"]["retrograde"])
    ]
    print(
        f"\nruns whose retrograde flag differs: {len(flipped)}"
        f" (to retrograde {sum(bool(after[k]['summary']['retrograde']) for k in flipped)},"
        f" to not {sum(not after[k]['summary']['retrograde'] for k in flipped)})"
    )
    print(
        "  values are BEFORE->AFTER; c/s/g = contacts/separations/grazes; t_retro = retrograde_time;"
        " min sdot = min_separation_speed"
    )
    for k in flipped:
        a, b = before[k]["summary"], after[k]["summary"]
        f = after[k]["factors"]
        label = " ".join(f"{name}={value}" for name, value in f.items())
        print(f"  {k[0]} {k[1]:4d}  {label}")
        print(
            f"        retro {a['retrograde']!s}->{b['retrograde']!s}"
            f"  c {pair(a, b, 'contacts')}  s {pair(a, b, 'separations')}  g {pair(a, b, 'grazes')}"
            f"  t_retro {pair(a, b, 'retrograde_time', '.3f')}"
            f"  min sdot {pair(a, b, 'min_separation_speed', '.3e')}"
            f"  ended {pair(a, b, 'terminated_by')}"
            f"  chatter {pair(a, b, 'chatter_guard_trips')}"
            f"  closest {pair(a, b, 'closest_approach', '.4f')}"
        )

    def differs(key: str) -> list:
        return [k for k in common if before[k]["summary"].get(key) != after[k]["summary"].get(key)]

    contacts, separations = differs("contacts"), differs("separations")
    either = set(contacts) | set(separations)
    print(
        f"\nruns whose contact count differs: {len(contacts)}; separation count: {len(separations)};"
        f" either: {len(either)} of {len(common)}"
    )
    if either:
        delta_c = Counter(after[k]["summary"]["contacts"] - before[k]["summary"]["contacts"] for k in either)
        delta_s = Counter(
            after[k]["summary"]["separations"] - before[k]["summary"]["separations"] for k in either
        )
        print(f"  contacts AFTER-BEFORE: {dict(sorted(delta_c.items()))}")
        print(f"  separations AFTER-BEFORE: {dict(sorted(delta_s.items()))}")
        with_flip = len(either & set(flipped))
        print(f"  of these, retrograde flag also differs: {with_flip}")
    endings = Counter(
        (before[k]["summary"].get("terminated_by"), after[k]["summary"].get("terminated_by"))
        for k in common
        if before[k]["summary"].get("terminated_by") != after[k]["summary"].get("terminated_by")
    )
    print(f"runs whose terminated_by differs: {sum(endings.values())} {dict(endings) if endings else ''}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--dump", metavar="FILE", help="run the study with the slosh on PYTHONPATH")
    mode.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"), help="two dumps")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes for --dump")
    args = parser.parse_args()
    if args.dump:
        if args.jobs < 1:
            parser.error("--jobs: must be 1 or more")
        dump(Path(args.dump), args.jobs)
    else:
        compare(*args.compare)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
