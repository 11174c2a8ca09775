"""The fast engine against the reference, on short scenarios over the Apollo grid and beyond.

The fast engine reproduces scipy's DOP853 step for step (same tables, error norm,
step-size controller, initial step, dense output, Brent root finding), so the two take
the same steps and differ only by round-off in the order of floating-point sums (numpy
dot products versus compiled loops). Every summary value must agree to 1e-6 relative,
the sequence of events exactly, and the event times to 1e-9 s (model.md).

Absolute floors, for values that are round-off by construction and so have no
relative precision to compare:
- max_constraint_violation: |C| = |s^T W s - 1| after projection and Baumgarte
  stabilization is ~1e-9 and formed by cancellation; two trajectories equal to ~1e-13
  differ in it by ~1e-14. Floor 1e-12 (the model asks for |C| < 1e-6).
- energy_dissipated_projection: the energy the projection onto the wall removes after a
  plastic impact, ~1e-16 of the energies involved (1e-22 .. 1e-15 in these runs).
  Floor 1e-9 in the scenario's energy unit (dissipated energies here are 1 .. 1e4).

Both engines drive the same stepper in the same way (the reference calls SciPy's DOP853
one step at a time), so the step and right-hand-side counts are equal exactly.
"""

from __future__ import annotations

import copy

import pytest

from slosh.engine import nominal_scenario, simulate, warm_up
from slosh.presets import get_preset
from slosh.scenario import Scenario

from . import cases

REL = 1e-6
TIME_TOLERANCE = 1e-9  # s
# max_normal_speed is the drift's own size (1e-9 m/s at rtol 1e-10): the engines agree on it to 1e-10 m/s
ABSOLUTE_FLOORS = {
    "max_constraint_violation": 1e-12,
    "energy_dissipated_projection": 1e-9,
    "max_normal_speed": 1e-10,
}
NOT_COMPARED = {"wall_time", "engine"}

PRESET = get_preset("apollo-sm-jettison")
FACTORS = {factor["name"]: factor for factor in PRESET["grid"]["factors"]}


def _set(data: dict, path: str, value) -> None:
    node = data
    keys = path.split(".")
    for key in keys[:-1]:
        node = node[int(key)] if key.isdigit() else node[key]
    node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = copy.deepcopy(value)


def grid_point(sequence: str, fill: str, position: str, c_f: float, duration: float, **extra) -> dict:
    """The Apollo base scenario at one point of the preset's own grid, shortened."""
    data = copy.deepcopy(PRESET["scenario"])
    for name, label in (("sequence", sequence), ("fill", fill), ("position", position)):
        level = next(level for level in FACTORS[name]["levels"] if level["label"] == label)
        for path, value in level["set"].items():
            _set(data, path, value)
    assert c_f in FACTORS["C_f"]["values"]
    _set(data, FACTORS["C_f"]["path"], c_f)
    data["duration"] = duration
    for path, value in extra.items():
        _set(data, path.replace("__", "."), value)
    return data


def _stop_case() -> dict:
    """The base case with an altitude stop: the SM descends at ~600 ft/s, so it trips at ~30 s."""
    data = grid_point("original", "3", "aft", 300.0, 60.0)
    r = sum(v * v for v in data["spacecraft"]["position"]) ** 0.5
    data["stop"] = {"radius_below": r - 30.0 * 617.0}
    return data


def pushed(data: dict, force: float = 50.0) -> dict:
    """A free-flight case with a weak constant body-axis thrust through b.

    Without any force on the bus, it moves on a straight line through the CM between
    its first two impacts, where d(sdot)/dt is zero analytically: its sign is round-off
    and the speed_peak/speed_trough observers fire on noise (differently in any two
    runs that differ by round-off). A small thrust along the tumbling body x axis bends
    that path, so every observer is well defined; the particle still flies free, hits
    the wall and slides.
    """
    data = copy.deepcopy(data)
    data["thrusters"] = [{"name": "push", "force": [force, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]}]
    data["schedule"] = [{"thruster": "push", "on": 0.0, "off": data["duration"]}]
    return data


def _nominal(data: dict) -> dict:
    return nominal_scenario(Scenario.model_validate(data)).model_dump()


SCENARIOS = {
    # Apollo grid: both sequences, the three fills, positions all over the tank, C_f values.
    "orig-f3-aft-cf300": grid_point("original", "3", "aft", 300.0, 40.0),
    "orig-f1-aft-cf100": grid_point("original", "1", "aft", 100.0, 30.0),
    "orig-f2-midcenter-cf200": grid_point("original", "2", "mid:center", 200.0, 40.0),
    "orig-f3-mid0.5@45-cf600": grid_point("original", "3", "mid:0.5@45", 600.0, 30.0),
    "orig-f1-half0.9@90-cf400": grid_point("original", "1", "half:0.9@90", 400.0, 50.0),
    "orig-f2-half0.5@180-cf500": grid_point("original", "2", "half:0.5@180", 500.0, 25.0),
    "orig-f3-mid0.9@270-cf100": grid_point("original", "3", "mid:0.9@270", 100.0, 30.0),
    "rev-f3-aft-cf300": grid_point("revised", "3", "aft", 300.0, 40.0),
    "rev-f1-mid0.5@0-cf200": grid_point("revised", "1", "mid:0.5@0", 200.0, 45.0),
    "rev-f2-halfcenter-cf600": grid_point("revised", "2", "half:center", 600.0, 30.0),
    "rev-f3-half0.9@315-cf100": grid_point("revised", "3", "half:0.9@315", 100.0, 35.0),
    "rev-f1-mid0.9@135-cf500": grid_point("revised", "1", "mid:0.9@135", 500.0, 60.0),
    "rev-f2-aft-cf400": grid_point("revised", "2", "aft", 400.0, 20.0),
    # Apollo variants: bouncing walls, adhesion, a stop condition, the no-slosh baseline.
    "orig-f3-aft-bounce0.5": grid_point("original", "3", "aft", 300.0, 3.85, tanks__0__restitution=0.5),
    "orig-f2-mid0.5@90-adhesion": grid_point(
        "original", "2", "mid:0.5@90", 200.0, 40.0, tanks__0__adhesion_force=50.0
    ),
    "orig-f3-aft-stop": _stop_case(),
    "orig-nominal": _nominal(grid_point("original", "3", "aft", 300.0, 60.0)),
    # Free flight, impacts and sliding without gravity or thrust.
    "isolated": pushed(cases.isolated(duration=60.0)),
    "isolated-friction": pushed(cases.isolated(duration=40.0, friction=150.0)),
    "isolated-elastic": pushed(cases.isolated(duration=20.0, restitution=1.0)),
    "isolated-bounce-friction": pushed(cases.isolated(duration=3.5, friction=50.0, restitution=0.5)),
    "isolated-bounce0.8": pushed(cases.isolated(duration=15.0, restitution=0.8)),
    # Sliding under thrust, and release from the wall.
    "thrust-from-rest": cases.thrust_from_rest(),
    "loop-the-loop": cases.loop_the_loop(),
    "loop-the-loop-fast": cases.loop_the_loop(4.0),
}


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warm_up()


def _close(name: str, a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):  # the per-tank entries, field by field
        pairs = zip(a, b, strict=True) if len(a) == len(b) else []
        return len(a) == len(b) and all(
            x.keys() == y.keys() and all(_close(key, x[key], y[key]) for key in y) for x, y in pairs
        )
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, (str, dict)):
        return a == b
    floor = ABSOLUTE_FLOORS.get(name, 0.0)
    return abs(a - b) <= REL * max(abs(a), abs(b)) + floor


def test_there_are_at_least_twenty_short_scenarios():
    assert len(SCENARIOS) >= 20
    assert all(data["duration"] <= 60.0 for data in SCENARIOS.values())


@pytest.mark.parametrize("rtol", [1e-10, 1e-8], ids=["rtol1e-10", "rtol1e-8"])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_fast_and_reference_agree(name, rtol):
    """At the reference's default tolerance and at the fast engine's, both set explicitly."""
    data = copy.deepcopy(SCENARIOS[name])
    data["solver"] = {"rtol": rtol}
    scenario = Scenario.model_validate(data)
    fast = simulate(scenario, history=True, engine="fast")
    ref = simulate(scenario, history=True, engine="reference")
    assert fast.summary.keys() == ref.summary.keys()
    for field, value in ref.summary.items():
        if field in NOT_COMPARED:
            continue
        assert _close(field, fast.summary[field], value), (field, fast.summary[field], value)
    assert fast.summary["steps"] == ref.summary["steps"]
    assert fast.summary["rhs_evaluations"] == ref.summary["rhs_evaluations"]

    fast_events, ref_events = fast.history.events, ref.history.events
    assert [e["kind"] for e in fast_events] == [e["kind"] for e in ref_events]
    for a, b in zip(fast_events, ref_events, strict=True):
        assert abs(a["t"] - b["t"]) <= TIME_TOLERANCE, (a, b)
        for key in ("impulse", "normal_speed", "energy_loss"):
            if key in b:
                assert _close(key, a[key], b[key]), (key, a, b)
        if "bounce" in b:
            assert a["bounce"] == b["bounce"]
