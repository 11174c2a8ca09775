"""Every number of the scenario says its unit, and the unit it says is the one the code uses.

The description of each numeric field ends "Unit: <phrase>." with the phrase of one quantity
kind of the units table (slosh.scenario.units); `Scenario.to_si` must convert that field by
exactly that kind's factor. A field documented as a length but converted as a mass (or not
converted at all) fails here.
"""

from __future__ import annotations

import copy
import types
import typing

import pytest
from pydantic import BaseModel

from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.scenario.units import DESCRIBED_KINDS, QUANTITY_KINDS, to_si_factor, unit_phrase, with_unit


def _args(annotation) -> tuple:
    return typing.get_args(annotation)


def _model_in(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in _args(annotation):
        if (found := _model_in(arg)) is not None:
            return found
    return None


def _is_list_of_models(annotation) -> bool:
    return typing.get_origin(annotation) is list and _model_in(annotation) is not None


def _holds_a_number(annotation) -> bool:
    if annotation in (int, float):
        return True
    if typing.get_origin(annotation) is typing.Literal:
        return False
    if typing.get_origin(annotation) is typing.Annotated:
        return _holds_a_number(_args(annotation)[0])
    return any(_holds_a_number(a) for a in _args(annotation) if a is not types.NoneType)


def numeric_fields(model: type[BaseModel], prefix: tuple = ()) -> list[tuple[tuple, str | None]]:
    """(path, description) of every numeric field of `model` and the models in it; '*' for a list index."""
    out = []
    for name, info in model.model_fields.items():
        sub = _model_in(info.annotation)
        if sub is not None:
            step = (name, "*") if _is_list_of_models(info.annotation) else (name,)
            out += numeric_fields(sub, prefix + step)
        elif _holds_a_number(info.annotation):
            out.append(((*prefix, name), info.description))
    return out


def kind_of(description: str | None) -> str | None:
    """The quantity kind whose unit clause the description ends with; None if none does."""
    found = [k for k in DESCRIBED_KINDS if description and description.endswith(with_unit(k))]
    return found[0] if len(found) == 1 else None


def values_at(doc, path: tuple) -> list[float]:
    """Every number at `path` (a '*' step goes through each list item), flattened."""
    if not path:
        stack, out = [doc], []
        while stack:
            item = stack.pop()
            if isinstance(item, list):
                stack.extend(reversed(item))
            elif isinstance(item, (int, float)) and not isinstance(item, bool):
                out.append(float(item))
        return out
    head, rest = path[0], path[1:]
    if head == "*":
        return [v for item in doc for v in values_at(item, rest)]
    value = doc.get(head)
    return [] if value is None else values_at(value, rest)


FIELDS = numeric_fields(Scenario)


def test_the_walk_finds_the_scenario_numbers():
    paths = {".".join(p) for p, _ in FIELDS}
    assert {"duration", "spacecraft.mass", "tanks.*.particle.position", "solver.max_steps"} <= paths
    assert len(paths) >= 25, sorted(paths)


@pytest.mark.parametrize("path, description", FIELDS, ids=[".".join(p) for p, _ in FIELDS])
def test_every_numeric_field_says_one_unit_of_the_table(path, description):
    assert kind_of(description) is not None, (path, description)


def _full_english() -> dict:
    """The Apollo base (English units) with every optional number present."""
    doc = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    doc["solver"] = {"rtol": 1e-9, "max_step": 0.05, "max_steps": 50_000_000}
    doc["stop"] = {"radius_below": 2.1e7}
    doc["spacecraft"]["angular_velocity"] = [0.01, -0.02, 0.03]
    doc["tanks"][0]["adhesion_force"] = 2.5
    doc["tanks"][0]["restitution"] = 0.3
    doc["tanks"][0]["particle"]["velocity"] = [0.1, 0.2, -0.1]
    return doc


@pytest.mark.parametrize("position", ["position", "position_normalized"])
def test_to_si_converts_each_field_by_the_kind_its_description_names(position):
    doc = _full_english()
    if position == "position":
        doc["tanks"][0]["particle"] = {"mass": 8600.0, "position": [-3.0, 0.5, 0.2], "velocity": [0.1, 0, 0]}
    english = Scenario.model_validate(doc)
    assert english.units == "english"
    given, si = english.model_dump(), english.to_si().model_dump()
    checked = set()
    for path, description in FIELDS:
        kind = kind_of(description)
        factor = to_si_factor(kind, "english") if kind in QUANTITY_KINDS else 1.0
        before, after = values_at(given, path), values_at(si, path)
        assert len(before) == len(after), path
        assert after == pytest.approx([v * factor for v in before], rel=1e-12, abs=0.0), (path, kind)
        if before:
            checked.add(path)
    # every documented number was present and compared (the particle's position in one form or the other)
    other = ("tanks", "*", "particle", "position_normalized" if position == "position" else "position")
    missing = {p for p, _ in FIELDS if p not in checked and p != other}
    assert not missing, missing


def test_english_and_si_units_differ_where_the_phrase_names_both():
    for kind in QUANTITY_KINDS:
        phrase = unit_phrase(kind)
        if to_si_factor(kind, "english") != 1.0:
            assert "(units 'english')" in phrase and "(units 'si')" in phrase, kind
