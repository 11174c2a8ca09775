"""Grid expansion at submission: the full factorial, dotted paths, linked levels.

Every expanded run is validated with `Scenario.model_validate` before anything is
queued, so that a sweep either is accepted whole or is refused with a 422 that names
the factor and level that made a run invalid. Runs are built copy-on-write (only the
containers along a set path are copied), which keeps the 1,266-run Apollo sweep well
under a second.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from slosh.scenario import Scenario, nominal_scenario
from slosh.scenario.fields import field_unit

from . import paths
from .dispersion_models import Dispersions
from .models import Grid
from .sampled import dispersed_runs


class GridError(Exception):
    """A grid that parses but cannot be expanded into valid runs (422), or is too big (413)."""

    def __init__(self, errors: list[dict], status: int = 422, detail: str | None = None) -> None:
        self.errors = errors
        self.status = status
        self.detail = detail or "; ".join(e["msg"] for e in errors)
        super().__init__(self.detail)


@dataclass
class ExpandedRun:
    """One run of the sweep: its resolved scenario document and which level of each factor made it."""

    index: int
    scenario: dict
    factors: dict[str, Any]
    levels: list[int]
    nominal: bool = False
    sample: dict[str, Any] | None = None


@dataclass
class Expansion:
    """Everything the store needs to insert a sweep in one transaction."""

    factors: list[dict]  # [{"name", "kind", "levels": [label or value, ...]}]
    runs: list[ExpandedRun]
    nominal: list[ExpandedRun] = field(default_factory=list)


def _check_path(doc: Any, parts: list[str | int]) -> str | None:
    """None if `parts` names an existing element of `doc` that a factor may set, else why not."""
    if (why := paths.fixed(parts)) is not None:
        return f"path {'.'.join(str(p) for p in parts)!r}: {why}"
    node = doc
    for depth, part in enumerate(parts):
        where = ".".join(str(p) for p in parts[: depth + 1])
        if isinstance(node, dict):
            if not isinstance(part, str) or part not in node:
                return f"path {where!r} does not exist in the scenario"
            node = node[part]
        elif isinstance(node, list):
            if not isinstance(part, int) or not 0 <= part < len(node):
                return f"path {where!r} does not exist in the scenario (list of {len(node)})"
            node = node[part]
        else:
            return f"path {where!r} does not exist in the scenario ({type(node).__name__} has no elements)"
    return None


def _factor_sets(grid: Grid) -> list[list[list[tuple[str, list, Any]]]]:
    """For each factor and level, the (path, parts, value) assignments it makes."""
    out = []
    for factor in grid.factors:
        if factor.is_levels:
            out.append([[(p, paths.parts(p), v) for p, v in level.set.items()] for level in factor.levels])
        else:
            parts = paths.parts(factor.path)
            out.append([[(factor.path, parts, v)] for v in factor.values])
    return out


def _level_loc(grid: Grid, i: int, j: int, path: str | None = None) -> list:
    factor = grid.factors[i]
    if factor.is_levels:
        return ["body", "grid", "factors", i, "levels", j, "set", *([path] if path else [])]
    return ["body", "grid", "factors", i, "values", j]


def _level_name(grid: Grid, i: int, j: int) -> str:
    factor = grid.factors[i]
    if factor.is_levels:
        return f"factor {factor.name!r} level {factor.levels[j].label!r}"
    return f"factor {factor.name!r} value {json.dumps(factor.values[j])}"


def _prefix(a: tuple, b: tuple) -> bool:
    n = min(len(a), len(b))
    return tuple(str(x) for x in a[:n]) == tuple(str(x) for x in b[:n])


def _blame(grid: Grid, sets, combo: tuple[int, ...], error: ValidationError) -> GridError:
    """Name the factor and level whose assignment the first validation error falls under."""
    first = error.errors()[0]
    loc = tuple(first["loc"])
    where = ".".join(str(p) for p in loc)
    description = ", ".join(_level_name(grid, i, j) for i, j in enumerate(combo))
    for i in reversed(range(len(combo))):
        for path, parts, _ in sets[i][combo[i]]:
            if _prefix(tuple(parts), loc):
                msg = (
                    f"{_level_name(grid, i, combo[i])} makes a run invalid: {where}: {first['msg']}"
                    f" (run: {description})"
                )
                return GridError([{"loc": _level_loc(grid, i, combo[i], path), "msg": msg}])
    # No assignment touches the failing field: blame the last factor's level of this run.
    i = len(combo) - 1
    msg = (
        f"{_level_name(grid, i, combo[i])} makes a run invalid: {where}: {first['msg']} (run: {description})"
    )
    return GridError([{"loc": _level_loc(grid, i, combo[i]), "msg": msg}])


def _canonical(doc: dict) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"))


def count_runs(grid: Grid) -> int:
    """Runs in the full factorial, without expanding it."""
    return math.prod(f.size for f in grid.factors)


def expand(
    base: dict,
    grid: Grid,
    *,
    include_nominal: bool,
    max_runs: int,
    dispersions: Dispersions | None = None,
) -> Expansion:
    """Expand and validate every run of `grid` (times `dispersions`' samples) applied to the
    `base` scenario document.

    Without dispersions run i is grid cell i (the full factorial in factor order). With
    them, run i = s * C + c is sample s in grid cell c (C cells, 1 without a grid): an
    index-ordered prefix of k * C runs is k whole replicas of the grid, every cell with
    the same k draws (common random numbers).
    """
    try:
        base_model = Scenario.model_validate(base)
    except ValidationError as error:
        raise GridError(
            [{"loc": ["body", "scenario", *e["loc"]], "msg": e["msg"]} for e in error.errors()]
        ) from None
    base_doc = base_model.model_dump(mode="json")
    cells_total = count_runs(grid)
    total = cells_total * (dispersions.samples if dispersions is not None else 1)
    if total > max_runs:
        what = (
            f"the grid has {cells_total} runs"
            if dispersions is None
            else (f"{cells_total} grid cells x {dispersions.samples} samples make {total} runs")
        )
        loc = ["body", "grid", "factors"] if dispersions is None else ["body", "dispersions", "samples"]
        raise GridError([{"loc": loc, "msg": f"{what}; the limit is {max_runs}"}], status=413)
    sets = _factor_sets(grid)
    for i, levels in enumerate(sets):
        for j, assignments in enumerate(levels):
            for path, parts, _ in assignments:
                why = _check_path(base_doc, parts)
                if why is not None:
                    loc = (
                        ["body", "grid", "factors", i, "path"]
                        if not grid.factors[i].is_levels
                        else _level_loc(grid, i, j, path)
                    )
                    raise GridError([{"loc": loc, "msg": f"{_level_name(grid, i, j)}: {why}"}])

    factor_meta = []
    for factor in grid.factors:
        if factor.is_levels:
            factor_meta.append(
                {
                    "name": factor.name,
                    "kind": "levels",
                    "levels": [lv.label for lv in factor.levels],
                    "unit": None,
                }
            )
        else:
            unit = field_unit(factor.path, base_model.units)  # None: a label, or dimensionless
            factor_meta.append(
                {"name": factor.name, "kind": "values", "levels": list(factor.values), "unit": unit}
            )
    names = [f["name"] for f in factor_meta]

    runs: list[ExpandedRun] = []
    models: list[Scenario] = []
    for index, combo in enumerate(itertools.product(*(range(len(levels)) for levels in sets))):
        doc = base_doc
        for i, j in enumerate(combo):
            for path, parts, value in sets[i][j]:
                try:
                    doc = paths.set_copy(doc, parts, value)
                except (KeyError, IndexError, TypeError):
                    msg = f"{_level_name(grid, i, j)}: path {path!r} does not exist after the earlier factors"
                    raise GridError([{"loc": _level_loc(grid, i, j, path), "msg": msg}]) from None
        try:
            model = Scenario.model_validate(doc)
        except ValidationError as error:
            raise _blame(grid, sets, combo, error) from None
        models.append(model)
        runs.append(
            ExpandedRun(
                index=index,
                scenario=model.model_dump(mode="json"),  # what runs: as validated (a DCM polished)
                factors={names[i]: factor_meta[i]["levels"][j] for i, j in enumerate(combo)},
                levels=list(combo),
            )
        )
    if dispersions is not None:
        factor_paths = {
            grid.factors[i].name: sorted({path for level in levels for path, _, _ in level})
            for i, levels in enumerate(sets)
        }
        cells = runs
        runs, models = dispersed_runs(
            cells, dispersions, describe=lambda c: _cell_name(grid, cells[c]), factor_paths=factor_paths
        )
    nominal = _nominal_runs(runs, models, names) if include_nominal else []
    return Expansion(factors=factor_meta, runs=runs, nominal=nominal)


def _cell_name(grid: Grid, run: ExpandedRun) -> str:
    return ", ".join(_level_name(grid, i, j) for i, j in enumerate(run.levels)) or "the base scenario"


def _nominal_runs(runs: list[ExpandedRun], models: list[Scenario], names: list[str]) -> list[ExpandedRun]:
    """One no-slosh baseline per distinct nominal scenario (deduplicated by canonical JSON).

    Its `factors` are those on which every run that maps to it agrees (for the Apollo
    grid: sequence and fill, since the bus mass includes the particle mass), and so is
    its `sample` (the drawn values it shares with all its runs, e.g. an initial rate).
    """
    by_key: dict[str, ExpandedRun] = {}
    for run, model in zip(runs, models, strict=True):
        doc = nominal_scenario(model).model_dump(mode="json")
        key = _canonical(doc)
        found = by_key.get(key)
        if found is None:
            by_key[key] = ExpandedRun(
                index=len(by_key),
                scenario=doc,
                factors=dict(run.factors),
                levels=list(run.levels),
                nominal=True,
                sample=None if run.sample is None else dict(run.sample),
            )
        else:
            for name in list(found.factors):
                if found.factors[name] != run.factors[name]:
                    del found.factors[name]
            for name in list(found.sample or {}):
                if found.sample[name] != run.sample[name]:
                    del found.sample[name]
    out = list(by_key.values())
    for run in out:
        run.levels = [lv if names[i] in run.factors else -1 for i, lv in enumerate(run.levels)]
    return out
