"""Verification re-runs: how much of a retrograde fraction is integration error.

The slosh dynamics are chaotic: a run's retrograde flag can depend on the last digits of
its integration. `verify` re-runs a seeded share of the grid runs with the solver
tightened, rtol x `rtol_factor` and max_step x `max_step_factor`, and the tally counts
the pairs whose flags differ (`flag_changes`). The subset is drawn from
`SeedSequence(seed, spawn_key=(VERIFY_STREAM, 0))` with the verify seed (by default the
dispersions'), so it is the same for the same request. A verify run has the index of the
grid run it re-runs and the VERIFY role (slosh.store.RunRole).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from pydantic import ValidationError

from slosh.scenario import DEFAULT_RTOL, Scenario

from .dispersion_models import Verify
from .dispersions import VERIFY_STREAM
from .models import ExpandedRun, GridError


def chosen_indices(n_runs: int, verify: Verify, seed: int) -> list[int]:
    """The grid run indices to re-run: round(fraction x runs) of them (at least one), sorted."""
    m = min(n_runs, max(1, round(verify.fraction * n_runs)))
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(VERIFY_STREAM, 0)))
    return sorted(int(i) for i in rng.choice(n_runs, size=m, replace=False))


def tightened(scenario: dict, verify: Verify, engine: str) -> dict:
    """The scenario with its solver tightened (rtol from the engine's default when unset)."""
    solver = dict(scenario.get("solver") or {})
    rtol = solver.get("rtol") or DEFAULT_RTOL[engine]
    solver["rtol"] = rtol * verify.rtol_factor
    solver["max_step"] = solver.get("max_step", 0.1) * verify.max_step_factor
    return {**scenario, "solver": solver}


def verify_runs(runs: Sequence[ExpandedRun], verify: Verify, seed: int, engine: str) -> Iterator[ExpandedRun]:
    """The VERIFY runs of a sweep one at a time, each validated (a 422 naming the factor that
    breaks it); `runs` are the grid runs (a list, or a Plan's `runs`, which rebuilds each)."""
    for index in chosen_indices(len(runs), verify, seed):
        run = runs[index]
        doc = tightened(run.scenario, verify, engine)
        try:
            Scenario.model_validate(doc)
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            field = "rtol_factor" if "rtol" in where else "max_step_factor"
            raise GridError(
                [
                    {
                        "loc": ["body", "verify", field],
                        "msg": f"the tightened re-run of run {index} is invalid: {where}: {first['msg']}",
                    }
                ]
            ) from None
        yield ExpandedRun(
            index=run.index,
            scenario=doc,
            factors=dict(run.factors),
            levels=list(run.levels),
            sample=None if run.sample is None else dict(run.sample),
        )
