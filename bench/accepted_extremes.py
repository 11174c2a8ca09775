"""Many scenarios drawn across the accepted ranges, through both engines, tallied.

The larger version of tests/engine/test_accepted_extremes.py: every accepted draw must
finish, fail with a named error or stop at the cap; this prints how many did which, per
engine, and every draw that hung or failed otherwise (with what was changed).

    .venv/bin/python bench/accepted_extremes.py [EXAMPLES=500] [CAP_SECONDS=2]
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hypothesis import HealthCheck, given, settings

from slosh.engine import warm_up
from slosh.execution.compute import STOP_GRACE_SECONDS
from tests.engine.extremes import ENDINGS, drawn_scenarios, run_capped, validate

GRACE = STOP_GRACE_SECONDS


def main() -> int:
    examples = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    cap = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
    warm_up()
    tally = {engine: collections.Counter() for engine in ("fast", "reference")}
    refused = collections.Counter()
    bad: list[tuple] = []
    failed: list[tuple] = []  # ended with a named error: allowed, but worth a look
    slowest: dict[str, float] = {"fast": 0.0, "reference": 0.0}

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(drawn=drawn_scenarios())
    def draw(drawn):
        scenario_dict, changes = drawn
        scenario = validate(scenario_dict)
        if scenario is None:
            refused["refused"] += 1
            return
        for engine in ("fast", "reference"):
            ended = run_capped(scenario, engine, cap, GRACE)
            tally[engine][ended.outcome] += 1
            slowest[engine] = max(slowest[engine], ended.seconds)
            if ended.outcome not in ENDINGS:
                bad.append((engine, changes, ended))
            elif ended.outcome in ("numerical", "step_size"):
                failed.append((engine, changes, ended))

    started = time.perf_counter()
    draw()
    print(f"{examples} draws in {time.perf_counter() - started:.0f} s (cap {cap:g} s, grace {GRACE:g} s)")
    print(f"refused at validation: {refused['refused']}")
    for engine, counts in tally.items():
        line = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        print(f"{engine:9s}: accepted {sum(counts.values())}: {line}; slowest {slowest[engine]:.2f} s")
    for engine, changes, ended in failed:
        print(f"failed (named) on {engine}: {ended.detail[:160]}\n  changes: {changes}")
    for engine, changes, ended in bad:
        print(f"NOT ENDED WELL on {engine}: {ended.outcome}: {ended.detail[:300]}\n  changes: {changes}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
