"""api.md's list of invalid inputs: each is rejected with an error naming its field."""

from __future__ import annotations

import copy
import json
import math

import pytest
from pydantic import ValidationError

from slosh.presets import get_preset
from slosh.scenario import DEFAULT_MAX_STEPS, DEFAULT_RTOL, MAX_RTOL, MIN_RTOL, Scenario
from slosh.scenario.schema import MAX_OUTPUT_SAMPLES, MAX_START_GRAVITY
from slosh.scenario.units import to_si_factor


def base() -> dict:
    return copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])


def edit(path: str, value):
    def change(data: dict) -> dict:
        node = data
        keys = [int(x) if x.isdigit() else x for x in path.split(".")]
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
        return data

    return change


INVALID = {
    "non-positive bus mass": (edit("spacecraft.mass", 0.0), ("spacecraft", "mass")),
    "negative particle mass": (edit("tanks.0.particle.mass", -1.0), ("tanks", 0, "particle", "mass")),
    "non-symmetric inertia": (
        edit("spacecraft.inertia", [[1e5, 10.0, 0], [0, 2e5, 0], [0, 0, 2e5]]),
        ("spacecraft", "inertia"),
    ),
    "inertia not positive definite": (
        edit("spacecraft.inertia", [[1e5, 0, 0], [0, -2e5, 0], [0, 0, 2e5]]),
        ("spacecraft", "inertia"),
    ),
    "inertia violating the triangle inequality": (
        edit("spacecraft.inertia", [[1e5, 0, 0], [0, 1e5, 0], [0, 0, 3e5]]),
        ("spacecraft", "inertia"),
    ),
    "attitude not a rotation": (
        edit("spacecraft.attitude", [[1, 0, 0], [0, 1, 0], [0, 0.1, 1]]),
        ("spacecraft", "attitude"),
    ),
    "attitude a reflection": (
        edit("spacecraft.attitude", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
        ("spacecraft", "attitude"),
    ),
    "tank orientation not a rotation": (
        edit("tanks.0.orientation", [[2, 0, 0], [0, 1, 0], [0, 0, 1]]),
        ("tanks", 0, "orientation"),
    ),
    "particle outside its ellipsoid": (
        edit("tanks.0.particle.position_normalized", [0.0, 0.8, 0.7]),
        ("tanks", 0, "particle", "position_normalized"),
    ),
    "particle outside (absolute position)": (
        lambda d: edit("tanks.0.particle", {"mass": 100.0, "position": [4.0, 0.0, 0.0]})(d),
        ("tanks", 0, "particle", "position"),
    ),
    "both position forms": (
        edit("tanks.0.particle.position", [0.0, 0.0, 0.0]),
        ("tanks", 0, "particle", "position"),
    ),
    "non-positive semi-axis": (edit("tanks.0.semi_axes", [3.72, 0.0]), ("tanks", 0, "semi_axes", 1)),
    "non-positive duration": (edit("duration", -5.0), ("duration",)),
    "schedule naming an unknown thruster": (edit("schedule.1.thruster", "yaw"), ("schedule", 1, "thruster")),
    "off before on": (edit("schedule.1.off", 1.0), ("schedule", 1, "off")),
    "restitution above 1": (edit("tanks.0.restitution", 1.5), ("tanks", 0, "restitution")),
    "restitution below 0": (edit("tanks.0.restitution", -0.1), ("tanks", 0, "restitution")),
    "negative friction": (edit("tanks.0.friction_coefficient", -1.0), ("tanks", 0, "friction_coefficient")),
    "negative adhesion": (edit("tanks.0.adhesion_force", -1.0), ("tanks", 0, "adhesion_force")),
    "infinite velocity": (
        edit("spacecraft.velocity", [float("inf"), 0.0, 0.0]),
        ("spacecraft", "velocity", 0),
    ),
    "NaN mu": (edit("gravity.mu", float("nan")), ("gravity", "mu")),
    "more tanks than the cap": (lambda d: edit("tanks", d["tanks"] * 9)(d), ("tanks",)),
    "unknown field": (edit("spacecraft.colour", "white"), ("spacecraft", "colour")),
    "unknown unit system": (edit("units", "imperial"), ("units",)),
    "vector of 2": (edit("spacecraft.position", [1.0, 2.0]), ("spacecraft", "position")),
    "bus at the centre of attraction": (
        edit("spacecraft.position", [0.0, 0.0, 0.0]),
        ("spacecraft", "position"),
    ),
    "bus so near the centre that mu/|r|^3 overflows": (
        edit("spacecraft.position", [1e-100, 0.0, 0.0]),
        ("spacecraft", "position"),
    ),
    "bus at a denormal radius (r.r underflows to 0)": (
        edit("spacecraft.position", [5e-324, -5e-324, 0.0]),
        ("spacecraft", "position"),
    ),
    "rtol looser than MAX_RTOL": (edit("solver", {"rtol": 1e-6}), ("solver", "rtol")),
    "rtol just above MAX_RTOL": (edit("solver", {"rtol": math.nextafter(MAX_RTOL, 1.0)}), ("solver", "rtol")),
    "rtol the old upper bound": (edit("solver", {"rtol": 1e-4}), ("solver", "rtol")),
    "rtol below MIN_RTOL": (edit("solver", {"rtol": 1e-14}), ("solver", "rtol")),
}


@pytest.mark.parametrize("name", list(INVALID))
def test_invalid_input_names_its_field(name):
    change, loc = INVALID[name]
    data = change(base())
    with pytest.raises(ValidationError) as error:
        Scenario.model_validate(data)
    locations = [tuple(e["loc"]) for e in error.value.errors()]
    assert loc in locations, locations


def test_non_finite_numbers_from_json_are_rejected():
    text = json.dumps(base()).replace('"duration": 600.0', '"duration": NaN')
    with pytest.raises(ValidationError) as error:
        Scenario.model_validate_json(text)
    assert ("duration",) in [tuple(e["loc"]) for e in error.value.errors()]


def test_the_preset_is_valid_and_its_dcm_is_reorthonormalized():
    import numpy as np

    scenario = Scenario.model_validate(base())
    C = np.asarray(scenario.spacecraft.attitude)
    assert np.max(np.abs(C.T @ C - np.eye(3))) < 1e-15
    assert np.max(np.abs(C - np.asarray(base()["spacecraft"]["attitude"]))) < 1e-8


def test_a_particle_on_the_surface_is_accepted():
    data = edit("tanks.0.particle.position_normalized", [0.0, 0.6, 0.8])(base())
    assert abs(Scenario.model_validate(data).tanks[0].surface_value()) < 1e-12


def _errors(data: dict) -> list[dict]:
    with pytest.raises(ValidationError) as error:
        Scenario.model_validate(data)
    return error.value.errors()


def test_gravity_at_the_origin_says_why():
    (error,) = _errors(edit("spacecraft.position", [0.0, 0.0, 0.0])(base()))
    assert error["loc"] == ("spacecraft", "position")
    assert "point-mass gravity is singular at the centre of attraction" in error["msg"]


def test_the_origin_is_fine_without_gravity():
    data = edit("spacecraft.position", [0.0, 0.0, 0.0])(base())
    data["gravity"]["mu"] = 0.0
    assert Scenario.model_validate(data).spacecraft.position == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("units", ["english", "si"])
def test_gravity_is_checked_on_the_values_the_engine_integrates(units):
    """Near its edge (gravity at the start, mu / |r|^2, at MAX_START_GRAVITY; far from an
    overflow), a scenario is refused, or it and its SI copy are both valid (to_si
    re-validates; the engine must never be the first to meet an infinite force)."""
    refused = accepted = 0
    start = base()
    start["units"] = units
    mu_si = start["gravity"]["mu"] * to_si_factor("gravitational_parameter", units)
    edge = math.sqrt(mu_si / MAX_START_GRAVITY) / to_si_factor("length", units)
    for factor in (0.5, 0.9, 0.999999, 1.000001, 1.1, 2.0):
        data = edit("spacecraft.position", [edge * factor, 0.0, 0.0])(copy.deepcopy(start))
        try:
            scenario = Scenario.model_validate(data)
        except ValidationError as error:
            assert ("spacecraft", "position") in [tuple(e["loc"]) for e in error.errors()]
            refused += 1
            continue
        scenario.to_si()
        accepted += 1
    assert refused and accepted  # the range straddles the edge


def test_rtol_above_the_bound_says_why():
    (error,) = _errors(edit("solver", {"rtol": 1e-7})(base()))
    assert error["loc"] == ("solver", "rtol")
    assert "rtol must be <= 1e-08" in error["msg"]
    assert "looser tolerances cannot keep the particle within 1e-6 of its wall" in error["msg"]


@pytest.mark.parametrize("rtol", [MIN_RTOL, 1e-10, MAX_RTOL, None])
def test_rtol_within_the_bounds_is_accepted(rtol):
    assert Scenario.model_validate(edit("solver", {"rtol": rtol})(base())).solver.rtol == rtol


def test_the_bounds_are_what_the_brief_and_the_docs_say():
    assert (MIN_RTOL, MAX_RTOL) == (1e-13, 1e-8)
    assert all(MIN_RTOL <= rtol <= MAX_RTOL for rtol in DEFAULT_RTOL.values())


def test_the_json_schema_carries_the_rtol_bounds():
    """OpenAPI (and schemathesis) see the same range the validator enforces."""
    rtol = Scenario.model_json_schema()["$defs"]["Solver"]["properties"]["rtol"]
    (number,) = [branch for branch in rtol["anyOf"] if branch.get("type") == "number"]
    assert (number["minimum"], number["maximum"]) == (MIN_RTOL, MAX_RTOL)


def test_a_run_that_cannot_fit_its_step_budget_is_refused_with_the_count():
    data = base()
    data["duration"] = 1.0e9  # 1e10 steps at the default max_step of 0.1 s
    data["output"] = {"interval": 1.0e6}
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    [error] = info.value.errors()
    assert error["loc"] == ("solver", "max_steps")
    assert "1e+10 steps" in error["msg"] and "100000000" in error["msg"]
    data["solver"] = {"max_step": 10.0}  # 1e8 steps: exactly the default budget
    assert Scenario.model_validate(data).solver.max_steps == DEFAULT_MAX_STEPS
    data["solver"] = {"max_step": 10.0, "max_steps": 99_999_999}
    with pytest.raises(ValidationError, match="max_steps"):
        Scenario.model_validate(data)


@pytest.mark.parametrize("interval", [6.0e-4, 5e-324])
def test_more_output_samples_than_a_run_may_hold_are_refused(interval):
    """600 s / interval + 1 samples above MAX_OUTPUT_SAMPLES (an overflow to inf included)."""
    data = base()
    data["output"] = {"interval": interval}
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    [error] = info.value.errors()
    assert error["loc"] == ("output", "interval") and str(MAX_OUTPUT_SAMPLES) in error["msg"]
    data["output"] = {"interval": 600.0 / (MAX_OUTPUT_SAMPLES - 1)}  # exactly the cap
    assert Scenario.model_validate(data)
