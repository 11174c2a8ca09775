"""Several tanks (docs/model.md, "Several tanks"): conservation, symmetry, a locked tank, one tank.

Each check runs on both engines. The tolerances are those of docs/model.md for one tank:
linear momentum to round-off (1e-12), angular momentum about the centre of mass to 1e-8,
the energy balance (kinetic energy plus what friction and impacts took) to 1e-8.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from slosh.engine import _kernels as k
from slosh.engine import nominal_scenario, simulate
from slosh.scenario import Scenario

from . import cases
from .helpers import angular_momentum, friction_dissipated, kinetic_energy, linear_momentum, raw_run, states


def _impact_losses(raw, t: np.ndarray) -> np.ndarray:
    """The impacts' losses up to each time (the history holds the post-event state at an event)."""
    losses = [(e["t"], e["energy_loss"]) for e in raw.events if e["kind"] == "contact"]
    return np.array([sum(loss for tc, loss in losses if tc <= ti) for ti in t])


@pytest.fixture(scope="module", params=[2, 4], ids=["2 tanks", "4 tanks"])
def isolated_runs(request, engine):
    n = request.param
    return n, raw_run(cases.several_tanks(n, duration=40.0, friction=60.0), engine=engine)


def test_every_particle_is_free_on_its_wall_and_free_again(isolated_runs):
    """The conservation checks below see each particle in flight, in contact and sliding."""
    n, (model, raw) = isolated_runs
    assert model.n_tanks == n
    for tank in range(n):
        kinds = [e["kind"] for e in raw.events if e.get("tank") == tank]
        assert "contact" in kinds, f"tank {tank} never reached its wall"
    t, Y = states(raw)
    modes = np.concatenate(raw.rows_mode)
    assert any(bin(int(m)).count("1") >= 2 for m in modes), "never two particles on their walls at once"
    # no particle leaves its wall, comes back and leaves again within 10 ms: the signature of a
    # release test inconsistent with the motion after it (docs/model.md, "Several tanks")
    separations = 0
    for tank in range(n):
        left = [e["t"] for e in raw.events if e["kind"] == "separation" and e.get("tank") == tank]
        assert all(b - a > 1e-2 for a, b in itertools.pairwise(left)), (tank, left)
        separations += len(left)
    # the chatter check has separations to look at with 4 tanks (with 2 both particles stay on
    # their walls once there)
    assert separations >= (3 if n == 4 else 0)


def test_linear_momentum_is_conserved_to_round_off(isolated_runs):
    n, (model, raw) = isolated_runs
    t, Y = states(raw)
    P = np.array([linear_momentum(y, model.params) for y in Y])
    assert np.max(np.linalg.norm(P - P[0], axis=1)) / np.linalg.norm(P[0]) < 1e-12


def test_angular_momentum_about_the_centre_of_mass_is_conserved(isolated_runs):
    n, (model, raw) = isolated_runs
    t, Y = states(raw)
    H = np.array([angular_momentum(y, model.params) for y in Y])
    assert np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0]) < 1e-8


def test_the_energy_lost_is_what_friction_and_the_impacts_took(isolated_runs):
    n, (model, raw) = isolated_runs
    t, Y = states(raw)
    p = model.params
    E = np.array([kinetic_energy(y, p) for y in Y])
    took = np.array([friction_dissipated(y, p) for y in Y]) + _impact_losses(raw, t)
    assert took[-1] > 1e-3 * E[0]  # friction and impacts really acted
    assert np.all(np.diff(E) <= 1e-10 * E[0])
    np.testing.assert_allclose(E[0] - E, took, rtol=0, atol=1e-8 * E[0])
    assert raw.energy_projection / E[0] < 1e-10


def test_the_cap_of_eight_tanks_conserves_momentum_and_energy(engine):
    model, raw = raw_run(cases.eight_tanks(), engine=engine)
    assert model.n_tanks == 8
    assert len({e["tank"] for e in raw.events if e["kind"] == "contact"}) >= 6
    t, Y = states(raw)
    p = model.params
    P = np.array([linear_momentum(y, p) for y in Y])
    H = np.array([angular_momentum(y, p) for y in Y])
    E = np.array([kinetic_energy(y, p) for y in Y])
    took = np.array([friction_dissipated(y, p) for y in Y]) + _impact_losses(raw, t)
    assert np.max(np.linalg.norm(P - P[0], axis=1)) / np.linalg.norm(P[0]) < 1e-12
    assert np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0]) < 1e-8
    np.testing.assert_allclose(E[0] - E, took, rtol=0, atol=1e-8 * E[0])


def test_elastic_walls_keep_the_energy_with_several_bouncing_particles(engine):
    model, raw = raw_run(cases.several_tanks(3, duration=20.0, restitution=1.0), engine=engine)
    t, Y = states(raw)
    E = np.array([kinetic_energy(y, model.params) for y in Y])
    contacts = [e for e in raw.events if e["kind"] == "contact"]
    assert len({e["tank"] for e in contacts}) == 3
    assert all(e["bounce"] for e in contacts)
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-8


def test_the_per_tank_summary_adds_up_to_the_totals(engine):
    scenario = Scenario.model_validate(cases.several_tanks(3, duration=20.0, friction=60.0))
    summary = simulate(scenario, history=False, engine=engine).summary
    tanks = summary["tanks"]
    assert len(tanks) == 3
    for name in ("contacts", "separations", "grazes"):
        assert sum(t[name] for t in tanks) == summary[name]
    for name in ("energy_dissipated_friction", "energy_dissipated_impacts", "energy_dissipated_projection"):
        assert sum(t[name] for t in tanks) == pytest.approx(summary[name], rel=1e-12, abs=1e-15)
    assert all(t["contacts"] >= 1 and t["energy_dissipated_friction"] > 0.0 for t in tanks)
    assert summary["last_contact_time"] == max(t["last_contact_time"] for t in tanks)
    assert summary["units"]["tanks.energy_dissipated_friction"] == "J"


@pytest.fixture(scope="module")
def mirrored(engine):
    return raw_run(cases.mirrored_pair(), engine=engine)


def test_two_mirrored_tanks_keep_the_symmetry_of_the_motion(mirrored):
    """Each particle is the other's mirror image, the bus stays in the plane: to round-off."""
    model, raw = mirrored
    t, Y = states(raw)
    a, b = k.tank_state(0), k.tank_state(1)
    mirror = np.array([1.0, -1.0, 1.0])
    C = Y[:, k.DCM : k.DCM + 9].reshape(-1, 3, 3)
    rho_a = np.einsum("nij,nj->ni", C, Y[:, a : a + 3])  # body axes
    rho_b = np.einsum("nij,nj->ni", C, Y[:, b : b + 3])
    size = 1.4
    assert np.max(np.abs(rho_a - rho_b * mirror)) < 1e-12 * size
    assert np.max(np.abs(Y[:, k.OMEGA])) < 1e-13 and np.max(np.abs(Y[:, k.OMEGA + 2])) < 1e-13
    assert np.max(np.abs(Y[:, k.R_BM + 1])) < 1e-12 * size
    separations = [e["t"] for e in raw.events if e["kind"] == "separation" and e["tank"] == 0]
    assert all(b - a > 1e-2 for a, b in itertools.pairwise(separations)), "chattering"
    # both particles hit and leave their walls together: their impacts are one simultaneous impact
    for kind in ("contact", "separation"):
        times = [[e["t"] for e in raw.events if e["kind"] == kind and e["tank"] == tank] for tank in (0, 1)]
        assert times[0] == pytest.approx(times[1], abs=1e-12), kind
    assert any(e["kind"] == "contact" for e in raw.events)


def _with_locked_tank(size: float) -> dict:
    """`thrust_from_rest` plus a second tank: a sphere of radius `size` at the bus's centre of
    mass, its 800-kg particle pressed onto its wall by the thrust and held there by friction."""
    data = cases.thrust_from_rest(duration=6.0)
    data["tanks"].append(
        {
            "center": [0.0, 0.0, 0.0],
            "semi_axes": [size, size],
            "friction_coefficient": 1e6,
            "particle": {"mass": 800.0, "position": [size, 0.0, 0.0]},
        }
    )
    return data


def test_a_particle_locked_in_a_tiny_tank_at_the_centre_of_mass_is_added_rigid_mass(engine):
    """The run with the locked tank is the one-tank run with its particle's mass added to the bus.

    Exactly (to round-off) while nothing hits a wall; after tank 0's particle hits its wall,
    the impulse lifts the locked particle off its tiny wall for a few milliseconds, so the
    two runs then differ by what that gap allows: less the smaller the tank (by 3x from a
    1-mm to a 0.1-mm tank), 1e-6 relative in the final separation at 0.1 mm.
    """
    rigid = cases.thrust_from_rest(duration=6.0)
    rigid["spacecraft"]["mass"] += 800.0
    b = simulate(Scenario.model_validate(rigid), engine=engine)
    first_contact = next(e["t"] for e in b.history.events if e["kind"] == "contact")
    gaps = []
    for size in (1e-3, 1e-4):
        a = simulate(Scenario.model_validate(_with_locked_tank(size)), engine=engine)
        common = np.intersect1d(a.history.t, b.history.t)
        before = common[common < first_contact]
        ia, ib = np.searchsorted(a.history.t, before), np.searchsorted(b.history.t, before)
        for name in ("separation_distance", "separation_speed", "particle_s", "omega"):
            scale = np.max(np.abs(b.history.channels[name])) or 1.0
            gap = np.max(np.abs(a.history.channels[name][ia] - b.history.channels[name][ib]))
            assert gap <= 1e-12 * scale, name
        gaps.append(
            max(
                abs(a.summary[name] / b.summary[name] - 1.0)
                for name in ("final_separation_distance", "final_separation_speed")
            )
        )
        assert a.summary["tanks"][1]["contacts"] >= 1  # it did come off and back
    assert gaps[1] < 1e-6
    assert gaps[1] < gaps[0] / 3.0


def test_the_nominal_baseline_adds_every_particle_to_the_bus():
    scenario = Scenario.model_validate(cases.several_tanks(3))
    nominal = nominal_scenario(scenario)
    assert nominal.tanks == []
    assert nominal.spacecraft.mass == pytest.approx(5000.0 + 900.0 + 450.0 + 300.0)


@pytest.mark.parametrize("n", [2, 4])
def test_several_tanks_agree_between_the_engines(n):
    """The reference and the fast engine take the same steps with several tanks too (at one rtol:
    each engine's default differs), bounces, impacts together and all: events at the same
    instants to 1e-9 s, summaries to 1e-6 as for one tank (test_cross_validation)."""
    data = cases.several_tanks(n, duration=20.0, friction=60.0, restitution=0.3)
    data["solver"] = {"rtol": 1e-10}
    ref = simulate(Scenario.model_validate(data), engine="reference")
    fast = simulate(Scenario.model_validate(data), engine="fast")
    # (rhs_evaluations may differ by a dense output, 3 evaluations: before the first impact
    # the bus moves exactly radially from the CM here, so d(sdot)/dt is zero but for
    # round-off, and whether a step looks at that observer closely is a coin toss.)
    assert ref.summary["steps"] == fast.summary["steps"]
    for name in ("final_separation_distance", "final_separation_speed", "energy_dissipated_friction"):
        assert fast.summary[name] == pytest.approx(ref.summary[name], rel=1e-6)
    assert [t["contacts"] for t in ref.summary["tanks"]] == [t["contacts"] for t in fast.summary["tanks"]]
    a, b = ref.history.events, fast.history.events
    assert [(e["kind"], e.get("tank")) for e in a] == [(e["kind"], e.get("tank")) for e in b]
    assert max(abs(x["t"] - y["t"]) for x, y in zip(a, b, strict=True)) < 1e-9


def test_more_than_the_cap_of_tanks_is_refused():
    data = cases.several_tanks(4)
    data["tanks"] = data["tanks"] * 3  # 12
    with pytest.raises(ValueError, match="at most 8 tanks"):
        Scenario.model_validate(data)


def test_moving_one_particle_to_its_wall_keeps_the_system_centre_of_mass(engine):
    """`place_at_level` (every free start and every projection) moves particle i and the bus,
    with the other particles, so that the centre of mass of all of them stays put."""
    from slosh.engine import ENGINES

    model, _ = raw_run(cases.several_tanks(3, duration=0.1), engine=engine)
    p, y = model.params, model.y0.copy()
    kern = ENGINES[engine].kernels

    def centre(y):
        from .helpers import all_bodies

        r_b, _, particles = all_bodies(y, p)
        return (p[k.P_MB] * r_b + sum(m * r for r, _, m in particles)) / p[k.P_M_TOTAL]

    before = y.copy()
    kern.place_at_level(y, p, 1, -0.3)
    assert kern.surface_value(y, p, 1) == pytest.approx(-0.3, abs=1e-14)
    np.testing.assert_allclose(centre(y), centre(before), rtol=0, atol=1e-14 * np.linalg.norm(centre(before)))
    for other in (0, 2):  # where the others are relative to the bus, so in their tanks
        ys = k.tank_state(other)
        assert np.array_equal(y[ys : ys + 3], before[ys : ys + 3])
        assert kern.surface_value(y, p, other) == kern.surface_value(before, p, other)
    assert not np.array_equal(y[k.R_BM : k.R_BM + 3], before[k.R_BM : k.R_BM + 3])


def test_impact_impulses_solve_the_complementarity_problem():
    """Random impacts at 2-5 walls, some colliding and some in contact: every impulse pushes,
    and each wall either takes one and leaves at -e w_n or takes none and separates on its own
    (the LCP's conditions); no impact makes energy."""
    from slosh.engine._driver import impact_impulses

    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(2, 6))
        L = rng.normal(size=(n, n))
        K = L @ L.T + 0.05 * np.eye(n)
        colliding = rng.random(n) < 0.6  # the others are in contact: at rest on their walls, e = 0
        w_n = np.where(colliding, rng.uniform(0.01, 1.0, n), 0.0)
        e = np.where(colliding, rng.choice([0.0, 0.3, 1.0], size=n), 0.0)
        P = impact_impulses(K, w_n, e, np.zeros(n, dtype=bool))
        after = w_n - K @ P
        slack = 1e-9
        assert np.all(P >= 0.0)
        assert np.all(after <= -e * w_n + slack)
        assert np.all((P == 0.0) | (np.abs(after + e * w_n) <= slack))
        assert 0.5 * P @ (w_n + after) >= -slack


def test_an_impact_no_set_of_walls_solves_is_a_named_failure_not_a_pulling_wall(monkeypatch):
    """A coupling matrix that is not positive definite (here -1 at one wall, as a nearly
    singular one could come out of round-off) has no complementarity solution: the solver
    once fell back to the unconstrained solve, a pull of -1 here; it raises, and a run whose
    impact it cannot solve fails with ContactError (a NumericalError) at the impact."""
    from slosh.engine import ContactError, NumericalError, _driver
    from slosh.engine._driver import impact_impulses

    with pytest.raises(np.linalg.LinAlgError):
        impact_impulses(np.array([[-1.0]]), np.array([1.0]), np.zeros(1), np.zeros(1, dtype=bool))
    data = cases.mirrored_pair(duration=0.2, friction=0.0)
    for tank in data["tanks"]:
        tank["particle"]["position"] = [1.2, 0.0, 0.0]  # on the wall, at the +x pole, approaching it
        tank["particle"]["velocity"] = [0.5, 0.0, 0.0]

    def unsolvable(*args):
        raise np.linalg.LinAlgError("no set of walls solves it")

    monkeypatch.setattr(_driver, "impact_impulses", unsolvable)
    wanted = r"the impact at the walls of tanks \[\d, \d\] could not be solved"
    with pytest.raises(ContactError, match=wanted) as failed:
        simulate(Scenario.model_validate(data), history=False)
    assert isinstance(failed.value, NumericalError) and failed.value.t == 0.0


def test_a_simultaneous_impact_with_mixed_restitution_never_pulls_nor_makes_energy(engine):
    """Two particles hitting their walls at t = 0, one elastic and one plastic, through a light
    bus: solved as one system with both impulses free in sign, the plastic one pulled and the
    impact made energy (1.7 J); as the complementarity problem, neither."""
    data = cases.mirrored_pair(duration=0.2, friction=0.0)
    data["spacecraft"]["mass"] = 500.0
    data["spacecraft"]["angular_velocity"] = [0.0, 0.0, 0.0]
    data["thrusters"], data["schedule"] = [], []
    for tank, e, speed in zip(data["tanks"], (1.0, 0.0), (1.0, 0.01), strict=True):
        tank["restitution"] = e
        tank["particle"]["position"] = [1.2, 0.0, 0.0]  # on the wall, at the +x pole
        tank["particle"]["velocity"] = [speed, 0.0, 0.0]
    model, raw = raw_run(data, engine=engine)
    first = [e for e in raw.events if e["kind"] == "contact" and e["t"] == 0.0]
    assert {e["tank"] for e in first} == {0, 1}  # one impact at both walls
    assert all(e["impulse"] >= 0.0 for e in first)
    t, Y = states(raw)
    E = np.array([kinetic_energy(y, model.params) for y in Y])
    assert raw.energy_impacts >= -1e-12 * E[0]  # (the elastic wall's share is zero but for round-off)
    assert np.all(np.diff(E) <= 1e-12 * E[0])
