"""Scenarios drawn across the accepted ranges, extremes included, and a runner with a hard cap.

Shared by tests/engine/test_accepted_extremes.py (a few dozen draws in the suite) and
bench/accepted_extremes.py (hundreds, with a tally). A draw changes one to three numeric
fields of the Apollo scenario in SI units (cut to DURATION simulated seconds), each either
*inside* its accepted range (docs/model.md, "Accepted ranges": log-uniform up to the
bound, the bound itself included, in a random direction for a vector) or *anywhere*: a
value anywhere in the doubles (most of which validation refuses), the scenario's own value
scaled by up to ten decades either way, or an edge (0, the smallest normal, 1.8e308).
What validation accepts is run through an engine in a thread of its own, stopped by its
`Interrupt` after `cap` seconds; it must then end within `grace` seconds, either way.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass

from hypothesis import strategies as st
from pydantic import ValidationError

from slosh.engine import Interrupt, NumericalError, RunInterruptedError, StepLimitError, simulate
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.scenario import schema as bounds

DURATION = 20.0  # s simulated: the thrusters' first pulses and the roll, contacts included

# Dotted paths into the scenario, each a number or a list of numbers (every element drawn).
PATHS = (
    "spacecraft.mass",
    "spacecraft.inertia.0.0",
    "spacecraft.inertia.1.1",
    "spacecraft.inertia.2.2",
    "spacecraft.inertia.0.1",
    "spacecraft.angular_velocity",
    "spacecraft.velocity",
    "spacecraft.position",
    "gravity.mu",
    "tanks.0.particle.mass",
    "tanks.0.particle.velocity",
    "tanks.0.particle.position_normalized",
    "tanks.0.friction_coefficient",
    "tanks.0.restitution",
    "tanks.0.adhesion_force",
    "tanks.0.semi_axes",
    "tanks.0.center",
    "thrusters.0.force",
    "thrusters.0.torque",
    "thrusters.1.torque",
    "schedule.1.off",
    "duration",
)

EDGES = (0.0, 2.2250738585072014e-308, 1e-300, 1e-12, 1e12, 1e300, 1.7976931348623157e308)


def _scaled(base: float) -> st.SearchStrategy[float]:
    """base × ±10^k, k uniform in [-10, 10] (the base's own sign most of the time)."""
    sign = st.sampled_from((1.0, 1.0, 1.0, -1.0))
    magnitude = base if base != 0.0 else 1.0
    return st.builds(lambda s, k: s * magnitude * 10.0**k, sign, st.floats(-10.0, 10.0))


def _value(base: float) -> st.SearchStrategy[float]:
    anywhere = st.floats(allow_nan=False, allow_infinity=False)
    edge = st.builds(lambda e, s: s * e, st.sampled_from(EDGES), st.sampled_from((1.0, -1.0)))
    return st.one_of(_scaled(base), anywhere, edge)


def _get(scenario: dict, path: str):
    obj = scenario
    for name in path.split("."):
        obj = obj[int(name)] if isinstance(obj, list) else obj[name]
    return obj


def _set(scenario: dict, path: str, value) -> None:
    *parents, leaf = path.split(".")
    obj = scenario
    for name in parents:
        obj = obj[int(name)] if isinstance(obj, list) else obj[name]
    if isinstance(obj, list):
        obj[int(leaf)] = value
    else:
        obj[leaf] = value


def base_scenario() -> dict:
    english = Scenario.model_validate(copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"]))
    scenario = english.to_si().model_dump(mode="json", exclude_none=True)
    scenario["duration"] = DURATION
    return scenario


def _up_to(low: float, high: float) -> st.SearchStrategy[float]:
    """Log-uniform in [low, high], the two ends drawn often."""
    inside = st.builds(lambda x: low * (high / low) ** x, st.floats(0.0, 1.0))
    return st.one_of(st.sampled_from((low, high)), inside)


def _vector(magnitude: st.SearchStrategy[float]) -> st.SearchStrategy[list[float]]:
    """A vector of the drawn magnitude in a drawn direction."""
    unit = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: sum(x * x for x in v) > 1e-6
    )
    return st.builds(lambda m, v: [m * x / sum(y * y for y in v) ** 0.5 for x in v], magnitude, unit)


def _inside(scenario: dict) -> dict[str, st.SearchStrategy]:
    """Per path, values within (and at) the accepted ranges, for this scenario's masses and
    inertia (SI)."""
    m_b = scenario["spacecraft"]["mass"]
    m_p = scenario["tanks"][0]["particle"]["mass"]
    total = m_b + m_p
    smallest_moment = min(scenario["spacecraft"]["inertia"][i][i] for i in range(3)) * 0.9
    largest_moment = max(scenario["spacecraft"]["inertia"][i][i] for i in range(3))
    return {
        "tanks.0.particle.mass": st.builds(
            lambda r: r * m_b, _up_to(bounds.MIN_MASS_RATIO, bounds.MAX_MASS_RATIO)
        ),
        "tanks.0.friction_coefficient": st.builds(
            lambda rate: rate / (1.0 / m_p + 1.0 / m_b), _up_to(1e-6, bounds.MAX_FRICTION_RATE)
        ),
        "spacecraft.angular_velocity": _vector(_up_to(1e-9, bounds.MAX_ANGULAR_RATE)),
        "spacecraft.velocity": _vector(_up_to(1.0, bounds.MAX_BUS_SPEED)),
        "tanks.0.particle.velocity": _vector(_up_to(1e-9, bounds.MAX_PARTICLE_SPEED)),
        "tanks.0.semi_axes": st.lists(
            _up_to(bounds.MIN_SEMI_AXIS, bounds.MAX_SEMI_AXIS), min_size=2, max_size=2
        ),
        "tanks.0.center": _vector(_up_to(1e-6, bounds.MAX_TANK_DISTANCE)),
        "thrusters.0.force": _vector(
            st.builds(lambda a: a * total, _up_to(1e-9, bounds.MAX_THRUST_ACCELERATION))
        ),
        "thrusters.1.torque": _vector(
            st.builds(lambda a: a * smallest_moment, _up_to(1e-9, bounds.MAX_ANGULAR_ACCELERATION))
        ),
        # a slender bus: principal moments (L / c, L, L), conditioning c up to the bound
        "spacecraft.inertia": st.builds(
            lambda c: [
                [largest_moment / c, 0.0, 0.0],
                [0.0, largest_moment, 0.0],
                [0.0, 0.0, largest_moment],
            ],
            _up_to(1.0, bounds.MAX_INERTIA_CONDITIONING),
        ),
    }


@st.composite
def drawn_scenarios(draw) -> tuple[dict, dict]:
    """(scenario dict, {path: value drawn}) with one to three fields changed."""
    scenario = base_scenario()
    inside = _inside(scenario)
    paths = draw(st.lists(st.sampled_from(PATHS + tuple(inside)), min_size=1, max_size=3, unique=True))
    changes = {}
    for path in paths:
        if path in inside and draw(st.integers(0, 3)) > 0:  # inside the range, 3 times in 4
            value = draw(inside[path])
        else:
            base = _get(scenario, path)
            if isinstance(base, list):
                value = [draw(_value(float(b))) for b in base] if not isinstance(base[0], list) else base
            else:
                value = draw(_value(float(base)))
        if path == "spacecraft.inertia.0.1":  # keep the tensor symmetric
            _set(scenario, "spacecraft.inertia.1.0", value)
        _set(scenario, path, value)
        changes[path] = value
    return scenario, changes


@dataclass
class Ended:
    """How one accepted draw ended on one engine."""

    outcome: str  # finished, numerical, step_limit, capped (stopped by the cap), failed
    seconds: float
    detail: str = ""


# The ways an accepted run may end; anything else is a bug of the engine or of validation.
ENDINGS = ("finished", "numerical", "step_limit", "capped", "step_size")


def validate(scenario: dict) -> Scenario | None:
    try:
        return Scenario.model_validate(scenario)
    except ValidationError:
        return None


def run_capped(scenario: Scenario, engine: str, cap: float, grace: float, history: bool = True) -> Ended:
    """Run in a thread, history included as a worker computes it; request its interrupt
    after `cap` s; it must end `grace` s later."""
    interrupt = Interrupt()
    result: dict = {}

    def compute() -> None:
        started = time.perf_counter()
        try:
            simulate(scenario, history=history, engine=engine, interrupt=interrupt)
            result["ended"] = Ended("finished", 0.0)
        except NumericalError as error:
            result["ended"] = Ended("numerical", 0.0, str(error))
        except StepLimitError as error:
            result["ended"] = Ended("step_limit", 0.0, str(error))
        except RunInterruptedError as error:
            result["ended"] = Ended("capped", 0.0, str(error))
        except RuntimeError as error:
            kind = "step_size" if "step size" in str(error) else "failed"
            result["ended"] = Ended(kind, 0.0, f"{type(error).__name__}: {error}")
        except Exception as error:
            result["ended"] = Ended("failed", 0.0, f"{type(error).__name__}: {error}")
        result["ended"].seconds = time.perf_counter() - started

    thread = threading.Thread(target=compute, name=f"extreme-{engine}", daemon=True)
    thread.start()
    thread.join(cap)
    if thread.is_alive():
        interrupt.request("the test's cap")
        thread.join(grace)
    if thread.is_alive():
        return Ended("hung", cap + grace, f"still computing {grace} s after its interrupt")
    return result["ended"]
