"""Does the Apollo fill table come from one tank? Fit a capsule (and a sphere) to it.

The Apollo case (docs/apollo.md, "Fill levels"; `slosh.presets.apollo.FILL_LEVELS`) gives one
particle for all the residual oxidizer and fuel at three fill levels, (m_P lbm, a1 ft, a2 ft).
If those semi-axes were made the way `slosh.scenario.tank_sizing` makes them (the liquid's
centroid in 1 g, flat surface, tank standing and lying), one capsule of radius R and cylinder
length L and one density rho would reproduce all three rows, with fill_i = m_i / (rho V(R, L)).
This fits R, L, rho by `scipy.optimize.least_squares` on the six residuals (a1 and a2 of each
row, ft) and prints the fit, the residual of each row and what the fitted numbers imply, under
several hypotheses:

- capsule, one free density (the test of "one tank, one geometry, one density");
- capsule, the density fixed at N2O4's, Aerozine-50's, or their mixture's at the two-tank
  preset's oxidizer/fuel masses (850 / 370 lbm; the densities are that preset's assumed ones);
- sphere (L = 0), one free density;
- capsule with each row's fill free (not tied to its mass): whether the (a1, a2) pairs fit one
  capsule at all, whatever the masses.

The table's numbers are rounded to 0.01 ft, so a residual up to 0.005 ft (RMS about 0.003 ft)
is rounding; more is the model. Each residual printed is fit minus table.

    .venv/bin/python bench/apollo_tank_fit.py
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from slosh.presets.apollo import FILL_LEVELS, TWO_TANK_PROPELLANTS
from slosh.scenario import tank_sizing as ts

ROWS = list(FILL_LEVELS.values())  # (m_P lbm, a1 ft, a2 ft)
MASS = np.array([m for m, _, _ in ROWS])
AXES = np.array([[a1, a2] for _, a1, a2 in ROWS])
ROUNDING = 0.005  # ft: half the table's last digit
(M_OX, N2O4, _), (M_FUEL, A50, _) = TWO_TANK_PROPELLANTS.values()  # lbm, lbm/ft^3 (assumed)
OF_RATIO = M_OX / M_FUEL  # the oxidizer / fuel mass ratio of the residuals, 2.30
MIXTURE = (1.0 + OF_RATIO) / (OF_RATIO / N2O4 + 1.0 / A50)  # one lbm of the mix over its volume
TOL = {"xtol": 1e-14, "ftol": 1e-14, "gtol": 1e-14}
STARTS = [(2.0, 8.0, 60.0), (3.0, 5.0, 30.0), (1.5, 12.0, 120.0), (4.0, 2.0, 90.0)]  # R ft, L ft, rho


def _axes(R: float, L: float, fills) -> np.ndarray:
    return np.array([ts.semi_axes(R, L, float(f)) for f in fills])


def _tied(R: float, L: float, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (ft) and fills of a capsule holding the table's masses at density rho."""
    fills = MASS / (rho * ts.tank_volume(R, L))
    if np.any(fills >= 1.0):  # the liquid does not fit: a large residual, growing with the overfill
        return np.full(6, 10.0 * float(fills.max())), fills
    return (_axes(R, L, fills) - AXES).ravel(), fills


def _fit(residual, starts) -> least_squares:
    fits = [least_squares(residual, np.log(s), **TOL) for s in starts]
    return min(fits, key=lambda r: r.cost)


def _spread(fit, n_free: int) -> np.ndarray:
    """1-sigma relative spread of the (log) parameters, from the Jacobian and the residual."""
    dof = max(fit.fun.size - n_free, 1)
    s2 = 2.0 * fit.cost / dof
    try:
        cov = s2 * np.linalg.inv(fit.jac.T @ fit.jac)
    except np.linalg.LinAlgError:
        return np.full(n_free, math.inf)
    return np.sqrt(np.diag(cov))


def report(
    title: str, R: float, L: float, fills, residuals: np.ndarray, rho: float | None, spread=None
) -> dict:
    rms = float(np.sqrt(np.mean(residuals**2)))
    worst = float(np.max(np.abs(residuals)))
    print(f"\n{title}")
    what = f"  R = {R:.4f} ft, L = {L:.4f} ft (tank {L + 2 * R:.3f} ft long, {2 * R:.3f} ft across)"
    if spread is not None:
        what += "  [1-sigma of R, L, rho: " + ", ".join(f"{100 * s:.1f} %" for s in spread) + "]"
    print(what)
    volume = ts.tank_volume(R, L)
    print(f"  volume {volume:.3f} ft^3" + (f", density {rho:.2f} lbm/ft^3" if rho is not None else ""))
    print("  row   m_P lbm   fill     a1 table  a1 fit   resid    a2 table  a2 fit   resid")
    fitted = AXES + residuals.reshape(3, 2)
    for i, (label, (m, a1, a2)) in enumerate(FILL_LEVELS.items()):
        r1, r2 = residuals[2 * i], residuals[2 * i + 1]
        print(
            f"  {label:>3}  {m:8.0f}  {fills[i]:7.4f}  {a1:8.2f}  {fitted[i, 0]:7.4f}  {r1:+7.4f}"
            f"  {a2:8.2f}  {fitted[i, 1]:7.4f}  {r2:+7.4f}"
        )
    if rho is None:
        print(
            "  implied density per row (m_P / (fill V)): "
            + ", ".join(f"{m / (f * volume):.2f}" for m, f in zip(MASS, fills, strict=True))
            + " lbm/ft^3"
        )
    print(
        f"  RMS residual {rms:.4f} ft, largest {worst:.4f} ft ({worst / ROUNDING:.1f} x the table's rounding)"
    )
    return {"title": title, "rms": rms, "worst": worst}


def main() -> None:
    print("Apollo fill table (docs/apollo.md): one particle, oxidizer and fuel together")
    for label, (m, a1, a2) in FILL_LEVELS.items():
        print(
            f"  fill {label}: m_P = {m:6.0f} lbm, a1 = {a1:.2f} ft, a2 = {a2:.2f} ft, a1/a2 = {a1 / a2:.3f}"
        )
    results = []

    free = _fit(lambda p: _tied(*np.exp(p))[0], STARTS)
    R, L, rho = np.exp(free.x)
    residuals, fills = _tied(R, L, rho)
    results.append(report("capsule, one free density", R, L, fills, residuals, rho, _spread(free, 3)))

    for name, fixed in (("N2O4", N2O4), ("Aerozine-50", A50), (f"mixture at O/F {OF_RATIO:g}", MIXTURE)):
        fit = _fit(lambda p, rho=fixed: _tied(*np.exp(p), rho)[0], [s[:2] for s in STARTS])
        R, L = np.exp(fit.x)
        residuals, fills = _tied(R, L, fixed)
        results.append(
            report(f"capsule, density fixed at {name} ({fixed:.1f} lbm/ft^3)", R, L, fills, residuals, fixed)
        )

    def sphere(p):
        R, rho = np.exp(p)
        return _tied(R, 0.0, rho)[0]

    fit = _fit(sphere, [(s[0] + s[1] / 2, s[2]) for s in STARTS])
    R, rho = np.exp(fit.x)
    residuals, fills = _tied(R, 0.0, rho)
    results.append(report("sphere, one free density", R, 0.0, fills, residuals, rho))

    def untied(p):
        R, L = np.exp(p[:2])
        fills = 1.0 / (1.0 + np.exp(-p[2:]))
        return (_axes(R, L, fills) - AXES).ravel()

    starts = [np.r_[np.log(s[:2]), g] for s in STARTS for g in ([-2.0, -1.5, -0.5], [-1.0, -0.5, 0.3])]
    fit = min((least_squares(untied, x0, **TOL) for x0 in starts), key=lambda r: r.cost)
    R, L = np.exp(fit.x[:2])
    fills = 1.0 / (1.0 + np.exp(-fit.x[2:]))
    results.append(report("capsule, each row's fill free (not tied to its mass)", R, L, fills, fit.fun, None))

    print("\nsummary (RMS and largest residual, ft; rounding alone: RMS ~0.003, largest 0.005)")
    for r in results:
        print(f"  {r['rms']:.4f}  {r['worst']:.4f}  {r['title']}")


if __name__ == "__main__":
    main()
