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
    """Absolute positions and velocities of bus and particle."""
    r_b = y[k.R_M : k.R_M + 3] + y[k.R_BM : k.R_BM + 3]
    v_b = y[k.V_M : k.V_M + 3] + y[k.V_BM : k.V_BM + 3]
    return r_b, v_b, r_b + y[k.RHO : k.RHO + 3], v_b + y[k.W_REL : k.W_REL + 3]


def linear_momentum(y, p) -> np.ndarray:
    r_b, v_b, r_p, v_p = bodies(y, p)
    return p[k.P_MB] * v_b + p[k.P_MP] * v_p


def angular_momentum(y, p) -> np.ndarray:
    """About the system centre of mass, inertial components."""
    mb, mp = p[k.P_MB], p[k.P_MP]
    r_b, v_b, r_p, v_p = bodies(y, p)
    r_c = (mb * r_b + mp * r_p) / (mb + mp)
    v_c = (mb * v_b + mp * v_p) / (mb + mp)
    C = y[k.DCM : k.DCM + 9].reshape(3, 3)
    J = p[k.P_J : k.P_J + 9].reshape(3, 3)
    spin = C.T @ (J @ y[k.OMEGA : k.OMEGA + 3])
    return spin + mb * np.cross(r_b - r_c, v_b - v_c) + mp * np.cross(r_p - r_c, v_p - v_c)


def kinetic_energy(y, p) -> float:
    r_b, v_b, r_p, v_p = bodies(y, p)
    om = y[k.OMEGA : k.OMEGA + 3]
    J = p[k.P_J : k.P_J + 9].reshape(3, 3)
    return 0.5 * p[k.P_MB] * v_b @ v_b + 0.5 * om @ J @ om + 0.5 * p[k.P_MP] * v_p @ v_p
