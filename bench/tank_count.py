"""Engine time against the number of tanks, and one code tree against another.

For each code tree given (default: this one), in alternating rounds so that the machine's
drift falls on both alike, a fresh process readies the fast engine and times, median of
`--repeats` runs each (no history, `wall_time`):

- the Apollo base case (one tank), and
- where the tree's engine takes several tanks: the `apollo-sm-two-tank` base case and the
  base case with its liquid split into 1, 2, 4 and 8 equal particles in the same tank
  geometry (n tanks at the one-tank centre rotated about body x, 1/n of the mass each).

Prints one line per tree and case. Compare a commit before with HEAD from a worktree:

    git worktree add /tmp/before <commit>
    .venv/bin/python bench/tank_count.py --trees /tmp/before . --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

CHILD = r"""
import copy, json, math, statistics, sys
from slosh.engine import simulate, warm_up
from slosh.presets import get_preset, preset_names
from slosh.scenario import Scenario

repeats = int(sys.argv[1])
warm_up()


def timed(data):
    scenario = Scenario.model_validate(data)
    simulate(scenario, history=False)
    return statistics.median(simulate(scenario, history=False).summary["wall_time"] for _ in range(repeats))


base = get_preset("apollo-sm-jettison")["scenario"]
out = {"base case (1 tank)": timed(base)}
if "apollo-sm-two-tank" in preset_names():
    out["apollo-sm-two-tank base case"] = timed(get_preset("apollo-sm-two-tank")["scenario"])
    tank = base["tanks"][0]
    for n in (1, 2, 4, 8):
        data = copy.deepcopy(base)
        data["tanks"] = []
        for i in range(n):
            angle = 2 * math.pi * i / n
            y, z = tank["center"][1], tank["center"][2]
            c, s = math.cos(angle), math.sin(angle)
            entry = copy.deepcopy(tank)
            entry["center"] = [0.0, y * c - z * s, y * s + z * c]
            entry["particle"]["mass"] = tank["particle"]["mass"] / n
            data["tanks"].append(entry)
        out[f"base case split into {n} tank(s)"] = timed(data)
print(json.dumps(out))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", nargs="+", default=["."], help="code trees (checkouts) to time")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    trees = [str(Path(tree).resolve()) for tree in args.trees]
    times: dict[tuple[str, str], list[float]] = defaultdict(list)
    for _ in range(args.rounds):
        for tree in trees:
            env = {**os.environ, "PYTHONPATH": tree}
            result = subprocess.run(
                [sys.executable, "-c", CHILD, str(args.repeats)],
                env=env, cwd="/", capture_output=True, text=True, check=True,
            )  # fmt: skip
            for case, seconds in json.loads(result.stdout.splitlines()[-1]).items():
                times[(tree, case)].append(seconds)
    for (tree, case), values in times.items():
        rounds = ", ".join(f"{1e3 * v:.1f}" for v in values)
        print(f"{tree:28s} {case:36s} median {1e3 * statistics.median(values):7.1f} ms  (rounds: {rounds})")


if __name__ == "__main__":
    main()
