"""Right-hand-side benchmark: one compiled evaluation of the Apollo base case's equations.

Times `rhs_into_and_wall` (the right-hand side and the wall's workspace, what each of a
step's twelve stages calls) in a compiled loop at the base case's initial state, free
(contact mode 0) and on the wall (mode 1), with gravity and with mu = 0 (no gravity
chain), and prints ns per evaluation (best of 5 loops of 2 million). Run by hand:

    .venv/bin/python bench/rhs.py

The loop nudges the state by 1e-9 m each evaluation so that nothing is hoisted out of it.
Its first call compiles it (a few seconds; cache off, so that a change of the kernels is
always what is measured).
"""

from __future__ import annotations

import time

import numba
import numpy as np

from slosh.engine import _kernels as k
from slosh.engine._model import build_model
from slosh.presets import get_preset
from slosh.scenario import Scenario

EVALUATIONS = 2_000_000
LOOPS = 5


@numba.njit(cache=False)
def _evaluate(n, y, p, u, mode, dy, ws):
    total = 0.0
    for _ in range(n):
        y[0] += 1e-9
        k.rhs_into_and_wall(y, p, u, mode, dy, ws)
        total += dy[3]
    return total


def main() -> None:
    model = build_model(Scenario.model_validate(get_preset("apollo-sm-jettison")["scenario"]))
    u = model.segments[0].controls.copy()
    ws = k.workspace(model.n_tanks)
    dy = np.empty(model.y0.size)
    for label, mu in (("gravity", model.params[k.P_MU]), ("mu = 0", 0.0)):
        p = model.params.copy()
        p[k.P_MU] = mu
        for mode in (0, 1):
            _evaluate(10, model.y0.copy(), p, u, mode, dy, ws)
            best = float("inf")
            for _ in range(LOOPS):
                y = model.y0.copy()
                started = time.perf_counter()
                _evaluate(EVALUATIONS, y, p, u, mode, dy, ws)
                best = min(best, time.perf_counter() - started)
            where = "on the wall" if mode else "free"
            print(f"{label:8s} {where:12s} {1e9 * best / EVALUATIONS:6.1f} ns per evaluation")


if __name__ == "__main__":
    main()
