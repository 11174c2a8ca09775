"""Tank sizing: the ellipsoid semi-axes [a1, a2] of a capsule or sphere tank from its fill ratio.

The engine moves the liquid of a tank as one particle inside an ellipsoid of revolution with
semi-axes [a1, a2] (a1 along tank x, a2 across). Users know the tank's geometry and how full
it is instead. For a fill ratio f (liquid volume / tank volume) the semi-axes are where the
liquid's centroid sits when the tank rests in 1 g with a flat free surface (90 degree contact
angle):

- a1: the tank standing on end (axis vertical), the liquid pooled at one end: the distance
  along the axis from the tank centre to the liquid's centroid;
- a2: the tank lying flat (axis horizontal), the liquid pooled along the side: the distance
  from the axis to the liquid's centroid.

A capsule is a cylinder of radius R and length L closed by two hemispheres (total length
L + 2R); a sphere is L = 0. Everything here is scale-free: lengths in any one unit give
lengths in that unit (docs/model.md, "Tank sizing", has the equations).

Closed forms are used wherever they exist (spherical caps, circular segments); the liquid
height (standing) and depth (lying) that hold a given fill come from `scipy.optimize.brentq`
on those closed-form volumes, and `lying_moment_by_quadrature` / `standing_moment_by_quadrature`
integrate the cross-sections with `scipy.integrate.quad` to check the closed forms.

Numerically, the computation is done with R = 1 (lengths in tank radii) and only for the
less-full half: a tank is symmetric about its mid-plane (standing) and about its axis
(lying), so the empty part at fill f is the mirror image of the liquid at fill 1 - f, and the
whole tank's centroid is its centre; hence a(f) = (1 - f) / f * a(1 - f). This keeps full
relative precision near f = 1, where a -> 0 and computing it as "centre minus centroid"
would cancel.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Literal

from .units import DEGREES, unit_name

TankKind = Literal["capsule", "sphere"]
TANK_KINDS: tuple[str, ...] = ("capsule", "sphere")

# brentq stops when the bracket is below xtol + rtol * |root|. rtol is SciPy's floor (4
# machine epsilons, 8.9e-16; it refuses less); xtol is a negligible fraction of the bracket's
# upper end, which is at most a few times the root, so the root is good to a few ulps at any
# fill, however small. The brackets (from bounds on the volume) are within a factor of a few
# of the root, so brentq needs a handful of iterations; MAXITER is a guard, never reached.
BRENTQ_RTOL = 4.0 * sys.float_info.epsilon
BRENTQ_XTOL_FRACTION = 1e-18
BRENTQ_MAXITER = 200
# quad: relative tolerance near its floor (50 machine epsilons, 1.1e-14). The volume's integrand
# is positive, so it takes no absolute tolerance (tiny depths keep the same relative precision);
# the moment's changes sign past half full, where the moment is small beside its parts, so it
# also stops at QUAD_EPSREL x (the liquid's volume x the tank's extent): the round-off floor.
QUAD_EPSREL = 1e-13
QUAD_LIMIT = 200
# The longest capsule, in radii (L / R): far beyond any tank, and short of the lengths whose
# moments (of order (L/R)^2) would overflow.
MAX_ASPECT_RATIO = 1e6
# Below this angle x - sin(x) is summed as its Taylor series (the difference cancels).
_SERIES_BELOW = 0.5


class SizingInputError(ValueError):
    """An input the sizing cannot take; `field` names it (radius, cylinder_length, fill_ratio, density)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


# ----- closed-form pieces ----------------------------------------------------------------


def _x_minus_sin(x: float) -> float:
    """x - sin(x) without cancellation for small x (a circular segment's area needs it)."""
    if abs(x) >= _SERIES_BELOW:
        return x - math.sin(x)
    term, total, n = x**3 / 6.0, 0.0, 3
    while abs(term) > 1e-18 * abs(total) or total == 0.0:
        total += term
        term *= -(x * x) / ((n + 1) * (n + 2))
        n += 2
        if term == 0.0:
            break
    return total


def circular_segment(R: float, d: float) -> tuple[float, float]:
    """Area of the part of a circle of radius R below a chord at height d above its lowest
    point (0 <= d <= 2R), and the distance of that part's centroid below the circle's centre.

    The lying cylinder's liquid cross-section. Area (theta - sin theta) R^2 / 2 with theta =
    4 asin(sqrt(d / 2R)) the central angle (written so that small depths keep their
    precision); first moment about the centre 2 k^3 / 3, k = sqrt(d (2R - d)) the half chord.
    """
    if not 0.0 < d <= 2.0 * R:
        raise ValueError(f"segment depth {d!r} is not in (0, 2R] for R = {R!r}")
    theta = 4.0 * math.asin(math.sqrt(min(d / (2.0 * R), 1.0)))
    area = 0.5 * R * R * _x_minus_sin(theta)
    k = math.sqrt(d * (2.0 * R - d))
    return area, (2.0 / 3.0) * k**3 / area


def spherical_cap(R: float, h: float) -> tuple[float, float]:
    """Volume of the cap of height h (0 < h <= 2R) cut from a sphere of radius R, and the
    distance from the sphere's centre to the cap's centroid (toward the cap).

    Volume pi h^2 (3R - h) / 3; centroid 3 (2R - h)^2 / (4 (3R - h)) from the centre (3R/8
    for a hemisphere). The first moment is pi k^4 / 4, k^2 = h (2R - h).
    """
    if not 0.0 < h <= 2.0 * R:
        raise ValueError(f"cap height {h!r} is not in (0, 2R] for R = {R!r}")
    volume = math.pi * h * h * (3.0 * R - h) / 3.0
    return volume, 3.0 * (2.0 * R - h) ** 2 / (4.0 * (3.0 * R - h))


def tank_volume(R: float, L: float) -> float:
    """Volume of a capsule (cylinder of radius R and length L, hemispherical ends): pi R^2 (L + 4R/3)."""
    return math.pi * R * R * (L + 4.0 * R / 3.0)


# ----- the standing tank (axis vertical), R = 1 --------------------------------------------


def _standing_volume(h: float, ell: float) -> float:
    """Liquid volume (R = 1) at height h above the bottom pole, 0 <= h <= 2 + ell."""
    hc = min(max(h, 0.0), 1.0)  # in the bottom hemisphere
    hy = min(max(h - 1.0, 0.0), ell)  # in the cylinder
    ht = min(max(h - 1.0 - ell, 0.0), 1.0)  # in the top hemisphere, above its equator
    return math.pi * (hc * hc * (3.0 - hc) / 3.0 + hy + ht - ht**3 / 3.0)


def _standing_moment(h: float, ell: float) -> float:
    """First moment (R = 1) of the liquid at height h about the tank's mid-plane, below it positive."""
    half = 0.5 * ell
    moment = 0.0
    hc = min(max(h, 0.0), 1.0)
    if hc > 0.0:
        v, y = spherical_cap(1.0, hc)  # y below the bottom hemisphere's centre
        moment += v * (half + y)
    hy = min(max(h - 1.0, 0.0), ell)
    moment += math.pi * hy * (half - 0.5 * hy)
    ht = min(max(h - 1.0 - ell, 0.0), 1.0)
    moment -= math.pi * (half * (ht - ht**3 / 3.0) + ht * ht / 2.0 - ht**4 / 4.0)
    return moment


def _standing_height_half(target: float, ell: float) -> float:
    """Height (R = 1) holding `target` volume, for at most half the tank (brentq)."""
    cap = 2.0 * math.pi / 3.0  # the bottom hemisphere
    if target <= cap:
        # in the cap pi h^2 (3 - h) / 3 lies between 2/3 pi h^2 and pi h^2
        lo, hi = 0.999 * math.sqrt(target / math.pi), 1.001 * math.sqrt(1.5 * target / math.pi)
    else:
        lo, hi = 1.0, 1.0 + 0.5 * ell + 1e-6  # linear in the cylinder, up to the mid-plane
    return _root(lambda h: _standing_volume(h, ell) - target, lo, min(hi, 2.0 + ell))


# ----- the lying tank (axis horizontal), R = 1 ---------------------------------------------


def _lying_volume(d: float, ell: float) -> float:
    """Liquid volume (R = 1) at depth d: a cylinder segment plus a sphere (the two ends) cut at d."""
    d = min(max(d, 0.0), 2.0)
    if d == 0.0:
        return 0.0
    area, _ = circular_segment(1.0, d)
    cap, _ = spherical_cap(1.0, d)
    return ell * area + cap


def _lying_moment(d: float, ell: float) -> float:
    """First moment (R = 1) of the lying liquid about the axis, below it positive: 2 k^3/3 per unit
    length of cylinder plus pi k^4 / 4 for the two end caps, k^2 = d (2 - d)."""
    k2 = d * (2.0 - d)
    return ell * (2.0 / 3.0) * k2 * math.sqrt(k2) + math.pi * k2 * k2 / 4.0


def _lying_depth_half(target: float, ell: float) -> float:
    """Depth (R = 1) holding `target` volume, for at most half the tank (brentq).

    For d <= 1 the segment area lies between (4/3) d^1.5 and (4/3) sqrt(2) d^1.5 and the cap
    between (2/3) pi d^2 and pi d^2; the bracket follows from those bounds.
    """
    a_hi, b_hi = ell * (4.0 / 3.0) * math.sqrt(2.0), math.pi
    a_lo, b_lo = ell * (4.0 / 3.0), (2.0 / 3.0) * math.pi
    lo = math.sqrt(target / (2.0 * b_hi))
    hi = math.sqrt(target / b_lo)
    if ell > 0.0:
        lo = min(lo, (target / (2.0 * a_hi)) ** (2.0 / 3.0))
        hi = max(hi, (target / a_lo) ** (2.0 / 3.0))
    return _root(lambda d: _lying_volume(d, ell) - target, 0.999 * lo, min(hi, 1.0 + 1e-6))


def _root(residual, lo: float, hi: float) -> float:
    from scipy.optimize import brentq  # here, not at import: scipy costs every `slosh` command 0.3 s

    return brentq(
        residual,
        lo,
        hi,
        xtol=BRENTQ_XTOL_FRACTION * hi,
        rtol=BRENTQ_RTOL,
        maxiter=BRENTQ_MAXITER,
    )


# ----- public API ----------------------------------------------------------------------------


def _check(R: float, L: float, f: float) -> float:
    """L / R, after refusing what cannot be sized (naming the input)."""
    ell = _check_geometry(R, L)
    if not (math.isfinite(f) and 0.0 < f < 1.0):
        raise SizingInputError(
            "fill_ratio",
            f"fill_ratio must be in (0, 1) (got {f!r}): an empty tank has no liquid to move and a "
            "full one no room to move it (its ellipsoid shrinks to a point)",
        )
    if f < sys.float_info.min:  # subnormal: its volumes lose their precision (a sphere's a1 > R)
        raise SizingInputError(
            "fill_ratio", f"fill_ratio {f!r} is below the smallest normal float ({sys.float_info.min!r})"
        )
    return ell


def _check_geometry(R: float, L: float) -> float:
    """L / R, after refusing a radius or length that cannot be sized (naming it)."""
    if not (math.isfinite(R) and R > 0.0):
        raise SizingInputError("radius", f"radius must be a finite number > 0 (got {R!r})")
    if not (math.isfinite(L) and L >= 0.0):
        raise SizingInputError("cylinder_length", f"cylinder_length must be a finite number >= 0 (got {L!r})")
    if L > MAX_ASPECT_RATIO * R:
        raise SizingInputError(
            "cylinder_length",
            f"cylinder_length / radius = {L / R:.6g} is more than {MAX_ASPECT_RATIO:g}: not a tank",
        )
    volume = tank_volume(R, L)
    if not (math.isfinite(volume) and volume >= sys.float_info.min):
        raise SizingInputError(
            "radius",
            f"the tank volume pi R^2 (L + 4R/3) = {volume!r} is not a normal positive float "
            f"(R = {R!r}, L = {L!r}): give radius and cylinder_length in a unit where it is",
        )
    return L / R


def standing_liquid(R: float, L: float, f: float) -> tuple[float, float]:
    """The tank standing on end: (liquid height above the bottom pole, a1).

    a1 is the distance along the axis from the tank centre to the liquid's centroid. f -> 0
    gives a1 -> L/2 + R (the tank's extreme axial distance), f -> 1 gives a1 -> 0; 0 < f < 1.
    """
    ell = _check(R, L, f)
    g = min(f, 1.0 - f)  # the less-full half; the other half by symmetry
    target = g * tank_volume(1.0, ell)
    h = _standing_height_half(target, ell)
    a = _standing_moment(h, ell) / _standing_volume(h, ell)
    if g != f:
        h, a = (2.0 + ell) - h, (1.0 - f) / f * a
    return h * R, a * R


def lying_liquid(
    R: float, L: float, f: float, method: Literal["closed_form", "quadrature"] = "closed_form"
) -> tuple[float, float]:
    """The tank lying flat: (liquid depth above the lowest point, a2).

    a2 is the distance from the axis to the liquid's centroid. The depth comes from brentq on
    the closed-form volume; the moment from the closed form, or with method="quadrature"
    from `lying_moment_by_quadrature` (volume and moment both integrated), as a check. f -> 0
    gives a2 -> R, f -> 1 gives a2 -> 0; 0 < f < 1.
    """
    ell = _check(R, L, f)
    g = min(f, 1.0 - f)
    target = g * tank_volume(1.0, ell)
    d = _lying_depth_half(target, ell)
    if method == "closed_form":
        a = _lying_moment(d, ell) / _lying_volume(d, ell)
    elif method == "quadrature":
        volume, moment = lying_moment_by_quadrature(1.0, ell, d)
        a = moment / volume
    else:
        raise ValueError(f"method must be 'closed_form' or 'quadrature', not {method!r}")
    if g != f:
        d, a = 2.0 - d, (1.0 - f) / f * a
    return d * R, a * R


def semi_axes(R: float, L: float, f: float) -> tuple[float, float]:
    """(a1, a2) of the ellipsoid the engine moves the particle in, for fill ratio f (0 < f < 1)."""
    return standing_liquid(R, L, f)[1], lying_liquid(R, L, f)[1]


def lying_moment_by_quadrature(R: float, L: float, d: float) -> tuple[float, float]:
    """Volume and first moment about the axis (below it positive) of the lying capsule's liquid
    at depth d, by `quad` over the depth: the horizontal cross-section at height y above the
    lowest point (a rectangle 2w x L and a disk of radius w, w = sqrt(y (2R - y))) times
    (R - y). The check on `circular_segment` and `spherical_cap`."""
    from scipy.integrate import quad

    def area(y: float) -> float:
        w = math.sqrt(max(y * (2.0 * R - y), 0.0))
        return 2.0 * w * L + math.pi * w * w

    options = {"epsrel": QUAD_EPSREL, "limit": QUAD_LIMIT}
    volume, _ = quad(area, 0.0, d, epsabs=0.0, **options)
    moment, _ = quad(lambda y: area(y) * (R - y), 0.0, d, epsabs=QUAD_EPSREL * volume * R, **options)
    return volume, moment


def standing_moment_by_quadrature(R: float, L: float, h: float) -> tuple[float, float]:
    """Volume and first moment about the mid-plane (below it positive) of the standing capsule's
    liquid at height h, by `quad` over the height of the disk cross-sections (a check on the
    closed forms; the kinks where cap meets cylinder are given as break points)."""
    from scipy.integrate import quad

    half = 0.5 * L + R

    def area(z: float) -> float:  # z above the bottom pole
        u = abs(z - half) - 0.5 * L  # beyond the cylinder's end: in a cap
        return math.pi * (R * R - u * u) if u > 0.0 else math.pi * R * R

    kinks = [z for z in (R, R + L) if 0.0 < z < h]
    options = {"epsrel": QUAD_EPSREL, "limit": QUAD_LIMIT, "points": kinks or None}
    volume, _ = quad(area, 0.0, h, epsabs=0.0, **options)
    moment, _ = quad(lambda z: area(z) * (half - z), 0.0, h, epsabs=QUAD_EPSREL * volume * half, **options)
    return volume, moment


@dataclass(frozen=True)
class TankSizing:
    """Every number of one sizing, in the unit system of its inputs (lengths in the radius's unit)."""

    kind: TankKind
    radius: float
    cylinder_length: float  # 0 for a sphere
    fill_ratio: float
    tank_volume: float
    liquid_volume: float
    standing_liquid_height: float  # above the bottom pole, the tank standing on end
    lying_liquid_depth: float  # above the lowest point, the tank lying flat
    a1: float
    a2: float
    density: float | None = None
    mass: float | None = None  # the liquid's: fill x density x volume, or as given

    @property
    def semi_axes(self) -> tuple[float, float]:
        return self.a1, self.a2


def cylinder_length_of(kind: str, cylinder_length: float | None) -> float:
    """L of a tank given as kind plus an optional cylinder length: a capsule needs one, a sphere
    takes none (its L is 0). Refusing instead of defaulting: a capsule without a length is a
    mistake, not a sphere."""
    if kind == "capsule":
        if cylinder_length is None:
            raise SizingInputError("cylinder_length", "a capsule needs cylinder_length (0 makes it a sphere)")
        return cylinder_length
    if kind == "sphere":
        if cylinder_length is not None:
            raise SizingInputError(
                "cylinder_length", "a sphere takes no cylinder_length; use kind 'capsule' for a cylinder"
            )
        return 0.0
    raise SizingInputError("kind", f"kind must be one of {list(TANK_KINDS)}, not {kind!r}")


def fill_from_mass(R: float, L: float, mass: float, density: float) -> float:
    """The fill ratio mass / (density x tank volume); SizingInputError naming density if the
    liquid would not fit (>= 1) or the ratio is not a positive number."""
    _check_geometry(R, L)
    if not (math.isfinite(density) and density > 0.0):
        raise SizingInputError("density", f"density must be a finite number > 0 (got {density!r})")
    held = density * tank_volume(R, L)  # the mass of a full tank
    f = mass / held if held > 0.0 else math.inf
    if not (math.isfinite(f) and 0.0 < f < 1.0):
        raise SizingInputError(
            "density",
            f"particle mass / (density x tank volume) = {mass!r} / ({density!r} x "
            f"{tank_volume(R, L)!r}) = {f:.6g} is not in (0, 1): "
            + ("the liquid does not fit the tank" if f >= 1.0 else "no fill ratio"),
        )
    return f


def size_tank(
    kind: str,
    R: float,
    cylinder_length: float | None,
    f: float,
    density: float | None = None,
    mass: float | None = None,
) -> TankSizing:
    """The sizing of a capsule or sphere at fill ratio f; with a density the liquid's mass is
    f x density x volume unless `mass` gives it (the fill then came from it)."""
    L = cylinder_length_of(kind, cylinder_length)
    if density is not None and not (math.isfinite(density) and density > 0.0):
        raise SizingInputError("density", f"density must be a finite number > 0 (got {density!r})")
    h, a1 = standing_liquid(R, L, f)
    d, a2 = lying_liquid(R, L, f)
    volume = tank_volume(R, L)
    if mass is None and density is not None:
        mass = f * density * volume
        if not (math.isfinite(mass) and mass >= sys.float_info.min):
            raise SizingInputError(
                "density",
                f"fill_ratio x density x tank volume = {f!r} x {density!r} x {volume!r} = {mass!r} is "
                "not a normal positive float: give the numbers in a unit where it is",
            )
    return TankSizing(
        kind=kind,  # type: ignore[arg-type]
        radius=R,
        cylinder_length=L,
        fill_ratio=f,
        tank_volume=volume,
        liquid_volume=f * volume,
        standing_liquid_height=h,
        lying_liquid_depth=d,
        a1=a1,
        a2=a2,
        density=density,
        mass=mass,
    )


# The answer of GET /v1/tank-sizing and `slosh tank-size --json`: each number's quantity kind
# (slosh.scenario.units), in answer order; the dimensionless fill ratio has no unit.
REPORT_KINDS: dict[str, str] = {
    "radius": "length",
    "cylinder_length": "length",
    "fill_ratio": "dimensionless",
    "semi_axes": "length",
    "tank_volume": "volume",
    "liquid_volume": "volume",
    "standing_liquid_height": "length",
    "lying_liquid_depth": "length",
    "density": "density",
    "particle_mass": "mass",
    "locus_worst_miss": "length",
}


def sizing_report(
    kind: str,
    radius: float,
    cylinder_length: float | None,
    fill_ratio: float,
    unit_system: str,
    density: float | None = None,
) -> dict:
    """Every number of one sizing with the unit of each, in `unit_system` (the one the inputs are
    in): the answer of GET /v1/tank-sizing and of `slosh tank-size --json`. SizingInputError
    names a refused input."""
    if unit_system not in ("english", "si"):
        raise SizingInputError("units", f"units must be 'english' or 'si', not {unit_system!r}")
    s = size_tank(kind, radius, cylinder_length, fill_ratio, density)
    from .tank_locus import worst_miss  # imports this module: here, not at the top

    locus = worst_miss(s.radius, s.cylinder_length, s.fill_ratio)
    return {
        "unit_system": unit_system,
        "kind": s.kind,
        "radius": s.radius,
        "cylinder_length": s.cylinder_length,
        "fill_ratio": s.fill_ratio,
        "semi_axes": [s.a1, s.a2],
        "tank_volume": s.tank_volume,
        "liquid_volume": s.liquid_volume,
        "standing_liquid_height": s.standing_liquid_height,
        "lying_liquid_depth": s.lying_liquid_depth,
        "density": s.density,
        "particle_mass": s.mass,
        "locus_worst_miss": None if locus is None else locus[0],
        "locus_worst_miss_tilt": None if locus is None else locus[1],
        "units": {
            **{
                name: unit_name(k, unit_system)  # type: ignore[arg-type]
                for name, k in REPORT_KINDS.items()
                if k != "dimensionless"
            },
            "locus_worst_miss_tilt": DEGREES,
        },
    }
