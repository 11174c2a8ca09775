"""Event location against cases with an independent answer, to 1e-9 s."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from slosh.engine import simulate
from slosh.scenario import Scenario

from . import cases

TIME_TOLERANCE = 1e-9  # s, model.md


def _events(data, kind, engine):
    result = simulate(Scenario.model_validate(data), engine=engine)
    return [e for e in result.history.events if e["kind"] == kind], result


def test_contact_time_under_constant_thrust_matches_the_closed_form(engine):
    data = cases.thrust_from_rest()
    tank = data["tanks"][0]
    a1 = tank["semi_axes"][0]
    x0 = tank["particle"]["position"][0]
    accel = -data["thrusters"][0]["force"][0] / data["spacecraft"]["mass"]
    expected = math.sqrt(2.0 * (a1 - x0) / accel)
    contacts, result = _events(data, "contact", engine)
    assert len(contacts) == 1
    assert abs(contacts[0]["t"] - expected) < TIME_TOLERANCE
    # The relative speed at contact is accel * t, all of it normal at the pole.
    assert contacts[0]["normal_speed"] == pytest.approx(accel * expected, rel=1e-9)
    # After the plastic impact the thrust keeps it pressed on the wall to the end.
    assert result.summary["separations"] == 0
    after = result.history.t >= contacts[0]["t"]
    assert np.all(result.history.channels["contact"][after] == 1.0)


def test_release_from_a_spherical_wall_matches_the_loop_the_loop_answer(engine):
    """Frictionless sliding round the inside of a sphere in a uniform field A.

    It leaves where the wall force vanishes, v^2 = A R cos(phi*), with energy
    v^2 = v0^2 - 2 A R (1 + cos phi) from phi = pi: cos phi* = (v0^2 - 2AR)/(3AR);
    the time to get there is the quadrature of R dphi / v(phi).
    """
    ratio = 2.6
    data = cases.loop_the_loop(ratio)
    R = A = 1.0
    v0_sq = ratio * A * R
    phi_star = math.acos((v0_sq - 2 * A * R) / (3 * A * R))
    expected, error = quad(
        lambda phi: R / math.sqrt(v0_sq - 2 * A * R * (1 + math.cos(phi))),
        phi_star,
        math.pi,
        epsabs=1e-13,
        epsrel=1e-13,
    )
    assert error < 1e-12
    separations, result = _events(data, "separation", engine)
    assert len(separations) == 1
    assert abs(separations[0]["t"] - expected) < TIME_TOLERANCE
    # And the particle was there: s = R (cos phi*, sin phi*, 0) at that instant.
    history = result.history
    row = int(np.flatnonzero(np.isclose(history.t, separations[0]["t"], rtol=0, atol=0))[0])
    np.testing.assert_allclose(
        history.channels["particle_s"][row], [R * math.cos(phi_star), R * math.sin(phi_star), 0.0], atol=1e-8
    )


def test_thruster_breakpoints_are_never_stepped_across(engine):
    """A particle pressed on the wall by thrust leaves at the instant the thrust reverses."""
    data = cases.thrust_from_rest(duration=8.0)
    data["thrusters"].append({"name": "reverse", "force": [3600.0, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]})
    data["schedule"] = [
        {"thruster": "main", "on": 0.0, "off": 8.0},
        {"thruster": "reverse", "on": 5.123456789, "off": 8.0},
    ]
    separations, result = _events(data, "separation", engine)
    assert separations[0]["t"] == 5.123456789


def test_a_bouncing_particle_never_leaves_its_tank(engine):
    """A cascade of e = 0.5 bounces down to resting contact: every free-flight sample is
    inside the ellipsoid (a missed contact would let the particle fly out of the tank)."""
    from slosh.engine import _kernels as k

    from .helpers import raw_run, states

    for data in (
        cases.isolated(30.0, friction=50.0, restitution=0.5),
        cases.apollo(30.0, **{"tanks.0.restitution": 0.5}),
    ):
        model, raw = raw_run(data, engine=engine)
        t, Y = states(raw)
        order = np.argsort(np.concatenate(raw.rows_t), kind="stable")
        free = np.concatenate(raw.rows_mode)[order] == k.MODE_FREE
        C = np.array([k.surface_value(y, model.params, 0) for y in Y])
        bounces = [e.get("bounce", False) for e in raw.events if e["kind"] == "contact"]
        assert sum(bounces) >= 8
        assert not bounces[-1]  # the cascade ends in resting contact (REST_BAND), not in Zeno
        assert np.max(C[free]) <= 0.0
        assert np.max(np.abs(C[~free])) < 1e-6
