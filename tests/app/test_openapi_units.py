"""The OpenAPI document says every number's unit, and its bounds are the ones validation enforces.

Units: every numeric property of the component schemas (the scenario, the sweep request and
its dispersions, every response model) has a description ending "Unit: <phrase>.", the
phrase naming a unit of the one units table (slosh.scenario.units), or "dimensionless" or
"count". Bounds: at a handful of constraints, a value just outside the schema's bound is
refused by the schema and by the API (a 422 naming the field), and a value just inside is
allowed by both (the sweep is accepted), so that what the schema promises is what
validation does.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

import jsonschema_rs
import pytest

from slosh.app import create_app
from slosh.presets import get_preset, preset_names
from slosh.scenario.units import COUNT, DIMENSIONLESS, QUANTITY_KINDS, UNIT_WORDS, unit_name
from slosh.settings import Settings
from tests.service_helpers import InProcess

# slosh.app.problems' error documents (an HTTP status, a loc's indices): not request or
# response data of the service, and not described from the units table.
EXEMPT = {"Problem", "ProblemError"}
UNIT_CLAUSE = re.compile(r"Unit: (?P<phrase>.+)\.\s*$", re.S)


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    db = tmp_path_factory.mktemp("openapi-units") / "slosh.db"
    return InProcess(create_app(Settings(db=str(db), workers=0)), db)


@pytest.fixture(scope="module")
def doc(api) -> dict:
    r = api.get("/openapi.json")
    assert r.status_code == 200
    return r.json()


def _properties(doc: dict):
    for name, schema in doc["components"]["schemas"].items():
        if name in EXEMPT:
            continue
        for prop, sub in (schema.get("properties") or {}).items():
            yield f"{name}.{prop}", sub


def holds_a_number(schema: Any) -> bool:
    """The property can be (or hold, in arrays and maps) a JSON number; references not followed."""
    if not isinstance(schema, dict):
        return False
    if schema.get("type") in ("number", "integer"):
        return True
    branches = [b for key in ("anyOf", "oneOf", "allOf") for b in schema.get(key, [])]
    nested = [schema.get("items"), schema.get("additionalProperties"), *schema.get("prefixItems", [])]
    return any(holds_a_number(s) for s in branches + nested)


def unit_words(description: str | None) -> set[str]:
    """The units table's words in the description's unit clause (none without one)."""
    match = UNIT_CLAUSE.search(description or "")
    if match is None:
        return set()
    tokens = {t.strip(",;:()`'\"") for t in match["phrase"].split()}
    return tokens & UNIT_WORDS


def test_the_vocabulary_is_the_units_table():
    names = {unit_name(kind, system) for kind in QUANTITY_KINDS for system in ("english", "si")}
    assert (names - {"1"}) | {DIMENSIONLESS, COUNT} <= UNIT_WORDS
    assert "1" not in UNIT_WORDS  # the table's name for no unit is said "dimensionless"


def test_the_walk_sees_the_request_and_response_numbers(doc):
    numeric = {name for name, sub in _properties(doc) if holds_a_number(sub)}
    expected = {
        "Spacecraft.mass",
        "Spacecraft.attitude",
        "Tank.semi_axes",
        "Solver.rtol",
        "Dispersions.samples",
        "Rotation.std_deg",
        "HistorySpec.interval",
        "RunCounts.total",
        "Stat.min",
        "TallyOut.fraction",
        "HistoryOut.t",
        "Health.queue",
    }
    assert expected <= numeric, expected - numeric
    assert len(numeric) > 100, len(numeric)


def test_every_numeric_property_says_its_unit(doc):
    missing = {
        name: sub.get("description")
        for name, sub in _properties(doc)
        if holds_a_number(sub) and not unit_words(sub.get("description"))
    }
    assert not missing, missing


def test_every_property_is_described(doc):
    missing = [name for name, sub in _properties(doc) if not (sub.get("description") or "").strip()]
    assert not missing, missing


# ----- schema bounds and validation agree ---------------------------------------------------


def _base() -> dict:
    """An inline Apollo sweep of one run, nothing stored but summaries."""
    return {
        "scenario": copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"]),
        "include_nominal": False,
        "history": "summary",
    }


def _dispersed(body: dict) -> dict:
    body["dispersions"] = {
        "seed": 1,
        "samples": 2,
        "variables": [
            {
                "name": "C_f",
                "path": "tanks.0.friction_coefficient",
                "distribution": {"kind": "uniform", "low": 100.0, "high": 600.0},
            }
        ],
    }
    return body


def _set(body: dict, path: str, value: Any) -> dict:
    node = body
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    for key in keys[:-1]:
        node = node[key]
    node[keys[-1]] = value
    return body


@dataclass
class Bound:
    """One bound of the schema: where it is, and how a value at it goes into a request."""

    component: str
    pointer: tuple  # from the component to the number's schema (anyOf branches searched)
    keyword: str  # minimum, maximum, exclusiveMinimum, exclusiveMaximum
    path: str  # where the value goes in the body
    loc: tuple  # what the 422 names (after "body")
    wrap: Any = None  # value -> what is set at path (default: the value)
    body: Any = _base


# (The bus mass and the semi-axes have schema bounds > 0, but validation holds them to
# tighter ones in the scenario's own units, which one JSON-schema number cannot state:
# tests/scenario/test_accepted_ranges.py tests those edges.)
BOUNDS = {
    "restitution <= 1": Bound(
        "Tank",
        ("properties", "restitution"),
        "maximum",
        "scenario.tanks.0.restitution",
        ("scenario", "tanks", 0, "restitution"),
    ),
    "friction >= 0": Bound(
        "Tank",
        ("properties", "friction_coefficient"),
        "minimum",
        "scenario.tanks.0.friction_coefficient",
        ("scenario", "tanks", 0, "friction_coefficient"),
    ),
    "rtol <= MAX_RTOL": Bound(
        "Solver",
        ("properties", "rtol"),
        "maximum",
        "scenario.solver",
        ("scenario", "solver", "rtol"),
        wrap=lambda x: {"rtol": x},
    ),
    "rtol >= MIN_RTOL": Bound(
        "Solver",
        ("properties", "rtol"),
        "minimum",
        "scenario.solver",
        ("scenario", "solver", "rtol"),
        wrap=lambda x: {"rtol": x},
    ),
    "firing off > 0 (its on is 0)": Bound(
        "Firing",
        ("properties", "off"),
        "exclusiveMinimum",
        "scenario.schedule.0.off",
        ("scenario", "schedule", 0, "off"),
    ),
    "attitude entry < sqrt(1 + tolerance)": Bound(
        "Spacecraft",
        ("properties", "attitude", "items", "items"),
        "exclusiveMaximum",
        "scenario.spacecraft.attitude",
        ("scenario", "spacecraft", "attitude"),
        wrap=lambda x: [[1.0, 0.0, 0.0], [0.0, x, 0.0], [0.0, 0.0, 1.0]],
    ),
    "attitude entry > -sqrt(1 + tolerance)": Bound(
        "Spacecraft",
        ("properties", "attitude", "items", "items"),
        "exclusiveMinimum",
        "scenario.spacecraft.attitude",
        ("scenario", "spacecraft", "attitude"),
        wrap=lambda x: [[1.0, 0.0, 0.0], [0.0, x, 0.0], [0.0, 0.0, -1.0]],
    ),
    "position_normalized inside the unit ball": Bound(
        "Particle",
        ("properties", "position_normalized", "items"),
        "exclusiveMaximum",
        "scenario.tanks.0.particle.position_normalized",
        ("scenario", "tanks", 0, "particle", "position_normalized"),
        wrap=lambda x: [0.0, x, 0.0],
    ),
    "samples >= 1": Bound(
        "Dispersions",
        ("properties", "samples"),
        "minimum",
        "dispersions.samples",
        ("dispersions", "samples"),
        body=lambda: _dispersed(_base()),
    ),
    "rotation std_deg <= 30": Bound(
        "Rotation",
        ("properties", "std_deg"),
        "maximum",
        "dispersions.variables.0",
        ("dispersions", "variables", 0, "distribution", "rotation", "std_deg"),
        wrap=lambda x: {
            "name": "tilt",
            "path": "thrusters.0",
            "distribution": {"kind": "rotation", "std_deg": x},
        },
        body=lambda: _dispersed(_base()),
    ),
    "stop_when half width < 0.5": Bound(
        "StopWhen",
        ("properties", "interval_half_width"),
        "exclusiveMaximum",
        "stop_when",
        ("stop_when", "interval_half_width"),
        wrap=lambda x: {"interval_half_width": x},
        body=lambda: _dispersed(_base()),
    ),
    "verify fraction <= 1": Bound(
        "Verify",
        ("properties", "fraction"),
        "maximum",
        "verify",
        ("verify", "fraction"),
        wrap=lambda x: {"fraction": x, "seed": 7},
    ),
}


def _number_schema(doc: dict, bound: Bound) -> dict:
    """The schema at the bound's pointer, going into the anyOf branch (not null) that has the next step."""

    def branch(node: dict, has: str) -> dict:
        if has in node:
            return node
        (found,) = [c for c in node.get("anyOf", []) if has in c]
        return found

    node = doc["components"]["schemas"][bound.component]
    for key in bound.pointer:
        node = branch(node, key)[key]
    return branch(node, bound.keyword)


def just_inside_and_outside(schema: dict, keyword: str) -> tuple[float, float]:
    """The nearest value the bound allows, and the nearest it does not (floats, or integers)."""
    b = schema[keyword]
    if schema.get("type") == "integer":
        b = int(b)
        step = {
            "maximum": (0, 1),
            "exclusiveMaximum": (-1, 0),
            "minimum": (0, -1),
            "exclusiveMinimum": (1, 0),
        }
        inside, outside = step[keyword]
        return b + inside, b + outside
    up, down = math.nextafter(b, math.inf), math.nextafter(b, -math.inf)
    return {
        "maximum": (b, up),
        "exclusiveMaximum": (down, b),
        "minimum": (b, down),
        "exclusiveMinimum": (up, b),
    }[keyword]


def _schema_validator(doc: dict):
    root = {**doc, "$ref": "#/components/schemas/SweepRequest"}
    return jsonschema_rs.Draft202012Validator(root)


def _locs(r) -> list[tuple]:
    return [tuple(e["loc"]) for e in r.json().get("errors") or []]


def _accepted(api, body: dict) -> None:
    r = api.post("/v1/sweeps", json=body)
    assert r.status_code == 202, r.text


def _refused_naming(api, body: dict, loc: tuple) -> None:
    r = api.post("/v1/sweeps", json=body)
    assert r.status_code == 422, r.text
    named = ("body", *loc)
    assert any(got[: len(named)] == named for got in _locs(r)), (named, r.text)


def test_the_base_request_is_valid_for_schema_and_service(api, doc):
    for body in (_base(), _dispersed(_base())):
        assert _schema_validator(doc).is_valid(body)
        _accepted(api, body)


@pytest.mark.parametrize("name", list(BOUNDS))
def test_just_outside_a_bound_is_refused_and_just_inside_accepted(api, doc, name):
    bound = BOUNDS[name]
    inside, outside = just_inside_and_outside(_number_schema(doc, bound), bound.keyword)
    wrap = bound.wrap or (lambda x: x)
    schema = _schema_validator(doc)
    good, bad = (_set(bound.body(), bound.path, wrap(v)) for v in (inside, outside))
    assert schema.is_valid(good), (name, inside)
    assert not schema.is_valid(bad), (name, outside)
    _accepted(api, good)
    _refused_naming(api, bad, bound.loc)


def _preset(body: dict, name: str) -> dict:
    return {"preset": name, "history": "summary", "include_nominal": False}


def _both_positions(body: dict) -> dict:
    body["scenario"]["tanks"][0]["particle"]["position"] = [0.0, 0.0, 0.0]
    return body


def _rotation(mode: str | None) -> Any:
    def edit(body: dict) -> dict:
        variable = {
            "name": "tilt",
            "path": "thrusters.0",
            "distribution": {"kind": "rotation", "std_deg": 1.0},
        }
        if mode is not None:
            variable["mode"] = mode
        body["dispersions"]["variables"] = [variable]
        return body

    return edit


def _weights(weights: list[float], **mode: str) -> Any:
    def edit(body: dict) -> dict:
        body["dispersions"]["variables"] = [
            {
                "name": "restitution",
                "path": "tanks.0.restitution",
                "distribution": {"kind": "choice", "values": [0.0, 0.5], "weights": weights},
                **mode,
            }
        ]
        return body

    return edit


def _factor(**given: Any) -> Any:
    def edit(body: dict) -> dict:
        body["grid"] = {"factors": [{"name": "C_f", **given}]}
        return body

    return edit


# Rules that are not a number's bound: (what the schema allows, what it does not, the loc).
RULES = {
    "preset: one of the presets": (
        lambda b: _preset(b, preset_names()[0]),
        lambda b: _preset(b, preset_names()[0] + "-x"),
        ("preset",),
    ),
    "exactly one of scenario and preset": (
        lambda b: b,
        lambda b: {**b, "preset": preset_names()[0]},
        ("scenario",),
    ),
    "exactly one particle position": (
        lambda b: b,
        _both_positions,
        ("scenario", "tanks", 0, "particle", "position"),
    ),
    "a rotation takes no mode": (
        lambda b: _rotation(None)(_dispersed(b)),
        lambda b: _rotation("set")(_dispersed(b)),
        ("dispersions", "variables", 0),
    ),
    "a choice needs a positive weight": (
        lambda b: _weights([0.0, 1e-300])(_dispersed(b)),
        lambda b: _weights([0.0, 0.0])(_dispersed(b)),
        ("dispersions", "variables", 0, "distribution", "choice"),
    ),
    "a choice sets its value (mode 'set' or none)": (
        lambda b: _weights([1.0, 1.0], mode="set")(_dispersed(b)),
        lambda b: _weights([1.0, 1.0], mode="add")(_dispersed(b)),
        ("dispersions", "variables", 0),
    ),
    "a factor with a path needs values": (
        _factor(path="tanks.0.friction_coefficient", values=[100.0, 200.0]),
        _factor(path="tanks.0.friction_coefficient"),
        ("grid", "factors", 0, "values"),
    ),
    "verify without dispersions needs a seed": (
        lambda b: {**b, "verify": {"fraction": 1.0, "seed": 3}},
        lambda b: {**b, "verify": {"fraction": 1.0}},
        ("verify", "seed"),
    ),
    "stop_when needs dispersions": (
        lambda b: {**_dispersed(b), "stop_when": {"interval_half_width": 0.1}},
        lambda b: {**b, "stop_when": {"interval_half_width": 0.1}},
        ("stop_when",),
    ),
}


@pytest.mark.parametrize("name", list(RULES))
def test_schema_rules_are_validation_rules(api, doc, name):
    allowed, refused, loc = RULES[name]
    schema = _schema_validator(doc)
    good, bad = allowed(_base()), refused(_base())
    assert schema.is_valid(good), name
    assert not schema.is_valid(bad), name
    _accepted(api, good)
    _refused_naming(api, bad, loc)
