"""Grid cells times Monte Carlo samples: the dispersed runs of a sweep, each validated.

`prepare` checks the variables and draws every sample once; `dispersed_run` makes one run
(sample s in cell c) at a time, so that slosh.sweeps.grid can stream the runs into the
store without holding them.

A sweep is accepted whole or refused before anything is stored. Two checks refuse it
with a 422 that names the variable:
- every drawn run is validated (`Scenario.model_validate`), the error naming the variable
  whose path the failing field is under, and the cell and sample of the run;
- a variable whose distribution can make an invalid scenario is refused even when this
  seed's draws happen to be valid: its value at the distribution's extreme quantiles
  (1e-9 and 1 - 1e-9, six standard deviations for a normal; every value of a choice) is
  validated in the first grid cell. A normal on a mass, say, is refused with the advice
  to use a truncnorm.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from slosh.scenario import Scenario

from . import dispersions as sampling
from . import paths
from .dispersion_models import Ball, Choice, Dispersions, Normal, Rotation, Variable
from .models import ExpandedRun, GridError

# The quantiles at which each variable's possible values are checked.
EXTREME_QUANTILES = (1e-9, 1.0 - 1e-9)


def _loc(k: int, *rest: Any) -> list:
    return ["body", "dispersions", "variables", k, *rest]


def _error(loc: list, msg: str) -> GridError:
    return GridError([{"loc": loc, "msg": msg}])


def _advice(variable: Variable) -> str:
    d = variable.distribution
    if isinstance(d, Normal):
        return " (a normal has no bounds: use a truncnorm with low/high inside the valid range)"
    if isinstance(d, Choice):
        return " (remove the invalid value)"
    return " (narrow its range, or use a truncnorm)"


def _apply_all(
    doc: dict,
    variables: list[Variable],
    parts: list,
    draws: dict[str, Any],
    where: str = "the first grid cell",
) -> dict:
    for k, variable in enumerate(variables):
        try:
            current = paths.get(doc, parts[k])
        except (KeyError, IndexError, TypeError):
            msg = f"variable {variable.name!r}: path {variable.path!r} does not exist in {where}"
            raise _error(_loc(k, "path"), msg) from None
        try:
            value = sampling.apply(variable, current, draws[variable.name])
        except sampling.DrawError as error:
            raise _error(_loc(k, "path"), f"variable {variable.name!r}: {error}") from None
        doc = paths.set_copy(doc, parts[k], value)
    return doc


def _blame(variables: list[Variable], parts: list, loc: tuple) -> int | None:
    """The last variable whose path the failing field is under (or which is under it)."""
    for k in reversed(range(len(variables))):
        n = min(len(parts[k]), len(loc))
        if tuple(str(x) for x in parts[k][:n]) == tuple(str(x) for x in loc[:n]):
            return k
    return None


def _check_paths(doc: dict, variables: list[Variable]) -> list:
    parts = []
    for k, variable in enumerate(variables):
        p = paths.parts(variable.path)
        if (why := paths.fixed(p)) is not None:
            raise _error(_loc(k, "path"), f"variable {variable.name!r}: path {variable.path!r}: {why}")
        try:
            paths.get(doc, p)
        except (KeyError, IndexError, TypeError):
            raise _error(
                _loc(k, "path"),
                f"variable {variable.name!r}: path {variable.path!r} does not exist in the scenario",
            ) from None
        parts.append(p)
    return parts


def _check_extremes(doc: dict, variables: list[Variable], parts: list) -> None:
    """Refuse a variable whose distribution can make an invalid scenario (module docstring)."""
    for k, variable in enumerate(variables):
        d = variable.distribution
        if isinstance(d, (Rotation, Ball)):
            continue  # a rotation of a valid rotation is one; a ball point is inside the tank
        if isinstance(d, Choice):
            candidates = list(d.values)
        else:
            u = np.array(EXTREME_QUANTILES).reshape(-1, 1)
            candidates = sampling.quantiles(variable, u)
        for value in candidates:
            try:
                trial = paths.set_copy(
                    doc, parts[k], sampling.apply(variable, paths.get(doc, parts[k]), value)
                )
            except sampling.DrawError as error:
                raise _error(_loc(k, "path"), f"variable {variable.name!r}: {error}") from None
            try:
                Scenario.model_validate(trial)
            except ValidationError as error:
                first = error.errors()[0]
                where = ".".join(str(p) for p in first["loc"])
                raise _error(
                    _loc(k, "distribution"),
                    f"variable {variable.name!r} can make an invalid scenario: at {json.dumps(value)}"
                    f" {where}: {first['msg']}{_advice(variable)}",
                ) from None


def _check_apart_from_grid(doc: dict, variables: list[Variable], factors: dict[str, list[str]]) -> None:
    """A variable may not share a name with a grid factor, nor set a path a factor sets (or
    one inside it, or around it): the grid's level would be overwritten, or overwrite the
    draw, and the run's record would say what did not run."""
    for k, variable in enumerate(variables):
        if variable.name in factors:
            msg = f"variable {variable.name!r} has the name of a grid factor; give it another"
            raise _error(_loc(k, "name"), msg)
        mine = [str(p) for p in paths.resolved(doc, paths.parts(variable.path))]
        for factor, factor_paths in factors.items():
            for path in factor_paths:
                theirs = [str(p) for p in paths.resolved(doc, paths.parts(path))]
                n = min(len(mine), len(theirs))
                if mine[:n] == theirs[:n]:
                    msg = (
                        f"variable {variable.name!r} sets {variable.path!r}, which grid factor {factor!r}"
                        f" sets too ({path!r}): disperse it or grid it, not both"
                    )
                    raise _error(_loc(k, "path"), msg)


@dataclass
class Prepared:
    """A sweep's dispersions, checked against its first grid cell, with every draw made."""

    variables: list[Variable]
    parts: list
    drawn: sampling.Draws
    samples: int


def prepare(
    first_cell: dict, dispersions: Dispersions, factor_paths: dict[str, list[str]] | None = None
) -> Prepared:
    """Check the variables on the first grid cell's scenario (apart from the grid, paths
    that exist, extremes that stay valid) and draw every sample.

    `factor_paths` names the paths each grid factor sets (none may be dispersed too).
    """
    variables = list(dispersions.variables)
    _check_apart_from_grid(first_cell, variables, factor_paths or {})
    parts = _check_paths(first_cell, variables)
    _check_extremes(first_cell, variables, parts)
    return Prepared(variables, parts, sampling.draw(dispersions), dispersions.samples)


def dispersed_run(
    cell: ExpandedRun, c: int, s: int, cells: int, prepared: Prepared, describe: Callable[[int], str]
) -> tuple[ExpandedRun, Scenario]:
    """Sample s in grid cell c (run s * cells + c), validated; with its model."""
    variables, parts = prepared.variables, prepared.parts
    draws = {v.name: prepared.drawn.values[v.name][s] for v in variables}
    record = prepared.drawn.sample(s)
    doc = _apply_all(cell.scenario, variables, parts, draws, describe(c))
    try:
        model = Scenario.model_validate(doc)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        k = _blame(variables, parts, tuple(first["loc"]))
        if k is None:
            raise _error(
                ["body", "dispersions"],
                f"sample {s} in {describe(c)} makes a run invalid: {where}: {first['msg']}",
            ) from None
        raise _error(
            _loc(k, "distribution"),
            f"variable {variables[k].name!r} makes a run invalid: {where}: {first['msg']}"
            f" (sample {s}, drawn {json.dumps(record[variables[k].name])}, in {describe(c)})"
            f"{_advice(variables[k])}",
        ) from None
    run = ExpandedRun(
        index=s * cells + c,
        scenario=model.model_dump(mode="json"),  # what runs: as validated
        factors=dict(cell.factors),
        levels=list(cell.levels),
        sample=dict(record),
    )
    return run, model
