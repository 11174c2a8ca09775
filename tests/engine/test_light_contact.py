"""Light contact: a wall never pulls beyond f_adh (docs/model.md, "Light contact").

Where the wall would have to pull to keep a particle on it, and the particle freed would not
move inward, it slides on with the wall force at f_adh and a share s of its friction. The
tension is linear in s, so the light contact's equations are Filippov's sliding field: the
convex combination, at the s that makes the tension f_adh, of the particle on its wall with
its friction in full and with none. Checked here against those two fields computed apart,
and on the Apollo grid runs where a wall pulled (2.94 lbf) and where a particle chattered
(325 separations each followed within 0.5 ms by a contact at 1e-8 ft/s).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from slosh.engine import _kernels as k
from slosh.engine import simulate
from slosh.engine._model import build_model
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid

from . import cases

LIGHT_0 = 1 << k.LIGHT_SHIFT  # tank 0 in light contact


def _on_wall_states(data: dict, count: int, seed: int = 3):
    """The model of `data` and `count` states with every particle on its wall, moving along it
    (random positions on the wall and velocities, the bus tumbling)."""
    model = build_model(Scenario.model_validate(data), default_rtol=1e-10)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        y = model.y0.copy()
        y[k.OMEGA : k.OMEGA + 3] = rng.normal(0.0, 0.4, 3)
        for i in range(model.n_tanks):
            s = k.tank_state(i)
            y[s : s + 3] += rng.normal(0.0, 0.5, 3)
            y[s + 3 : s + 6] = rng.normal(0.0, 0.8, 3)
            k.project_to_wall(y, model.params, i)
        out.append(y)
    return model, out


def _poised(y, p, mode, tanks, f_adh):
    """Thrust and torque (body axes) under which f_adh lies midway between each particle's wall
    force with its friction in full and with none (for the particles in `tanks`), so that their
    light contacts' field exists (0 < s < 1); None where friction's part of some tension is
    negative (then it never does). The tensions are affine in the controls."""
    ws = k.workspace(int(p[k.P_N_TANKS]))

    def frictionless(i):
        q = p.copy()
        q[k.tank_param(i) + k.T_CF] = 0.0
        return q

    def midpoints(u):
        return np.array(
            [
                0.5 * (_tension(y, p, u, mode, i, ws) + _tension(y, frictionless(i), u, mode, i, ws))
                for i in tanks
            ]
        )

    u = np.zeros(k.N_CONTROL)
    if any(_tension(y, p, u, mode, i, ws) <= _tension(y, frictionless(i), u, mode, i, ws) for i in tanks):
        return None
    base = midpoints(u)
    columns = []
    for c in range(k.N_CONTROL):
        pushed = u.copy()
        pushed[c] = 1000.0
        columns.append((midpoints(pushed) - base) / 1000.0)
    return np.linalg.lstsq(np.array(columns).T, f_adh - base, rcond=None)[0]


def _tension(y, p, u, mode, i, ws):
    """The wall force on particle i along its outward normal, as the equations in `mode` apply it."""
    k.accelerations(y, p, u, mode, True, ws)
    return ws[i, k.WS_G_NORM] * ws[i, k.WS_LAM]


def _sliding_field(y, p, u, mode_full, i, f_adh):
    """Filippov's sliding field for particle i, computed from two ordinary evaluations: its wall
    with friction in full (p) and with none (p, C_f,i = 0); returns (share, derivative)."""
    ws = k.workspace(int(p[k.P_N_TANKS]))
    frictionless = p.copy()
    frictionless[k.tank_param(i) + k.T_CF] = 0.0
    t_full = _tension(y, p, u, mode_full, i, ws)
    t_none = _tension(y, frictionless, u, mode_full, i, ws)
    share = (f_adh - t_none) / (t_full - t_none)
    return share, (1.0 - share) * k.rhs(y, frictionless, u, mode_full) + share * k.rhs(y, p, u, mode_full)


@pytest.mark.parametrize("f_adh", [0.0, 5.0])
def test_one_light_contact_is_the_sliding_field_with_its_wall_force_at_f_adh(f_adh):
    data = cases.isolated(friction=150.0)
    data["tanks"][0]["adhesion_force"] = f_adh
    model, states = _on_wall_states(data, 40)
    p = model.params
    checked = 0
    for y in states:
        ws = k.workspace(1)
        u = _poised(y, p, k.MODE_WALL, [0], f_adh)
        if u is None:
            continue
        share, expected = _sliding_field(y, p, u, k.MODE_WALL, 0, f_adh)
        if not 0.0 < share < 1.0:  # (where the sliding field exists: the wall would pull)
            continue
        checked += 1
        got = k.rhs(y, p, u, k.MODE_WALL | LIGHT_0)
        scale = np.abs(expected).max()
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * scale)
        assert _tension(y, p, u, k.MODE_WALL | LIGHT_0, 0, ws) == pytest.approx(f_adh, abs=1e-9)
        assert ws[0, k.WS_FRICTION_SHARE] == pytest.approx(share, rel=1e-9)
    assert checked >= 5  # light contacts were there to check


def test_one_light_tank_among_several_is_the_sliding_field_too():
    """Tank 0 light, tank 1 on its wall in ordinary contact: the several-tank equations give
    the same field, tank 0's wall force at f_adh (and tank 1's friction in full)."""
    model, states = _on_wall_states(cases.several_tanks(2, friction=100.0), 60)
    p = model.params
    both = 0b11
    checked = 0
    for y in states:
        ws = k.workspace(2)
        u = _poised(y, p, both, [0], 0.0)
        if u is None:
            continue
        share, expected = _sliding_field(y, p, u, both, 0, 0.0)
        if not 0.0 < share < 1.0:
            continue
        checked += 1
        got = k.rhs(y, p, u, both | LIGHT_0)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        assert _tension(y, p, u, both | LIGHT_0, 0, ws) == pytest.approx(0.0, abs=1e-9)
        assert ws[1, k.WS_FRICTION_SHARE] == 1.0
    assert checked >= 5


def test_two_light_tanks_share_their_frictions_so_that_neither_wall_pulls():
    """Both light: each one's friction also moves the other's tension (through the bus, as its
    own does), so the shares solve M (s - 1) = f_adh - T(1) together. Checked against numpy's
    solve of M built from evaluations with one friction off at a time, and the wall forces."""
    model, states = _on_wall_states(cases.several_tanks(2, friction=100.0), 200)
    p = model.params
    light_both = 0b11 | LIGHT_0 | (LIGHT_0 << 1)
    checked, coupling = 0, 0.0
    for y in states:
        ws = k.workspace(2)
        u = _poised(y, p, 0b11, [0, 1], 0.0)
        if u is None:
            continue
        full = np.array([_tension(y, p, u, 0b11, i, ws) for i in range(2)])
        M = np.empty((2, 2))
        for j in range(2):
            frictionless = p.copy()
            frictionless[k.tank_param(j) + k.T_CF] = 0.0
            M[:, j] = full - [_tension(y, frictionless, u, 0b11, i, ws) for i in range(2)]
        shares = 1.0 + np.linalg.solve(M, -full)
        if not all(0.0 < x < 1.0 for x in shares):
            continue
        checked += 1
        for i in range(2):
            assert _tension(y, p, u, light_both, i, ws) == pytest.approx(0.0, abs=1e-9 * np.abs(M).max())
        np.testing.assert_allclose(ws[:2, k.WS_FRICTION_SHARE], shares, rtol=1e-9)
        coupling = max(coupling, abs(M[0, 1] / M[0, 0]), abs(M[1, 0] / M[1, 1]))
    assert checked >= 3
    assert coupling > 0.05  # (one friction's share of the other's tension: it matters here)


# --- the Apollo grid runs where a wall pulled and where a particle chattered --------------
def _grid_run(sequence: str, fill: str, position: str, friction: float, duration: float) -> Scenario:
    preset = get_preset("apollo-sm-jettison")
    grid = Grid.model_validate(preset["grid"])
    runs = expand(preset["scenario"], grid, include_nominal=False, max_runs=10_000).runs
    wanted = {"sequence": sequence, "fill": fill, "position": position, "C_f": friction}
    (run,) = [r for r in runs if r.factors == wanted]
    data = run.scenario
    data["duration"] = duration
    return Scenario.model_validate(data)


def test_the_grid_run_whose_wall_pulled_2_9_lbf_slides_in_light_contact_instead():
    """Original sequence, fill 2, half:0.9@90, C_f 600: held with a pull of 2.94 lbf at 28.4-28.6 s
    before light contacts; now its wall never pulls more than round-off, and it slides in light
    contact (0.041 s of it: not a light contact's start that at once became a release)."""
    summary = simulate(_grid_run("original", "2", "half:0.9@90", 600.0, 30.0), history=False).summary
    assert summary["light_contacts"] >= 1 and summary["light_contact_time"] > 0.02
    assert summary["max_held_tension"] < 1e-9  # lbf


def test_the_grid_run_that_chattered_slides_in_light_contact_instead():
    """Revised sequence, fill 1, mid:0.9@225, C_f 600: 325 separations between 60 and 63 s were
    each followed within 0.5 ms by a contact at about 1e-8 ft/s. Now no contact follows a
    separation within 10 ms at under 1e-6 ft/s; the particle slides in light contact."""
    result = simulate(_grid_run("revised", "1", "mid:0.9@225", 600.0, 63.0), history=True)
    events = [e for e in result.history.events if e["kind"] in ("contact", "separation")]
    quick_returns = [
        (a["t"], b["t"])
        for a, b in itertools.pairwise(events)
        if a["kind"] == "separation"
        and b["kind"] == "contact"
        and b["t"] - a["t"] < 0.01
        and b["normal_speed"] < 1e-6
    ]
    assert quick_returns == []
    assert result.summary["light_contacts"] >= 1
    assert result.summary["max_held_tension"] < 1e-9


# --- several tanks: the release test and the chattering guard per particle ---------------
DATA = Path(__file__).parent / "data"


def _data_run(name: str, engine: str, duration: float):
    data = json.loads((DATA / f"{name}.json").read_text())
    data["duration"] = duration
    return simulate(Scenario.model_validate(data), history=True, engine=engine)


def test_two_particles_that_chattered_are_held_by_the_guard_a_particle_at_a_time():
    """Two tanks, C_f 4000, 20 s (found by a review among 420 random runs): with each release
    tested at the light contacts' shares of the mode before it, one particle left and came back
    at 6.2e-7 m/s every 1.45 us, 8,629 times (17,259 events), too far apart for the 1-us guard.
    Its release is now tested with the shares solved again without it, and three returns in a
    row below its rest speed hold that particle alone on its wall for 1 ms."""
    result = _data_run("two_tanks_chatter", "fast", 20.0)
    events = result.history.events
    assert len(events) < 300, len(events)
    assert result.summary["chatter_guard_trips"] >= 1
    assert all(e.get("tanks") is None or len(e["tanks"]) == 1 for e in events if e["kind"] == "chatter_guard")
    # no particle comes back below its rest speed more than CHATTER_RETURNS times in a row unheld
    rest_speed = 1e-6  # m/s; the tanks' rest speeds (1e-6 a1 per second) are 1.6e-6 and 1.1e-6 m/s
    for tank in range(2):
        mine = [e for e in events if e.get("tank") == tank or tank in (e.get("tanks") or [])]
        streak = 0
        for before, after in itertools.pairwise(mine):
            if after["kind"] == "chatter_guard":
                streak = 0
            elif before["kind"] == "separation" and after["kind"] == "contact":
                streak = streak + 1 if after["normal_speed"] < rest_speed else 0
                assert streak <= 3, (tank, after["t"])
    assert result.summary["max_held_tension"] < 1e-9


def test_both_engines_agree_on_a_four_tank_run_with_light_contacts():
    """Four tanks, 5 s: light contacts that begin at a release's instant and one released
    beside another's light contact. The light contacts were decided once per event, and the
    engines, whose root finders pick one of two simultaneous roots by round-off, gave 0.416 s
    and 0.107 s of light contact; the decision is now made again until it holds."""
    fast = _data_run("four_tanks_light", "fast", 5.0)
    reference = _data_run("four_tanks_light", "reference", 5.0)
    assert [e["kind"] for e in fast.history.events] == [e["kind"] for e in reference.history.events]
    assert fast.summary["light_contacts"] >= 3
    assert fast.summary["light_contact_time"] == pytest.approx(
        reference.summary["light_contact_time"], rel=1e-6
    )
