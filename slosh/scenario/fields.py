"""The quantity kind of a scenario field named by a dotted path, read from the schema itself.

Every numeric field of the scenario ends its description with the unit clause of one kind
of the units table (`units.with_unit`; tests/scenario/test_documented_units.py holds each
to the factor `Scenario.to_si` converts it by). A grid factor or a dispersed variable names
its field by a dotted path (`tanks.0.particle.mass`, `spacecraft.position.2`), and what
reports it (export columns, plot axes) needs that field's unit: this walks the models along
the path and reads the kind from the description, so there is no second table to keep.
"""

from __future__ import annotations

import types
import typing
from functools import cache

from pydantic import BaseModel

from .schema import Scenario
from .units import DESCRIBED_KINDS, UnitSystem, unit_name, with_unit


def _model_in(annotation) -> type[BaseModel] | None:
    """The pydantic model an annotation holds (itself, or inside a list, Optional or Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        if arg is not types.NoneType and (found := _model_in(arg)) is not None:
            return found
    return None


def _is_list(annotation) -> bool:
    if typing.get_origin(annotation) is list:
        return True
    return any(_is_list(a) for a in typing.get_args(annotation) if a is not types.NoneType)


def _kind_of(description: str | None) -> str | None:
    found = [k for k in DESCRIBED_KINDS if description and description.endswith(with_unit(k))]
    return found[0] if len(found) == 1 else None


@cache
def field_kind(path: str) -> str | None:
    """The quantity kind (units table) of the scenario field at a dotted path, or None when the
    path names no documented number (a label, a list of models, an unknown key).

    List indices step through lists of models (`tanks.0`); after a numeric field, component
    indices (`spacecraft.position.2`, `spacecraft.inertia.0.1`) keep its kind.
    """
    model: type[BaseModel] = Scenario
    parts = path.split(".")
    i = 0
    while i < len(parts):
        info = model.model_fields.get(parts[i])
        if info is None:
            return None
        sub = _model_in(info.annotation)
        i += 1
        if sub is None:  # a leaf: what is left must be component indices
            rest = parts[i:]
            if not all(p.lstrip("-").isdigit() for p in rest):
                return None
            return _kind_of(info.description)
        if _is_list(info.annotation):
            if i >= len(parts) or not parts[i].lstrip("-").isdigit():
                return None  # the whole list of models: no one unit
            i += 1
        model = sub
    return None


def field_unit(path: str, system: UnitSystem) -> str | None:
    """The unit of the scenario field at `path` in `system` ("lbm", "m/s"), or None if it has none."""
    kind = field_kind(path)
    if kind is None or kind == "dimensionless":
        return None
    if kind == "count":
        return None
    if kind == "angle_degrees":
        return "deg"
    return unit_name(kind, system)
