"""The kernels against independent calculations: finite differences and direct solves."""

from __future__ import annotations

import numpy as np
import pytest

from slosh.engine import _kernels as k
from slosh.engine._model import build_model
from slosh.scenario import Scenario

from . import cases
from .helpers import angular_momentum, linear_momentum


def _model(data=None):
    return build_model(Scenario.model_validate(data or cases.isolated()), default_rtol=1e-10)


def _random_state(model, rng, on_wall: bool):
    y = model.y0.copy()
    y[k.OMEGA : k.OMEGA + 3] = rng.normal(0.0, 0.4, 3)
    y[k.W_REL : k.W_REL + 3] = rng.normal(0.0, 0.8, 3)
    if on_wall:
        k.project_to_wall(y, model.params, 0)
    return y


def _tank_axes(y, p):
    """s and ds/dt in tank axes, and W, as model.md writes them (numpy, not the kernels)."""
    C_bi = y[k.DCM : k.DCM + 9].reshape(3, 3)
    C_tb = p[k.P_CTB : k.P_CTB + 9].reshape(3, 3)
    rho_b = C_bi @ y[k.RHO : k.RHO + 3]
    rhod_b = C_bi @ y[k.W_REL : k.W_REL + 3] - np.cross(y[k.OMEGA : k.OMEGA + 3], rho_b)
    return C_tb @ (rho_b - p[k.P_RCB : k.P_RCB + 3]), C_tb @ rhod_b, np.diag(p[k.P_W : k.P_W + 3])


def _c_dot(y, p):
    """dC/dt = 2 (W s) . ds/dt, in tank axes."""
    s, sd, W = _tank_axes(y, p)
    return 2.0 * (W @ s) @ sd


def _lambda_dot_nu(y, p):
    rho_b, rhod_b, c = k.tank_geometry(y, p, 0)
    return k.lambda_dot_nu(y, p, rho_b, rhod_b, k.constraint_gradient(c, p, 0), 0)


def test_the_body_axes_quadric_is_the_tank_axes_ellipsoid():
    """c^T Q c - 1 and 2 Q c (body axes) against s^T W s - 1 and C_tb^T 2 W s (tank axes)."""
    rng = np.random.default_rng(2)
    data = cases.isolated()
    model = _model(data)
    p = model.params
    for _ in range(50):
        y = _random_state(model, rng, on_wall=False)
        y[k.RHO : k.RHO + 3] += rng.normal(0.0, 0.3, 3)
        s, sd, W = _tank_axes(y, p)
        rho_b, rhod_b, c = k.tank_geometry(y, p, 0)
        C_tb = p[k.P_CTB : k.P_CTB + 9].reshape(3, 3)
        assert k.constraint_value(c, p, 0) == pytest.approx(s @ W @ s - 1.0, rel=1e-14, abs=1e-15)
        gradient = C_tb.T @ (2.0 * W @ s)
        np.testing.assert_allclose(k.constraint_gradient(c, p, 0), gradient, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("mode", [k.MODE_FREE, k.MODE_WALL])
def test_lambda_dot_nu_matches_a_finite_difference_of_lambda_nu(mode):
    """d/dt (Lambda nu) = Lambda dnu/dt + (dLambda/dt) nu along the flow.

    The time derivative of Lambda(q) nu along the trajectory is the directional
    derivative along dy/dt, taken by a central difference (error O(h^2)).
    """
    rng = np.random.default_rng(3)
    model = _model()
    p = model.params
    u = np.array([120.0, -40.0, 60.0, 30.0, -20.0, 15.0])
    for _ in range(5):
        y = _random_state(model, rng, on_wall=mode == k.MODE_WALL)
        dy = k.rhs(y, p, u, mode)
        h = 1e-5
        fd = (_c_dot(y + h * dy, p) - _c_dot(y - h * dy, p)) / (2 * h)
        rho_b, rhod_b, c = k.tank_geometry(y, p, 0)
        n_i, lam_w = k.constraint_jacobian(y, p, rho_b, k.constraint_gradient(c, p, 0))
        lambda_nu_dot = k.dot(n_i, dy[k.W_REL : k.W_REL + 3]) + k.dot(lam_w, dy[k.OMEGA : k.OMEGA + 3])
        analytic = _lambda_dot_nu(y, p)
        assert abs(analytic) > 1e-2
        assert fd - lambda_nu_dot == pytest.approx(analytic, rel=1e-7)


def test_constraint_force_holds_the_particle_on_the_wall():
    """On the manifold (C = 0, dC/dt = 0) the constrained acceleration gives d2C/dt2 = 0."""
    rng = np.random.default_rng(5)
    model = _model(cases.isolated(friction=80.0))
    p = model.params
    u = np.array([300.0, 100.0, -50.0, 0.0, 40.0, 0.0])
    for _ in range(5):
        y = _random_state(model, rng, on_wall=True)
        dy = k.rhs(y, p, u, k.MODE_WALL)
        h = 1e-5
        c_ddot = (_c_dot(y + h * dy, p) - _c_dot(y - h * dy, p)) / (2 * h)
        scale = abs(_lambda_dot_nu(y, p))
        assert abs(c_ddot) < 1e-7 * scale


def test_impulse_matches_a_direct_solve_of_the_momentum_balance():
    """Unknowns dv_b, domega, dv_p (9); equations: linear momentum (3), angular momentum
    about the system centre of mass (3), unchanged particle tangential velocity (2), and
    relative normal velocity -e w_n after the impact (1)."""
    rng = np.random.default_rng(11)
    model = _model()
    p = model.params
    mb, mp = p[k.P_MB], p[k.P_MP]
    J = p[k.P_J : k.P_J + 9].reshape(3, 3)
    for e in (0.0, 0.6):
        y = _random_state(model, rng, on_wall=True)
        w_n0, kk, n_i, rho_b, nb = k.normal_velocity_and_mass(y, p, 0)
        k.apply_impulse(y, p, 0, -1.3 / kk)
        w_n, kk, n_i, rho_b, nb = k.normal_velocity_and_mass(y, p, 0)
        n_i, rho_b = np.asarray(n_i), np.asarray(rho_b)
        C = y[k.DCM : k.DCM + 9].reshape(3, 3)
        rho_i = y[k.RHO : k.RHO + 3]
        r_b_rel = -mp / (mb + mp) * rho_i  # bus relative to the system centre of mass
        r_p_rel = mb / (mb + mp) * rho_i
        t1 = np.cross(n_i, [1.0, 0.0, 0.0])
        if np.linalg.norm(t1) < 0.1:
            t1 = np.cross(n_i, [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n_i, t1)
        skew = lambda v: np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])  # noqa: E731
        A = np.zeros((9, 9))
        b = np.zeros(9)
        A[0:3, 0:3], A[0:3, 6:9] = mb * np.eye(3), mp * np.eye(3)
        A[3:6, 0:3] = mb * skew(r_b_rel)
        A[3:6, 3:6] = C.T @ J
        A[3:6, 6:9] = mp * skew(r_p_rel)
        A[6, 6:9], A[7, 6:9] = t1, t2
        # n . (dv_p - dv_b - C^T (domega x rho_b)) = -(1 + e) w_n
        A[8, 0:3] = -n_i
        A[8, 3:6] = n_i @ C.T @ skew(rho_b)  # -(domega x rho_b) = rho_b x domega
        A[8, 6:9] = n_i
        b[8] = -(1.0 + e) * w_n
        dv_b, dom, dv_p = np.split(np.linalg.solve(A, b), 3)

        before = y.copy()
        k.impact(y, p, 0, e)
        v_b_change = y[k.V_BM : k.V_BM + 3] - before[k.V_BM : k.V_BM + 3]
        v_p_change = v_b_change + y[k.W_REL : k.W_REL + 3] - before[k.W_REL : k.W_REL + 3]
        np.testing.assert_allclose(v_b_change, dv_b, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(
            y[k.OMEGA : k.OMEGA + 3] - before[k.OMEGA : k.OMEGA + 3], dom, rtol=1e-10, atol=1e-14
        )
        np.testing.assert_allclose(v_p_change, dv_p, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(linear_momentum(y, p), linear_momentum(before, p), rtol=1e-13)
        np.testing.assert_allclose(angular_momentum(y, p), angular_momentum(before, p), rtol=1e-12)


def test_gravity_difference_matches_exact_rational_arithmetic():
    """g(r + d) - g(r) at 6000 km and a few metres, against a 60-digit decimal computation."""
    import decimal

    decimal.getcontext().prec = 60
    D = decimal.Decimal
    mu = 3.986004418e14
    r = np.array([3.65e6, 5.16e6, 2.19e6])
    for d in (np.array([1.3, -2.2, 0.7]), np.array([1500.0, 300.0, -800.0])):

        def g(x):
            xs = [v if isinstance(v, D) else D(float(v)) for v in x]  # exact
            n = sum(v * v for v in xs).sqrt()
            return [-D(mu) * v / n**3 for v in xs]

        exact = [
            float(a - b)
            for a, b in zip(
                g([D(float(a)) + D(float(b)) for a, b in zip(r, d, strict=True)]), g(r), strict=True
            )
        ]
        np.testing.assert_allclose(k.gravity_difference(mu, r, d), exact, rtol=1e-12)
        naive = np.subtract(k.gravity(mu, r + d), k.gravity(mu, r))
        assert np.max(np.abs(naive - exact)) > np.max(
            np.abs(np.subtract(k.gravity_difference(mu, r, d), exact))
        )
