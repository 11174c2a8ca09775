"""Monte Carlo dispersions: the design matrix, the draws, and how a draw changes a scenario.

Reproducible by construction. Every draw is a function of the request alone (the master
seed, the design, the number of samples and the variables); nothing depends on time,
on workers or on the order runs are computed in. The steps:

1. The design: for each variable, `width` numbers in (0, 1) per sample (3 for a rotation
   or a ball, 1 otherwise), a `samples x width` block of uniforms.
   - `random` and `lhs`: each variable's block comes from its own stream,
     `numpy.random.SeedSequence(seed, spawn_key=(VARIABLE_STREAM, *name_words(name)))`
     (the name's SHA-256, as four 32-bit words: two names never share a stream);
     for `lhs` that stream seeds a `scipy.stats.qmc.LatinHypercube` of the block's
     width. A Latin hypercube of several variables is one whose columns are independent
     stratified permutations, so the blocks together are one. Guarantee: a variable's
     draws depend only on the seed, the design, the number of samples, its name and
     its distribution; adding, removing or reordering other variables changes nothing
     of them.
   - `sobol` and `halton`: one scrambled `scipy.stats.qmc` sequence whose dimensions
     are the variables' columns in request order (seeded from
     `SeedSequence(seed, spawn_key=(DESIGN_STREAM, 0))`). Low discrepancy is a property of
     the whole point set, so here any change to the variables changes every column.
     Sobol points keep their balance only for a power-of-two number of samples.
   Uniforms are kept inside [2**-53, 1 - 2**-53], so that no inverse CDF is infinite.
2. The draws: each column goes through its distribution's inverse CDF (`scipy.stats`):
   uniform, norm, truncnorm, lognorm, a discrete distribution for `choice`; a rotation's
   three columns become a rotation vector with independent N(0, std_deg) components
   (its angle is their Euclidean norm); a ball's become a point uniform by volume in a
   slab of the unit ball (inverse CDF of its axial coordinate, then a disc).
3. Applying a draw x at a path whose value is v: `set` (x), `add` (v + x), `scale` (v * x);
   a rotation R composes: R v for a vector, R M for a matrix (a DCM such as the attitude
   or a tank orientation, rotated in the frame it maps into), and for a thruster (an
   object with force and torque) it tilts the thrust about its point of application.

There is no other randomness: the engine is deterministic. A future per-run stream (a
random disturbance in a run) is reserved as `SeedSequence(seed, spawn_key=(run_index,))`;
every stream above has a spawn key of two or more entries, and SeedSequence mixes the
whole key, so none of them is a per-run stream.

The draws are the same bit for bit for the same request on the same versions of NumPy
and SciPy (their generators, `qmc` engines and inverse CDFs make them).
"""

from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from slosh.scenario import UnitSystem
from slosh.scenario.fields import field_unit

from .dispersion_models import (
    Ball,
    Choice,
    Dispersions,
    LogNormal,
    Normal,
    Rotation,
    TruncNormal,
    Uniform,
    Variable,
)

# spawn_key heads of the streams a request's seed feeds (module docstring).
VARIABLE_STREAM = 1
DESIGN_STREAM = 2
VERIFY_STREAM = 3
# Uniforms are kept this far inside (0, 1).
_U_EPS = 2.0**-53


def width(variable: Variable) -> int:
    """How many uniforms one draw of this variable takes."""
    return 3 if isinstance(variable.distribution, (Rotation, Ball)) else 1


def _stream(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def name_words(name: str) -> tuple[int, ...]:
    """A variable's name as four 32-bit words of its SHA-256 (its stream's spawn key)."""
    digest = hashlib.sha256(name.encode()).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def variable_stream(seed: int, name: str) -> np.random.Generator:
    return _stream(seed, VARIABLE_STREAM, *name_words(name))


def design(dispersions: Dispersions) -> dict[str, np.ndarray]:
    """Each variable's (samples, width) block of uniforms in (0, 1)."""
    n = dispersions.samples
    blocks: dict[str, np.ndarray] = {}
    if dispersions.design in ("random", "lhs"):
        from scipy.stats import qmc

        for v in dispersions.variables:
            rng = variable_stream(dispersions.seed, v.name)
            if dispersions.design == "random":
                blocks[v.name] = rng.random((n, width(v)))
            else:
                blocks[v.name] = qmc.LatinHypercube(d=width(v), rng=rng).random(n)
    else:
        from scipy.stats import qmc

        widths = [width(v) for v in dispersions.variables]
        rng = _stream(dispersions.seed, DESIGN_STREAM, 0)
        kind = qmc.Sobol if dispersions.design == "sobol" else qmc.Halton
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # Sobol's "n is not a power of 2"
            points = kind(d=sum(widths), scramble=True, rng=rng).random(n)
        start = 0
        for v, w in zip(dispersions.variables, widths, strict=True):
            blocks[v.name] = points[:, start : start + w]
            start += w
    return {name: np.clip(block, _U_EPS, 1.0 - _U_EPS) for name, block in blocks.items()}


def quantiles(variable: Variable, u: np.ndarray) -> list[Any]:
    """The draws of one variable for its (samples, width) uniforms: its inverse CDF."""
    from scipy import stats

    d = variable.distribution
    col = u[:, 0]
    if isinstance(d, Uniform):
        return stats.uniform(loc=d.low, scale=d.high - d.low).ppf(col).tolist()
    if isinstance(d, Normal):
        return stats.norm(loc=d.mean, scale=d.std).ppf(col).tolist()
    if isinstance(d, TruncNormal):
        a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std
        x = stats.truncnorm(a, b, loc=d.mean, scale=d.std).ppf(col)
        return np.clip(x, d.low, d.high).tolist()
    if isinstance(d, LogNormal):
        return stats.lognorm(s=d.sigma, scale=d.median).ppf(col).tolist()
    if isinstance(d, Choice):
        weights = np.asarray(d.weights if d.weights is not None else [1.0] * len(d.values), dtype=float)
        weights = weights / weights.max()  # (no overflow in the sum of weights near 1e308)
        picks = stats.rv_discrete(values=(np.arange(len(d.values)), weights / weights.sum())).ppf(col)
        return [d.values[int(k)] for k in picks]
    if isinstance(d, Rotation):
        return (stats.norm(scale=d.std_deg).ppf(u)).tolist()  # rotation vectors, degrees
    if isinstance(d, Ball):
        return _ball_points(d, u).tolist()
    raise TypeError(f"unknown distribution {d!r}")  # pragma: no cover - the models list every kind


def _ball_points(d: Ball, u: np.ndarray) -> np.ndarray:
    """Points uniform by volume in the unit ball's slab x_low <= x <= x_high.

    The axial coordinate has density proportional to the disc area 1 - x^2; its CDF
    G(x) - G(x_low), G(x) = x - x^3/3, is inverted with scipy.optimize.brentq (it is
    increasing on [-1, 1]); then a point uniform in the disc of radius sqrt(1 - x^2)
    (radius sqrt(u) times it, angle 2 pi u).
    """
    from scipy.optimize import brentq

    def g(x: float) -> float:
        return x - x**3 / 3.0

    lo, hi = g(d.x_low), g(d.x_high)
    out = np.empty((len(u), 3))
    for i, (ux, ur, ua) in enumerate(u):
        target = lo + ux * (hi - lo)
        x = brentq(lambda s, t=target: g(s) - t, d.x_low, d.x_high, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        rho = math.sqrt(max(0.0, 1.0 - x * x)) * math.sqrt(ur)
        angle = 2.0 * math.pi * ua
        out[i] = (x, rho * math.cos(angle), rho * math.sin(angle))
    return out


def rotation_matrix(rotvec_deg: list[float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation as ScipyRotation

    return ScipyRotation.from_rotvec(rotvec_deg, degrees=True).as_matrix()


def record(variable: Variable, draw: Any) -> Any:
    """How a draw appears in the run's `sample`: a rotation as its angle and axis."""
    if isinstance(variable.distribution, Rotation):
        vec = np.asarray(draw, dtype=float)
        angle = float(np.linalg.norm(vec))
        axis = (vec / angle).tolist() if angle > 0 else [1.0, 0.0, 0.0]
        return {"angle_deg": angle, "axis": axis}
    return draw


class DrawError(ValueError):
    """A draw that cannot be applied at its path (the message says why)."""


def _is_vector(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v)


def _is_matrix(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 3 and all(_is_vector(row) for row in v)


def _tilted_thruster(thruster: dict, r: np.ndarray) -> dict:
    """A thruster tilted by R about its point of application.

    Its torque about b is tau = p x F + c, p the point of its line of action nearest b
    (p = F x tau / |F|^2) and c a couple along F; tilting the thrust keeps p: F' = R F,
    tau' = p x F' + R c. A pure couple (F = 0) has its axis rotated: tau' = R tau.
    """
    force = np.asarray(thruster["force"], dtype=float)
    torque = np.asarray(thruster["torque"], dtype=float)
    f2 = float(force @ force)
    if f2 == 0.0:
        return {**thruster, "torque": (r @ torque).tolist()}
    point = np.cross(force, torque) / f2
    couple = torque - np.cross(point, force)
    new_force = r @ force
    return {
        **thruster,
        "force": new_force.tolist(),
        "torque": (np.cross(point, new_force) + r @ couple).tolist(),
    }


def apply(variable: Variable, current: Any, draw: Any) -> Any:
    """The new value at the variable's path, from its value there and the draw."""
    mode = variable.effective_mode
    if mode == "compose":
        r = rotation_matrix(draw)
        if _is_matrix(current):
            return (r @ np.asarray(current, dtype=float)).tolist()
        if _is_vector(current):
            return (r @ np.asarray(current, dtype=float)).tolist()
        if (
            isinstance(current, dict)
            and _is_vector(current.get("force"))
            and _is_vector(current.get("torque"))
        ):
            return _tilted_thruster(current, r)
        raise DrawError(
            "a rotation needs a 3-vector, a 3x3 matrix or a thruster (force and torque) at its path"
        )
    if isinstance(variable.distribution, Ball):
        if not _is_vector(current):
            raise DrawError(
                "a ball draw needs a 3-vector at its path (e.g. a particle's position_normalized)"
            )
        return draw if mode == "set" else _combine(mode, current, draw)
    if mode == "set":
        return draw
    return _combine(mode, current, draw)


def _combine(mode: str, current: Any, draw: Any) -> Any:
    if isinstance(current, bool) or not isinstance(current, (int, float, list)):
        raise DrawError(f"mode {mode!r} needs a number or a vector at its path")
    if isinstance(current, list):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in current):
            raise DrawError(f"mode {mode!r} needs numbers at its path")
        if isinstance(draw, list):
            pairs = zip(current, draw, strict=True)
            return [c + x if mode == "add" else c * x for c, x in pairs]
        return [c + draw if mode == "add" else c * draw for c in current]
    return current + draw if mode == "add" else current * draw


@dataclass
class Draws:
    """Every variable's draws, sample by sample: `values[name][s]` is what sample s applies."""

    variables: list[Variable]
    values: dict[str, list[Any]]

    @property
    def samples(self) -> int:
        return len(next(iter(self.values.values()))) if self.values else 0

    def sample(self, s: int) -> dict[str, Any]:
        """The run record of sample s: `{name: value}`, rotations as {angle_deg, axis}."""
        return {v.name: record(v, self.values[v.name][s]) for v in self.variables}


def draw(dispersions: Dispersions) -> Draws:
    """All the draws of a request (module docstring)."""
    blocks = design(dispersions)
    return Draws(
        variables=list(dispersions.variables),
        values={v.name: quantiles(v, blocks[v.name]) for v in dispersions.variables},
    )


def variable_unit(variable: Variable, system: UnitSystem) -> str | None:
    """The unit of a drawn value as runs and exports report it: a rotation's angle in deg,
    a scale factor or a ball point (fractions of the semi-axes) none, else the unit of the
    field the value sets or adds to (slosh.scenario.fields)."""
    if variable.distribution.kind == "rotation":
        return "deg"
    if variable.distribution.kind == "ball" or variable.effective_mode == "scale":
        return None
    return field_unit(variable.path, system)


def variables_meta(dispersions: Dispersions | None, system: UnitSystem) -> list[dict]:
    """What the store keeps of the variables (sensitivity, filters and exports read it);
    `system` is the sweep's unit system, for each value's unit."""
    if dispersions is None:
        return []
    return [
        {
            "name": v.name,
            "path": v.path,
            "kind": v.distribution.kind,
            "mode": v.effective_mode,
            "unit": variable_unit(v, system),
            "distribution": v.distribution.model_dump(mode="json"),
        }
        for v in dispersions.variables
    ]
