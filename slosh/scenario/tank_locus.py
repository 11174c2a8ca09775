"""Where the liquid's centroid lies as the tank tilts, against the ellipsoid the engine uses.

Tank sizing (tank_sizing.py) places the ellipsoid [a1, a2] through two points of the
centroid locus: the liquid pooled at the end of a standing tank (a1, tilt 0) and along
the side of a lying one (a2, tilt 90°). In between, the liquid under a gravity direction
at `tilt` from the tank's axis fills the capsule below a plane normal to it, and its
centroid traces the true locus. This module computes that locus and how far it lies from
an ellipsoid, and fits the ellipsoid to it by least squares (docs/model.md, "The centroid
locus").

Coordinates: x along the tank axis, y across it in the plane of the tilt; the liquid lies
where x cos(tilt) + y sin(tilt) <= c, so that at tilt 0 it pools at the -x end. Lengths
are in the radius's unit.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.integrate import IntegrationWarning, quad
from scipy.optimize import brentq, least_squares

from .tank_sizing import semi_axes, tank_volume

# Tilts the locus is sampled at (degrees): 0 and 90 are the sizing's own points.
LOCUS_TILTS_DEG = tuple(float(t) for t in np.linspace(0.0, 90.0, 19))
# The fills the locus is computed for: nearer empty or full the liquid (or the void) is a
# film thinner than the quadratures resolve against the tank, and the miss is not reported.
LOCUS_FILLS = (1e-5, 1.0 - 1e-5)  # the sphere test holds at both ends (1e-8 of R)
QUAD_EPSREL = 1e-11
QUAD_LIMIT = 400
BRENTQ_RTOL = 1e-13


def _slice_radius(x: float, R: float, L: float) -> float:
    """Radius of the capsule's cross-section at axial position x (|x| <= L/2 + R)."""
    u = abs(x) - 0.5 * L
    return R if u <= 0.0 else math.sqrt(max(R * R - u * u, 0.0))


def _slice(r: float, y_top: float) -> tuple[float, float]:
    """(area, first moment in y) of the disk of radius r below the chord y = y_top."""
    if r <= 0.0 or y_top <= -r:
        return 0.0, 0.0
    if y_top >= r:
        return math.pi * r * r, 0.0
    k = math.sqrt(r * r - y_top * y_top)  # half chord
    area = r * r * math.acos(-y_top / r) + y_top * k  # the segment below the chord
    return area, -(2.0 / 3.0) * k**3


def _liquid(R: float, L: float, tilt: float, c: float) -> tuple[float, float, float]:
    """(volume, x moment, y moment) of the capsule's part below the plane, for 0 < tilt <= pi/2."""
    cos_t, sin_t = math.cos(tilt), math.sin(tilt)
    half = 0.5 * L + R

    def part(x: float) -> tuple[float, float]:
        return _slice(_slice_radius(x, R, L), (c - x * cos_t) / sin_t)

    points = [p for p in (-0.5 * L, 0.5 * L) if -half < p < half]
    options = {"epsrel": QUAD_EPSREL, "limit": QUAD_LIMIT, "points": points or None}
    with warnings.catch_warnings():
        # QUAD_EPSREL asks more than round-off gives where the liquid is a film (near the
        # fills' limits); what the answer is worth there is what the sphere test measures
        warnings.simplefilter("ignore", IntegrationWarning)
        volume = quad(lambda x: part(x)[0], -half, half, epsabs=0.0, **options)[0]
        # the moments to an absolute tolerance of their scale: either can be near 0 (a sphere's x)
        scale = QUAD_EPSREL * max(volume, 1e-300) * half
        x_moment = quad(lambda x: x * part(x)[0], -half, half, epsabs=scale, **options)[0]
        y_moment = quad(lambda x: part(x)[1], -half, half, epsabs=scale, **options)[0]
    return volume, x_moment, y_moment


def centroid(R: float, L: float, f: float, tilt_deg: float) -> tuple[float, float]:
    """(|x|, |y|) of the liquid's centroid at fill f with gravity `tilt_deg` from the axis.

    0 and 90 degrees give the sizing's (a1, 0) and (0, a2); between them the plane's height
    is found by brentq on the volume, integrated slice by slice along the axis.
    """
    a1, a2 = semi_axes(R, L, f)
    if tilt_deg <= 0.0:
        return a1, 0.0
    if tilt_deg >= 90.0:
        return 0.0, a2
    tilt = math.radians(tilt_deg)
    support = 0.5 * L * math.cos(tilt) + R  # the highest point of the tank along the plane normal
    target = f * tank_volume(R, L)
    c = brentq(
        lambda c: _liquid(R, L, tilt, c)[0] - target, -support, support, rtol=BRENTQ_RTOL, xtol=1e-15 * R
    )
    volume, x_moment, y_moment = _liquid(R, L, tilt, c)
    return abs(x_moment / volume), abs(y_moment / volume)


def rest_point(a1: float, a2: float, tilt_deg: float) -> tuple[float, float]:
    """Where the ellipse [a1, a2] holds the particle at rest under gravity `tilt_deg` from the
    axis: the point whose outward normal is the gravity direction (|x|, |y|)."""
    c, s = math.cos(math.radians(tilt_deg)), math.sin(math.radians(tilt_deg))
    n = math.sqrt((a1 * c) ** 2 + (a2 * s) ** 2)
    return a1 * a1 * c / n, a2 * a2 * s / n


def misses(points: np.ndarray, a1: float, a2: float, tilts_deg=LOCUS_TILTS_DEG) -> np.ndarray:
    """The distance, at each tilt, from the liquid's centroid to the ellipse's rest point."""
    return np.array(
        [math.dist(tuple(p), rest_point(a1, a2, t)) for p, t in zip(points, tilts_deg, strict=True)]
    )


def locus(R: float, L: float, f: float, tilts_deg=LOCUS_TILTS_DEG) -> np.ndarray:
    """The centroid (|x|, |y|) at each tilt, one row each."""
    return np.array([centroid(R, L, f, t) for t in tilts_deg])


def fitted_semi_axes(
    points: np.ndarray, start: tuple[float, float], tilts_deg=LOCUS_TILTS_DEG
) -> tuple[float, float]:
    """The [a1, a2] whose rest points lie nearest the centroids, in the least-squares sense."""

    def residuals(a: np.ndarray) -> np.ndarray:
        rest = np.array([rest_point(a[0], a[1], t) for t in tilts_deg])
        return (rest - points).ravel()

    start = np.asarray(start, dtype=float)
    fit = least_squares(residuals, x0=start, bounds=(1e-6 * start.min(), np.inf), xtol=1e-12)
    return float(fit.x[0]), float(fit.x[1])


def _unit_locus(R: float, L: float, f: float) -> tuple[np.ndarray, float, float] | None:
    """(the locus, a1, a2) for R = 1 (the locus is similar at every size); None outside LOCUS_FILLS."""
    if not LOCUS_FILLS[0] <= f <= LOCUS_FILLS[1]:
        return None
    ell = L / R
    a1, a2 = semi_axes(1.0, ell, f)
    return locus(1.0, ell, f), a1, a2


def worst_miss(R: float, L: float, f: float) -> tuple[float, float] | None:
    """(the sizing ellipsoid's largest miss of the locus, in R's unit; its tilt, degrees) over
    LOCUS_TILTS_DEG: what a sizing answer reports. None for a fill outside LOCUS_FILLS."""
    unit = _unit_locus(R, L, f)
    if unit is None:
        return None
    miss = misses(*unit)
    return R * float(miss.max()), LOCUS_TILTS_DEG[int(miss.argmax())]


def locus_report(R: float, L: float, f: float) -> dict | None:
    """`worst_miss`, and the least-squares ellipsoid with its worst miss (lengths in R's
    unit; docs/model.md's table); None for a fill outside LOCUS_FILLS."""
    unit = _unit_locus(R, L, f)
    if unit is None:
        return None
    points, a1, a2 = unit
    miss = misses(points, a1, a2)
    fit = fitted_semi_axes(points, (a1, a2))
    fit_miss = misses(points, *fit)
    return {
        "worst_miss": R * float(miss.max()),
        "worst_miss_tilt_deg": LOCUS_TILTS_DEG[int(miss.argmax())],
        "fitted_semi_axes": [R * fit[0], R * fit[1]],
        "fitted_worst_miss": R * float(fit_miss.max()),
        "fitted_worst_miss_tilt_deg": LOCUS_TILTS_DEG[int(fit_miss.argmax())],
    }
