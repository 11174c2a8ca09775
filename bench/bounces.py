"""Bounces that settle: the Apollo base case at restitutions 0.2-0.8, one line per run.

For each sequence of `slosh.presets.apollo.SEQUENCES` x restitution e in RESTITUTIONS
(`tanks.0.restitution`), the `apollo-sm-jettison` base case (fill 3, C_f 300, particle
at the aft end) runs with the fast engine to `--duration` (default: the preset's 600 s);
`--grid-positions` adds initial positions from the preset's grid (named, or
DEFAULT_POSITIONS when none are named). Per run: terminated_by, t_end, contacts (how
many bounced), separations, chatter-guard trips, other event kinds, steps, engine wall
time, history samples. A run that bounces on and on can take long: each runs in a
process of its own, killed after `--timeout` seconds of wall clock and reported as
"timeout". Summary: runs that reached the full duration, runs ended by the event limit,
timeouts, the largest wall time. Run by hand:

    .venv/bin/python bench/bounces.py [--duration 600] [--timeout 120] [--jobs 2]
        [--grid-positions [LABEL ...]]
"""

from __future__ import annotations

import argparse
import copy
import multiprocessing
import time
from collections import Counter
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait

from slosh.engine import simulate, warm_up
from slosh.presets import apollo, get_preset
from slosh.scenario import Scenario

RESTITUTIONS = (0.2, 0.4, 0.6, 0.8)
DEFAULT_POSITIONS = ("mid:center", "half:0.5@90", "mid:0.9@180")
LISTED_KINDS = ("contact", "separation", "chatter_guard")


@dataclass
class Case:
    sequence: str
    restitution: float
    position: str
    data: dict


@dataclass
class Running:
    case: Case
    process: multiprocessing.Process
    conn: Connection
    started: float


def cases(duration: float | None, positions: list[str]) -> list[Case]:
    base = get_preset("apollo-sm-jettison")["scenario"]
    if duration is not None:
        base["duration"] = duration
    normalized = apollo.initial_positions()
    out = []
    for sequence, firings in apollo.SEQUENCES.items():
        for position in positions:
            for e in RESTITUTIONS:
                data = copy.deepcopy(base)
                data["schedule"] = [dict(f) for f in firings]
                tank = data["tanks"][0]
                tank["restitution"] = e
                tank["particle"]["position_normalized"] = list(normalized[position])
                out.append(Case(sequence, e, position, data))
    return out


def run_case(data: dict) -> dict:
    """One run's figures (in the child process)."""
    result = simulate(Scenario.model_validate(data), history=True, engine="fast")
    s, events = result.summary, result.history.events
    kinds = Counter(e["kind"] for e in events)
    return {
        "terminated_by": s["terminated_by"],
        "t_end": s["t_end"],
        "contacts": s["contacts"],
        "bounces": sum(bool(e.get("bounce")) for e in events if e["kind"] == "contact"),
        "separations": s["separations"],
        "chatter_guard_trips": s["chatter_guard_trips"],
        "other": {kind: n for kind, n in kinds.items() if kind not in LISTED_KINDS},
        "steps": s["steps"],
        "wall_time": s["wall_time"],
        "samples": int(result.history.t.size),
    }


def child(conn: Connection, data: dict) -> None:
    try:
        conn.send(run_case(data))
    except Exception as error:  # reported on the case's line, not raised
        conn.send({"error": repr(error)})
    finally:
        conn.close()


def start(context: multiprocessing.context.BaseContext, case: Case) -> Running:
    receive, send = context.Pipe(duplex=False)
    process = context.Process(target=child, args=(send, case.data), daemon=True)
    process.start()
    send.close()
    return Running(case, process, receive, time.perf_counter())


def finish(running: Running, timed_out: bool) -> dict:
    if timed_out:
        running.process.kill()
        out = {"error": "timeout"}
    else:
        try:
            out = running.conn.recv()
        except EOFError:
            out = {"error": f"died (exit code {running.process.exitcode})"}
    running.process.join()
    running.conn.close()
    out["elapsed"] = time.perf_counter() - running.started
    return out


def run_all(todo: list[Case], jobs: int, timeout: float):
    """Yield (case, figures) as runs finish, at most `jobs` at a time, each killed after `timeout` s."""
    # Forked children inherit the parent's compiled engine, so none compiles inside its run.
    context = multiprocessing.get_context("fork")
    pending, active = list(todo), []
    while pending or active:
        while pending and len(active) < jobs:
            active.append(start(context, pending.pop(0)))
        deadline = min(r.started for r in active) + timeout
        ready = wait([r.conn for r in active], timeout=max(0.0, deadline - time.perf_counter()))
        now = time.perf_counter()
        for running in list(active):
            overdue = now - running.started >= timeout
            if running.conn in ready or overdue:
                active.remove(running)
                yield running.case, finish(running, timed_out=running.conn not in ready)


HEADER = (
    f"{'sequence':8s} {'e':>4s} {'position':12s} {'ended by':12s} {'t_end s':>8s} {'cont':>7s} "
    f"{'bounce':>7s} {'sep':>7s} {'chatter':>7s} {'other':8s} {'steps':>9s} {'wall ms':>9s} {'samples':>7s}"
)


def line(case: Case, r: dict) -> str:
    name = f"{case.sequence:8s} {case.restitution:4.1f} {case.position:12s}"
    if "error" in r:
        return f"{name} {r['error']:12s} (after {r['elapsed']:.1f} s wall clock)"
    other = ",".join(f"{k}:{n}" for k, n in sorted(r["other"].items())) or "-"
    counts = f"{r['contacts']:7d} {r['bounces']:7d} {r['separations']:7d} {r['chatter_guard_trips']:7d}"
    return (
        f"{name} {r['terminated_by']:12s} {r['t_end']:8.2f} {counts} {other:8s} {r['steps']:9d} "
        f"{1e3 * r['wall_time']:9.1f} {r['samples']:7d}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="simulated seconds per run (default: the preset's)")
    parser.add_argument("--timeout", type=float, default=120.0, help="wall-clock limit per run, s")
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel (processes)")
    parser.add_argument(
        "--grid-positions",
        nargs="*",
        metavar="LABEL",
        help=f"also these positions of the preset's grid (none named: {', '.join(DEFAULT_POSITIONS)})",
    )
    args = parser.parse_args()
    known = apollo.initial_positions()
    extra = [] if args.grid_positions is None else list(args.grid_positions or DEFAULT_POSITIONS)
    unknown = [label for label in extra if label not in known]
    if unknown:
        parser.error(f"unknown positions {unknown}; known: {list(known)}")
    if args.jobs < 1 or args.timeout <= 0 or (args.duration is not None and args.duration <= 0):
        parser.error("--jobs, --timeout and --duration must be positive")
    positions = ["aft", *[label for label in extra if label != "aft"]]

    todo = cases(args.duration, positions)
    print(
        f"duration={todo[0].data['duration']:g} s timeout={args.timeout:g} s jobs={args.jobs} "
        f"runs={len(todo)} (compile/load: {warm_up():.1f} s)"
    )
    print(HEADER)
    started = time.perf_counter()
    results = []
    for case, r in run_all(todo, args.jobs, args.timeout):
        results.append(r)
        print(line(case, r), flush=True)
    done = [r for r in results if "error" not in r]
    full = sum(r["terminated_by"] == "duration" and r["t_end"] >= todo[0].data["duration"] for r in done)
    print(
        f"full duration {full}/{len(results)}, event_limit "
        f"{sum(r['terminated_by'] == 'event_limit' for r in done)}, "
        f"timeout {sum(r.get('error') == 'timeout' for r in results)}, "
        f"other errors {sum('error' in r and r['error'] != 'timeout' for r in results)}, "
        f"max wall {max((1e3 * r['wall_time'] for r in done), default=0.0):.1f} ms, "
        f"total {time.perf_counter() - started:.1f} s"
    )


if __name__ == "__main__":
    main()
