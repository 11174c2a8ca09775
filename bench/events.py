"""Event completeness: the Apollo grid's contact/separation events at two step caps.

Every run of the `apollo-sm-jettison` grid (or `--sequence` of it, or `--limit` runs
spread evenly over it), shortened to `--duration`, is run with the fast engine twice:
at the scenario's own settings, and with `solver.max_step` set to `--fine-step`. Events
are seen as sign changes between steps, so one that comes and goes within a step is
missed; a run whose event sequence changes when the step is capped finely has missed
(or invented) some. Only the kinds in COMPARED are compared (same count of each kind,
same kinds in the same order, times equal within `--time-tol`); other kinds are
counted. Walking both sequences in time, an event with no same-kind partner within
`--pair-window` on the other side is one that side alone saw (a missed brief flight).
Prints the tallies, every mismatching run with its first differing event, the
retrograde flags that differ, and each setting's total engine wall time. `--rtol` runs
both settings at that tolerance, to compare where integration error is below
`--time-tol`. Run by hand:

    .venv/bin/python bench/events.py [--duration 60] [--fine-step 0.002] [--time-tol 1e-6]
        [--pair-window 0.01] [--rtol R] [--sequence original|revised] [--limit N] [--jobs 2]
        [--json FILE]

Histories are asked for (the events come from them) on a one-sample-per-run output
grid: events are recorded at their instants whatever the grid (`_driver` appends them
to `RawRun.events`, `build_history` passes them all through `_events_in`).
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

from pydantic import ValidationError

from slosh.engine import simulate, warm_up
from slosh.presets import apollo, get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid

COMPARED = ("contact", "separation", "graze")
SETTINGS = ("default", "fine")


@dataclass
class Side:
    """One run at one setting: its compared events and what the summary says."""

    events: list[tuple[float, str]]
    other: dict[str, int]
    retrograde: bool
    terminated_by: str
    steps: int
    wall_time: float


@dataclass
class Comparison:
    index: int
    factors: dict
    default: Side
    fine: Side
    counts_differ: bool = False
    order_differs: bool = False
    times_differ: bool = False
    max_dt: float | None = None  # largest |dt| when the kinds match in order
    first: dict | None = None  # the first differing event
    unpaired: dict | None = None  # the first event only one side has (within the pair window)
    notes: list[str] = field(default_factory=list)

    @property
    def mismatch(self) -> bool:
        return self.counts_differ or self.order_differs or self.times_differ


def grid_runs(
    duration: float, sequence: str | None, limit: int | None, rtol: float | None
) -> list[tuple[int, dict, dict]]:
    """(index, factor levels, scenario document) for the runs asked for."""
    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=100_000).runs
    if sequence is not None:
        runs = [run for run in runs if run.factors["sequence"] == sequence]
    if limit is not None and limit < len(runs):
        picks = sorted({round(i * (len(runs) - 1) / max(1, limit - 1)) for i in range(limit)})
        runs = [runs[i] for i in picks]
    out = []
    for run in runs:
        doc = copy.deepcopy(run.scenario)
        doc["duration"] = duration
        doc["output"] = {"interval": duration}
        if rtol is not None:  # both settings at this tolerance
            doc.setdefault("solver", {})["rtol"] = rtol
        out.append((run.index, run.factors, doc))
    return out


def run_side(doc: dict) -> Side:
    result = simulate(Scenario.model_validate(doc), history=True, engine="fast")
    s, events = result.summary, result.history.events
    return Side(
        events=[(e["t"], e["kind"]) for e in events if e["kind"] in COMPARED],
        other=dict(Counter(e["kind"] for e in events if e["kind"] not in COMPARED)),
        retrograde=s["retrograde"],
        terminated_by=s["terminated_by"],
        steps=s["steps"],
        wall_time=s["wall_time"],
    )


def first_difference(a: list[tuple[float, str]], b: list[tuple[float, str]], tol: float) -> dict | None:
    """The first position where kinds differ, one side has ended, or times differ beyond `tol`."""
    for i in range(max(len(a), len(b))):
        ea = a[i] if i < len(a) else None
        eb = b[i] if i < len(b) else None
        if ea is None or eb is None or ea[1] != eb[1] or abs(ea[0] - eb[0]) > tol:
            return {"position": i, "default": ea, "fine": eb}
    return None


def first_unpaired(a: list[tuple[float, str]], b: list[tuple[float, str]], window: float) -> dict | None:
    """The first event (in time) of either side with no same-kind event within `window` at its place.

    Walks both sequences together, so that a brief flight that only one side saw shows
    as that side's event, not as the drift of the times after it.
    """
    i = j = 0
    while i < len(a) or j < len(b):
        ea = a[i] if i < len(a) else None
        eb = b[j] if j < len(b) else None
        if ea is not None and eb is not None and ea[1] == eb[1] and abs(ea[0] - eb[0]) <= window:
            i, j = i + 1, j + 1
        elif eb is None or (ea is not None and ea[0] <= eb[0]):
            return {"side": "default", "event": ea}
        else:
            return {"side": "fine", "event": eb}
    return None


def compare(index: int, factors: dict, default: Side, fine: Side, tol: float, window: float) -> Comparison:
    c = Comparison(index=index, factors=factors, default=default, fine=fine)
    kinds_a = [kind for _, kind in default.events]
    kinds_b = [kind for _, kind in fine.events]
    c.counts_differ = Counter(kinds_a) != Counter(kinds_b)
    c.order_differs = not c.counts_differ and kinds_a != kinds_b
    if kinds_a == kinds_b:
        dts = [abs(ta - tb) for (ta, _), (tb, _) in zip(default.events, fine.events, strict=True)]
        c.max_dt = max(dts, default=0.0)
        c.times_differ = c.max_dt > tol
    c.first = first_difference(default.events, fine.events, tol)
    if c.counts_differ or c.order_differs or (c.max_dt or 0.0) > window:
        c.unpaired = first_unpaired(default.events, fine.events, window)
    if default.other != fine.other:
        c.notes.append(f"other kinds {default.other} vs {fine.other}")
    if default.terminated_by != fine.terminated_by:
        c.notes.append(f"terminated_by {default.terminated_by} vs {fine.terminated_by}")
    return c


def run_case(args: tuple[int, dict, dict, float, float, float]) -> Comparison:
    index, factors, doc, fine_step, tol, window = args
    default = run_side(doc)
    fine_doc = copy.deepcopy(doc)
    fine_doc.setdefault("solver", {})["max_step"] = fine_step
    return compare(index, factors, default, run_side(fine_doc), tol, window)


def labels(factors: dict) -> str:
    return " ".join(f"{name}={value}" for name, value in factors.items())


def event_text(event: tuple[float, str] | None) -> str:
    return "(none)" if event is None else f"{event[1]} @ {event[0]:.9f} s"


def kind_counts(side: Side) -> str:
    counts = Counter(kind for _, kind in side.events)
    text = "/".join(str(counts.get(kind, 0)) for kind in COMPARED)
    return text + (f" +{side.other}" if side.other else "")


DT_EDGES = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)


def dt_bins(dts: list[float]) -> str:
    """How many of `dts` fall at or below each edge (and above the last)."""
    counts, lower = [], -1.0
    for edge in DT_EDGES:
        counts.append(f"<={edge:g}: {sum(lower < dt <= edge for dt in dts)}")
        lower = edge
    return ", ".join([*counts, f">{DT_EDGES[-1]:g}: {sum(dt > DT_EDGES[-1] for dt in dts)}"])


def report(results: list[Comparison], args: argparse.Namespace, elapsed: float) -> None:
    matched = [c for c in results if c.max_dt is not None]
    largest = max(matched, key=lambda c: c.max_dt, default=None)
    other = {s: sum((Counter(getattr(c, s).other) for c in results), Counter()) for s in SETTINGS}
    print(
        f"duration={args.duration:g} s fine max_step={args.fine_step:g} s time tol={args.time_tol:g} s "
        f"sequence={args.sequence or 'all'} jobs={args.jobs} rtol={args.rtol or 'engine default'}"
    )
    print(f"  runs                                {len(results):8d}")
    print(f"  counts differ                       {sum(c.counts_differ for c in results):8d}")
    print(f"  same counts, order differs          {sum(c.order_differs for c in results):8d}")
    print(f"  kinds match, times differ > tol     {sum(c.times_differ for c in results):8d}")
    if largest is not None:
        print(f"  largest |dt| among matched runs     {largest.max_dt:8.3g} s  (run {largest.index})")
        print(f"  matched runs by largest |dt|        {dt_bins([c.max_dt for c in matched])}")
    differ = [c for c in results if c.counts_differ]
    more = Counter("fine" if len(c.fine.events) > len(c.default.events) else "default" for c in differ)
    print(f"  counts differ: more events in       fine {more['fine']}, default {more['default']}")
    unpaired = Counter(c.unpaired["side"] for c in results if c.unpaired)
    print(
        f"  runs with an event only one side has (none within {args.pair_window:g} s): "
        f"{sum(unpaired.values())} (first one in fine {unpaired['fine']}, in default {unpaired['default']})"
    )
    for s in SETTINGS:
        total = sum(len(getattr(c, s).events) for c in results)
        print(f"  {s:7s} compared events {total:8d}   other kinds {dict(other[s])}")
        steps = sum(getattr(c, s).steps for c in results)
        wall = sum(getattr(c, s).wall_time for c in results)
        print(f"  {s:7s} engine wall time {wall:8.2f} s   steps {steps}")
    print(f"  elapsed (with {args.jobs} processes)     {elapsed:8.1f} s")
    mismatching = [c for c in results if c.mismatch]
    print(f"mismatching runs ({len(mismatching)}): counts {'/'.join(COMPARED)} default vs fine")
    for c in mismatching:
        what = f"times (max {c.max_dt:.3g} s)" if c.times_differ else ""
        what = "counts" if c.counts_differ else "order" if c.order_differs else what
        first = c.first or {"position": "-", "default": None, "fine": None}
        print(
            f"  {c.index:5d} {labels(c.factors)}: {what}; {kind_counts(c.default)} vs {kind_counts(c.fine)};"
            f" first at #{first['position']}: {event_text(first['default'])} | {event_text(first['fine'])}"
            + (f"; only in {c.unpaired['side']}: {event_text(c.unpaired['event'])}" if c.unpaired else "")
            + "".join(f"; {note}" for note in c.notes)
        )
    noted = [c for c in results if c.notes and not c.mismatch]
    for c in noted:
        print(f"  {c.index:5d} {labels(c.factors)}: events match; " + "; ".join(c.notes))
    flips = [c for c in results if c.default.retrograde != c.fine.retrograde]
    print(f"retrograde flags that differ ({len(flips)}): default vs fine")
    for c in flips:
        print(f"  {c.index:5d} {labels(c.factors)}: {c.default.retrograde} vs {c.fine.retrograde}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    parser.add_argument("--fine-step", type=float, default=0.002, help="solver.max_step of the fine run, s")
    parser.add_argument("--time-tol", type=float, default=1e-6, help="event times agree within this, s")
    parser.add_argument(
        "--pair-window", type=float, default=0.01, help="events this close (s) count as the same one"
    )
    parser.add_argument("--rtol", type=float, help="solver.rtol of both settings (default: the engine's)")
    parser.add_argument("--sequence", choices=sorted(apollo.SEQUENCES), help="only this sequence's runs")
    parser.add_argument("--limit", type=int, help="at most this many runs, spread evenly over the grid")
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel (processes)")
    parser.add_argument("--json", metavar="FILE", help="write the per-run comparison here")
    args = parser.parse_args()
    positive = (args.duration, args.fine_step, args.pair_window, args.jobs, args.limit or 1)
    if min(positive) <= 0:
        parser.error("--duration, --fine-step, --pair-window, --jobs and --limit must be positive")

    work = [
        (index, factors, doc, args.fine_step, args.time_tol, args.pair_window)
        for index, factors, doc in grid_runs(args.duration, args.sequence, args.limit, args.rtol)
    ]
    try:
        Scenario.model_validate(work[0][2])
    except ValidationError as error:
        parser.error(f"the runs are invalid: {error}")
    started = time.perf_counter()
    # Each process compiles (or loads) the fast engine before its first run.
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=warm_up) as pool:
        results = list(pool.map(run_case, work, chunksize=4))
    report(results, args, time.perf_counter() - started)
    if args.json:
        with open(args.json, "w") as out:
            json.dump([asdict(c) for c in results], out, indent=1)


if __name__ == "__main__":
    main()
