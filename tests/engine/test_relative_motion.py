"""The relative-motion summary against closed forms: a rigid bus pushed about in free space.

With gravity off and no particle, the bus moves under known piecewise-constant
accelerations relative to the coasting CM, so the separation distance and speed are
polynomials in time and retrograde onset, closest approach and the margin to
retrograde motion can be computed independently, with numpy's polynomial roots.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.optimize import minimize_scalar

from slosh.engine import nominal_scenario, simulate
from slosh.scenario import Scenario

from . import cases

TIME_TOLERANCE = 1e-9  # s
MASS, F, G, T1, T_END = 1000.0, 1000.0, 100.0, 10.0, 60.0  # a = 1 m/s^2 along x, b = 0.1 along y


def _rigid_bus(thrusters, schedule, omega=(0.0, 0.0, 0.0), duration=T_END) -> dict:
    return {
        "units": "si",
        "duration": duration,
        "gravity": {"mu": 0.0},
        "spacecraft": {
            "mass": MASS,
            "inertia": [[400.0, 0.0, 0.0], [0.0, 500.0, 0.0], [0.0, 0.0, 600.0]],
            "position": [7.0e6, 0.0, 0.0],
            "velocity": [0.0, 7.5e3, 0.0],
            "attitude": cases.IDENTITY,
            "angular_velocity": list(omega),
        },
        "tanks": [],
        "thrusters": thrusters,
        "schedule": schedule,
        "output": {"interval": 1.0},
    }


def _there_and_back() -> dict:
    return _rigid_bus(
        [
            {"name": "out", "force": [F, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]},
            {"name": "back", "force": [-F, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]},
            {"name": "side", "force": [0.0, G, 0.0], "torque": [0.0, 0.0, 0.0]},
        ],
        [
            {"thruster": "out", "on": 0.0, "off": T1},
            {"thruster": "back", "on": T1, "off": T_END},
            {"thruster": "side", "on": 0.0, "off": T_END},
        ],
    )


def _closed_form():
    """x(t), y(t) after T1 as polynomials in t; the roots of r.v = 0 and extrema of sdot."""
    a, b = F / MASS, G / MASS
    tau = Polynomial([-T1, 1.0])
    x = 0.5 * a * T1**2 + a * T1 * tau - 0.5 * a * tau**2
    y = Polynomial([0.0, 0.0, 0.5 * b])
    rv = x * x.deriv() + y * y.deriv()
    roots = sorted(r.real for r in rv.roots() if abs(r.imag) < 1e-12 and T1 < r.real < T_END)

    def d(t):
        return math.hypot(x(t), y(t))

    def sdot(t):
        return rv(t) / d(t)

    return roots, d, sdot


def test_retrograde_onset_and_closest_approach_match_the_closed_form(engine):
    summary = simulate(Scenario.model_validate(_there_and_back()), engine=engine).summary
    roots, d, sdot = _closed_form()
    onset, turn = roots[0], roots[1]  # r.v turns negative, then positive again
    assert summary["retrograde"] is True
    assert abs(summary["retrograde_time"] - onset) < TIME_TOLERANCE
    assert abs(summary["closest_approach_time"] - turn) < TIME_TOLERANCE
    assert summary["closest_approach"] == pytest.approx(d(turn), rel=1e-9)
    assert summary["final_separation_distance"] == pytest.approx(d(T_END), rel=1e-9)
    assert summary["final_separation_speed"] == pytest.approx(sdot(T_END), rel=1e-9)


def test_minimum_separation_speed_is_taken_from_the_end_of_the_push_off(engine):
    """sdot rises until the thrust reverses at T1 (a kink, its first local maximum), then
    falls to a minimum between the two roots of r.v."""
    summary = simulate(Scenario.model_validate(_there_and_back()), engine=engine).summary
    roots, d, sdot = _closed_form()
    best = minimize_scalar(sdot, bounds=(roots[0], roots[1]), method="bounded", options={"xatol": 1e-10})
    assert summary["min_separation_speed"] == pytest.approx(best.fun, rel=1e-9)
    assert summary["min_separation_speed_time"] == pytest.approx(
        best.x, abs=1e-5
    )  # bounded search's own limit
    assert summary["min_separation_speed"] < 0.0


def test_no_local_maximum_means_the_margin_is_the_final_speed(engine):
    data = _rigid_bus(
        [{"name": "out", "force": [F, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]}],
        [{"thruster": "out", "on": 0.0, "off": 20.0}],
        duration=20.0,
    )
    summary = simulate(Scenario.model_validate(data), engine=engine).summary
    assert summary["retrograde"] is False and summary["closest_approach"] is None
    assert summary["min_separation_speed_time"] == 20.0
    assert summary["min_separation_speed"] == pytest.approx(F / MASS * 20.0, rel=1e-12)
    assert summary["final_separation_distance"] == pytest.approx(0.5 * F / MASS * 400.0, rel=1e-12)


def test_cos_theta_first_goes_negative_a_quarter_turn_into_a_steady_spin(engine):
    rate = 0.37
    data = _rigid_bus([], [], omega=(0.0, 0.0, rate), duration=10.0)
    result = simulate(Scenario.model_validate(data), engine=engine)
    assert abs(result.summary["cos_theta_negative_time"] - math.pi / (2 * rate)) < TIME_TOLERANCE
    np.testing.assert_allclose(
        result.history.channels["cos_theta"], np.cos(rate * result.history.t), atol=1e-9
    )


def test_nominal_run_freezes_the_liquid_into_the_bus(engine):
    """thrust_from_rest's nominal: m_B + m_P under F through b, so d = F t^2 / (2 (m_B + m_P))."""
    data = cases.thrust_from_rest()
    nominal = nominal_scenario(Scenario.model_validate(data))
    assert nominal.tanks == [] and nominal.spacecraft.mass == 4700.0
    result = simulate(nominal, engine=engine)
    accel = 1800.0 / 4700.0
    np.testing.assert_allclose(
        result.history.channels["separation_distance"], 0.5 * accel * result.history.t**2, rtol=1e-10
    )
    assert "particle_s" not in result.history.channels
    assert result.summary["contacts"] == 0
