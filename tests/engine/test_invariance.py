"""Unit-system invariance and bit-for-bit determinism."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from slosh.engine import simulate
from slosh.scenario import Scenario

from . import cases

# Independent of slosh.scenario.units: the definitions of the pound, foot and pound-force.
KG, M, N = 0.45359237, 0.3048, 0.45359237 * 9.80665


def english_to_si_by_hand(data: dict) -> dict:
    si = copy.deepcopy(data)
    si["units"] = "si"
    si["gravity"]["mu"] *= M**3
    craft = si["spacecraft"]
    craft["mass"] *= KG
    craft["inertia"] = [[v * KG * M**2 for v in row] for row in craft["inertia"]]
    craft["position"] = [v * M for v in craft["position"]]
    craft["velocity"] = [v * M for v in craft["velocity"]]
    for tank in si["tanks"]:
        tank["center"] = [v * M for v in tank["center"]]
        tank["semi_axes"] = [v * M for v in tank["semi_axes"]]
        tank["friction_coefficient"] *= KG
        tank["adhesion_force"] *= N
        tank["particle"]["mass"] *= KG
        tank["particle"]["velocity"] = [v * M for v in tank["particle"]["velocity"]]
    for thruster in si["thrusters"]:
        thruster["force"] = [v * N for v in thruster["force"]]
        thruster["torque"] = [v * N * M for v in thruster["torque"]]
    return si


# summary field -> factor from SI back to English
TO_ENGLISH = {
    "min_separation_speed": 1 / M,
    "closest_approach": 1 / M,
    "final_separation_distance": 1 / M,
    "final_separation_speed": 1 / M,
    "energy_dissipated_friction": 1 / (N * M),
    "energy_dissipated_impacts": 1 / (N * M),
    "max_held_tension": 1 / N,
}
NOT_COMPARED = {
    "wall_time",
    "units",
    "engine_version",
    "energy_dissipated_projection",
    "max_constraint_violation",
    "max_normal_speed",  # (like |C|, the drift's size: round-off decides its digits)
}


def test_si_and_english_give_the_same_summary(engine):
    english = cases.apollo(40.0)
    a = simulate(Scenario.model_validate(english), history=False, engine=engine).summary
    si = english_to_si_by_hand(english)
    b = simulate(Scenario.model_validate(si), history=False, engine=engine).summary
    assert a["contacts"] >= 2 and a["separations"] >= 2  # the run has events to compare
    assert a["units"]["closest_approach"] == "ft" and b["units"]["closest_approach"] == "m"
    _same_in_either_unit_system(a, b)
    assert len(a["tanks"]) == 1
    _same_in_either_unit_system(a["tanks"][0], b["tanks"][0])


def _same_in_either_unit_system(a: dict, b: dict) -> None:
    for name, value in a.items():
        if name in NOT_COMPARED or name == "tanks":
            continue
        other = b[name]
        if isinstance(value, float):
            assert other * TO_ENGLISH.get(name, 1.0) == pytest.approx(value, rel=1e-9, abs=1e-12), name
        else:
            assert other == value, name


def test_a_run_is_deterministic_bit_for_bit(engine):
    data = cases.apollo(30.0)
    first = simulate(Scenario.model_validate(data), engine=engine)
    second = simulate(Scenario.model_validate(copy.deepcopy(data)), engine=engine)
    for name in first.summary:
        if name != "wall_time":
            assert first.summary[name] == second.summary[name], name
    assert first.history.t.tobytes() == second.history.t.tobytes()
    for name, values in first.history.channels.items():
        assert values.tobytes() == second.history.channels[name].tobytes(), name
    assert first.history.events == second.history.events
    assert np.all(np.diff(first.history.t) >= 0.0)
