"""api.md's list of invalid inputs: each is rejected with an error naming its field."""

from __future__ import annotations

import copy
import json

import pytest
from pydantic import ValidationError

from slosh.presets import get_preset
from slosh.scenario import Scenario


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
    "a second tank": (lambda d: edit("tanks", d["tanks"] * 2)(d), ("tanks",)),
    "unknown field": (edit("spacecraft.colour", "white"), ("spacecraft", "colour")),
    "unknown unit system": (edit("units", "imperial"), ("units",)),
    "vector of 2": (edit("spacecraft.position", [1.0, 2.0]), ("spacecraft", "position")),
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
