"""Whole-system quantities computed from raw states, independently of the engine's own."""

from __future__ import annotations

import numpy as np

from slosh.engine import ENGINES
from slosh.engine import _kernels as k
from slosh.engine._driver import run_hybrid
from slosh.engine._model import build_model
from slosh.scenario import DEFAULT_RTOL, Scenario


def raw_run(data: dict, engine: str = "reference"):
    model = build_model(Scenario.model_validate(data), default_rtol=DEFAULT_RTOL[engine])
    return model, run_hybrid(model, ENGINES[engine], history=True)


def states(raw) -> tuple[np.ndarray, np.ndarray]:
    t = np.concatenate(raw.rows_t)
    Y = np.concatenate(raw.rows_y)
    order = np.argsort(t, kind="stable")
    return t[order], Y[order]


def bodies(y: np.ndarray, p: np.ndarray):
    """Absolute positions and velocities of the bus and of tank 0's particle."""
    r_b, v_b, particles = all_bodies(y, p)
    r_p, v_p, _ = particles[0]
    return r_b, v_b, r_p, v_p


def all_bodies(y: np.ndarray, p: np.ndarray):
    """(r_b, v_b, [(r_p, v_p, m_P) for each particle]): absolute positions and velocities."""
    r_b = y[k.R_M : k.R_M + 3] + y[k.R_BM : k.R_BM + 3]
    v_b = y[k.V_M : k.V_M + 3] + y[k.V_BM : k.V_BM + 3]
    particles = []
    for i in range(max(int(p[k.P_N_TANKS]), 1)):
        ys = k.tank_state(i)
        particles.append((r_b + y[ys : ys + 3], v_b + y[ys + 3 : ys + 6], p[k.tank_param(i) + k.T_MP]))
    return r_b, v_b, particles


def linear_momentum(y, p) -> np.ndarray:
    r_b, v_b, particles = all_bodies(y, p)
    return p[k.P_MB] * v_b + sum(m * v for _, v, m in particles)


def angular_momentum(y, p) -> np.ndarray:
    """About the system centre of mass, inertial components."""
    mb = p[k.P_MB]
    r_b, v_b, particles = all_bodies(y, p)
    total = mb + sum(m for _, _, m in particles)
    r_c = (mb * r_b + sum(m * r for r, _, m in particles)) / total
    v_c = (mb * v_b + sum(m * v for _, v, m in particles)) / total
    C = y[k.DCM : k.DCM + 9].reshape(3, 3)
    J = p[k.P_J : k.P_J + 9].reshape(3, 3)
    spin = C.T @ (J @ y[k.OMEGA : k.OMEGA + 3])
    H = spin + mb * np.cross(r_b - r_c, v_b - v_c)
    for r, v, m in particles:
        H = H + m * np.cross(r - r_c, v - v_c)
    return H


def kinetic_energy(y, p) -> float:
    r_b, v_b, particles = all_bodies(y, p)
    om = y[k.OMEGA : k.OMEGA + 3]
    J = p[k.P_J : k.P_J + 9].reshape(3, 3)
    return 0.5 * p[k.P_MB] * v_b @ v_b + 0.5 * om @ J @ om + sum(0.5 * m * v @ v for _, v, m in particles)


def friction_dissipated(y, p) -> float:
    """The energy friction took in all the tanks so far."""
    return sum(y[k.tank_state(i) + 6] for i in range(max(int(p[k.P_N_TANKS]), 1)))
