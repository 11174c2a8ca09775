"""model.md, "Checks that must hold": conservation with thrust, gravity and friction off."""

from __future__ import annotations

import numpy as np
import pytest

from slosh.engine import ENGINES
from slosh.engine import _kernels as k

from . import cases
from .helpers import angular_momentum, kinetic_energy, linear_momentum, raw_run, states


@pytest.fixture(scope="module")
def isolated_run(engine):
    return raw_run(cases.isolated(duration=60.0), engine=engine)


def test_the_isolated_case_exercises_free_flight_impacts_and_sliding(isolated_run):
    model, raw = isolated_run
    kinds = [e["kind"] for e in raw.events]
    assert kinds.count("contact") >= 1
    t, Y = states(raw)
    assert Y.shape[0] > 100


def test_linear_momentum_is_conserved_to_round_off(isolated_run):
    model, raw = isolated_run
    t, Y = states(raw)
    p = model.params
    P = np.array([linear_momentum(y, p) for y in Y])
    scale = np.linalg.norm(P[0])
    assert np.max(np.linalg.norm(P - P[0], axis=1)) / scale < 1e-12


def test_angular_momentum_about_the_centre_of_mass_is_conserved(isolated_run):
    model, raw = isolated_run
    t, Y = states(raw)
    p = model.params
    H = np.array([angular_momentum(y, p) for y in Y])
    assert np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0]) < 1e-8


def test_kinetic_energy_is_conserved_while_free_and_while_sliding(isolated_run):
    """Between events energy is constant; at each impact it drops by the computed loss."""
    model, raw = isolated_run
    t, Y = states(raw)
    p = model.params
    E = np.array([kinetic_energy(y, p) for y in Y])
    contacts = [(e["t"], e["energy_loss"]) for e in raw.events if e["kind"] == "contact"]
    lost_before = np.array([sum(loss for tc, loss in contacts if tc <= ti) for ti in t])
    # The history holds the post-event state at each contact instant, so at a contact
    # time the loss of that contact has already happened.
    balance = E + lost_before
    assert np.max(np.abs(balance - balance[0])) / E[0] < 1e-8
    assert raw.energy_projection / E[0] < 1e-12


def test_each_impact_removes_exactly_its_computed_loss_and_keeps_both_momenta(engine):
    """At states on the wall with an outward relative velocity, for several e.

    The jump rules run through the engine's own kernels (compiled for the fast engine).
    """
    rng = np.random.default_rng(7)
    kern = ENGINES[engine].kernels
    model, _ = raw_run(cases.isolated(duration=0.1), engine=engine)
    p = model.params
    for e in (0.0, 0.3, 1.0):
        for _ in range(5):
            y = model.y0.copy()
            y[k.OMEGA : k.OMEGA + 3] = rng.normal(0.0, 0.3, 3)
            y[k.W_REL : k.W_REL + 3] = rng.normal(0.0, 1.0, 3)
            kern.project_to_wall(y, p, 0)  # on the wall, normal relative velocity removed
            w_n, kk, n_i, rho_b, nb = kern.normal_velocity_and_mass(y, p, 0)
            k.apply_impulse(y, p, 0, -rng.uniform(0.5, 2.0) / kk)  # make it move outward
            w_n, *_ = kern.normal_velocity_and_mass(y, p, 0)
            assert w_n > 0.0
            before = y.copy()
            impulse, w_n, loss = kern.impact(y, p, 0, e)
            drop = kinetic_energy(before, p) - kinetic_energy(y, p)
            if e == 1.0:
                assert abs(drop) < 1e-10 * kinetic_energy(before, p)
            else:
                assert drop == pytest.approx(loss, rel=1e-10)
            np.testing.assert_allclose(
                linear_momentum(y, p),
                linear_momentum(before, p),
                rtol=0,
                atol=1e-12 * np.linalg.norm(linear_momentum(before, p)),
            )
            H0 = angular_momentum(before, p)
            np.testing.assert_allclose(angular_momentum(y, p), H0, rtol=0, atol=1e-12 * np.linalg.norm(H0))
            w_after, *_ = kern.normal_velocity_and_mass(y, p, 0)
            assert w_after == pytest.approx(-e * w_n, abs=1e-12 * abs(w_n))


def test_with_friction_energy_never_increases_and_the_drop_is_friction_plus_impacts(engine):
    model, raw = raw_run(cases.isolated(duration=40.0, friction=150.0), engine=engine)
    t, Y = states(raw)
    p = model.params
    E = np.array([kinetic_energy(y, p) for y in Y])
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    dissipated = Y[:, k.E_FRICTION] + np.array(
        [sum(e["energy_loss"] for e in raw.events if e["kind"] == "contact" and e["t"] <= ti) for ti in t]
    )
    assert Y[-1, k.E_FRICTION] > 1e-3 * E[0]  # friction really acted
    np.testing.assert_allclose(E[0] - E, dissipated, rtol=0, atol=1e-8 * E[0])


def test_bouncing_particle_conserves_energy_with_elastic_walls(engine):
    model, raw = raw_run(cases.isolated(duration=20.0, restitution=1.0), engine=engine)
    t, Y = states(raw)
    p = model.params
    E = np.array([kinetic_energy(y, p) for y in Y])
    assert sum(e["kind"] == "contact" for e in raw.events) >= 2
    assert all(e["bounce"] for e in raw.events if e["kind"] == "contact")
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-8
