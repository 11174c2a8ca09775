"""Runs you can trust: every event found whatever the step, bounces that settle, bounds kept.

Each case has an independent answer: a closed form, or the same run with a step cap
fifty times smaller (docs/model.md, "Event completeness").
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from slosh.engine import _kernels as k
from slosh.engine import simulate
from slosh.engine._driver import REST_BAND
from slosh.engine._model import GRAZE_RESOLUTION
from slosh.scenario import DEFAULT_RTOL, Scenario

from . import cases
from .helpers import raw_run, states

TIME_TOLERANCE = 1e-9  # s

GRAZE_DEPTHS = np.geomspace(1e-9, 1e-3, 25)  # how far (in tank radii) each parabola leaves the tank
GRAZE_HEIGHT = 0.6  # the particle's constant y: the parabola's apex is off the tank's axis


def _graze(depth: float) -> tuple[dict, float]:
    """A free flight whose apex pokes `depth` radii out of the wall; returns it and the contact time."""
    x_apex = math.sqrt((1.0 + depth) ** 2 - GRAZE_HEIGHT**2)
    v = math.sqrt(2.0 * x_apex)  # apex x = v^2 / (2 accel), accel = 1
    x_wall = math.sqrt(1.0 - GRAZE_HEIGHT**2)
    t_contact = (v - math.sqrt(v * v - 2.0 * x_wall)) / 1.0  # first root of v t - t^2 / 2 = x_wall
    return cases.accelerating_frame(3.0, [0.0, GRAZE_HEIGHT, 0.0], [v, 0.0, 0.0]), t_contact


@pytest.mark.parametrize("rtol", [1e-12, None], ids=["rtol1e-12", "default-rtol"])
def test_every_graze_of_a_free_flight_is_found(engine, rtol):
    """25 parabolas leave the tank by 1e-9 .. 1e-3 of its radius, for 0.1 ms to 0.1 s, at
    the default step control (steps of up to 0.1 s; the parabola is integrated exactly):
    each contact is found at its closed-form time, and no sample of the free particle is
    outside its wall. At the engine's default tolerance, grazes shallower than the
    resolution GRAZE_RESOLUTION x rtol in C (C_peak = 2 depth) are not asked for."""
    for depth in GRAZE_DEPTHS:
        data, expected = _graze(float(depth))
        if rtol is not None:
            data["solver"] = {"rtol": rtol}
        elif 2.0 * depth < GRAZE_RESOLUTION * DEFAULT_RTOL[engine]:
            continue
        model, raw = raw_run(data, engine=engine)
        contacts = [e for e in raw.events if e["kind"] == "contact"]
        assert contacts, f"the graze {depth:.1e} deep was missed"
        assert abs(contacts[0]["t"] - expected) < TIME_TOLERANCE, (depth, contacts[0]["t"], expected)
        t, Y = states(raw)
        order = np.argsort(np.concatenate(raw.rows_t), kind="stable")
        free = np.concatenate(raw.rows_mode)[order] == k.MODE_FREE
        C = np.array([k.surface_value(y, model.params, 0) for y in Y[free]])
        assert np.max(C) <= 0.0, depth


def test_the_nodes_are_stage_abscissae_at_most_0267_steps_apart():
    """The bound docs/model.md states: nodes at DOP853's own stage times, none of the two
    roughest stages, no gap wider than that of all ten interior stages together."""
    from scipy.integrate._ivp import dop853_coefficients as coef

    from slosh.engine import _events as ev

    assert np.array_equal(ev.NODE_C[1:-1], coef.C[list(ev.NODE_STAGES)])
    assert 1 not in ev.NODE_STAGES and 2 not in ev.NODE_STAGES
    every_stage = np.sort(np.concatenate(([0.0, 1.0], coef.C[1:11])))
    assert np.max(np.diff(every_stage)) == ev.MAX_NODE_GAP
    assert 0.266 < ev.MAX_NODE_GAP < 0.267


def _event_list(data: dict, engine: str) -> list[tuple[str, float]]:
    result = simulate(Scenario.model_validate(data), history=True, engine=engine)
    return [(e["kind"], e["t"]) for e in result.history.events if e["kind"] in ("contact", "separation")]


def test_a_free_flight_shorter_than_a_step_is_found():
    """Revised sequence, fill 3, particle at the centre, C_f 100, 60 s, rtol 1e-10: the wall
    would have to pull the particle for 43 ms at 42.684 s, inside one step of the default
    step control; it leaves and comes back 93 ms later. The default settings find the same
    events, at the same times (to 1e-6 s), as a step cap of 0.002 s."""
    from .test_cross_validation import grid_point

    data = grid_point("revised", "3", "mid:center", 100.0, 60.0)
    data["solver"] = {"rtol": 1e-10}
    default = _event_list(data, "fast")
    fine_data = copy.deepcopy(data)
    fine_data["solver"]["max_step"] = 0.002
    fine = _event_list(fine_data, "fast")
    assert [kind for kind, _ in default] == [kind for kind, _ in fine]
    assert len(default) == 5  # 3 contacts, 2 separations
    assert max(abs(a - b) for (_, a), (_, b) in zip(default, fine, strict=True)) < 1e-6
    assert any(abs(t - 42.6836) < 1e-3 for kind, t in default if kind == "separation")


@pytest.mark.parametrize("restitution", [0.2, 0.5, 0.8])
def test_bounces_on_an_accelerating_wall_settle_into_sliding(engine, restitution):
    """A particle dropped onto the wall of a tank accelerating at 1 m/s^2 (radius 1 m) rebounds
    at e^n times its first speed w0 = sqrt(2). A bounce continues while its rebound could take
    the particle more than REST_BAND off the wall in C: depth |G|^2 v^2 / (2 C'') with |G| = 2,
    C'' = 2 accel + 2 v^2, i.e. while v >= sqrt(REST_BAND (1 + v^2)). Exactly that many
    bounces, then resting contact to the end of the run."""
    w0 = math.sqrt(2.0)
    expected = 0
    while (v := restitution ** (expected + 1) * w0) >= math.sqrt(REST_BAND * (1.0 + v * v)):
        expected += 1
    data = cases.accelerating_frame(20.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], restitution=restitution)
    result = simulate(Scenario.model_validate(data), history=True, engine=engine)
    contacts = [e for e in result.history.events if e["kind"] == "contact"]
    bounces = [e["bounce"] for e in contacts]
    assert bounces == [True] * expected + [False], (expected, bounces)
    assert result.summary["terminated_by"] == "duration"
    assert result.summary["separations"] == 0
    after = result.history.t > contacts[-1]["t"]
    assert np.all(result.history.channels["contact"][after] == 1.0)
    # the energy lost in the impacts is all the kinetic energy the drop gave the particle
    assert result.summary["energy_dissipated_impacts"] == pytest.approx(1.0, rel=1e-8)


def test_the_attitude_stays_a_rotation_and_the_particle_on_its_wall_between_steps():
    """The Apollo base case, 600 s at the fast engine's default tolerance, sampled every 0.05 s:
    C_bi stays orthonormal to 1e-12 at every sample, every on-wall sample has |C| < 1e-6 and a
    normal relative velocity below 1e-6 a1/s, and the reported max |C| and normal speed are no
    smaller than what the samples show."""
    data = cases.apollo(600.0, **{"output.interval": 0.05})
    model, raw = raw_run(data, engine="fast")
    t, Y = states(raw)
    C_bi = Y[:, k.DCM : k.DCM + 9].reshape(-1, 3, 3)
    deviation = np.abs(np.einsum("nij,nkj->nik", C_bi, C_bi) - np.eye(3)).max()
    assert deviation < 1e-12, deviation
    # the integrated state itself (not only the samples, which are corrected as they are
    # taken): the run's last state is the stepper's own, corrected after every step
    C_end = raw.y_end[k.DCM : k.DCM + 9].reshape(3, 3)
    assert raw.terminated_by == "duration"
    assert np.abs(C_end @ C_end.T - np.eye(3)).max() < 1e-12
    order = np.argsort(np.concatenate(raw.rows_t), kind="stable")
    wall = (np.concatenate(raw.rows_mode)[order].astype(int) & k.MODE_WALL) != 0  # (light contact too)
    C = np.abs([k.surface_value(y, model.params, 0) for y in Y[wall]])
    assert C.max() < 1e-6
    assert raw.max_constraint_violation >= C.max()
    # the normal velocity relative to the wall stays below 1e-6 tank lengths a1 per second
    w_n = np.abs([k.normal_velocity_and_mass(y, model.params, 0)[0] for y in Y[wall]])
    a1 = 1.0 / math.sqrt(model.params[k.P_W])
    assert w_n.max() < 1e-6 * a1, w_n.max()
    # and the reported largest normal speed (step ends and reported states) covers the samples'
    # (to the round-off between its formula and normal_velocity_and_mass's)
    assert w_n.max() <= raw.max_normal_speed * (1 + 1e-9) and raw.max_normal_speed < 1e-6 * a1
