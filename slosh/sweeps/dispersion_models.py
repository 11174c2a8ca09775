"""The Monte Carlo parts of a sweep request: `dispersions`, `stop_when` and `verify`.

Validated once with pydantic, like the rest of the request (models.py); what they mean is
in dispersions.py (sampling), stopping.py (the stop rule) and verification.py.
"""

from __future__ import annotations

from typing import Annotated, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, JsonValue, ValidationInfo, field_validator, model_validator

from slosh.scenario.units import with_unit, with_unit_phrase

from .intervals import CONFIDENCES, DEFAULT_CONFIDENCE, DEFAULT_METHOD, METHODS

# The most variables one request may disperse, and the most samples it may draw (the
# sweep's run limit, SLOSH_MAX_RUNS_PER_SWEEP, bounds samples x grid cells as well).
MAX_VARIABLES = 64
MAX_SAMPLES = 1_000_000
# A variable's name: it is a key of every run's `sample` and of `sample.NAME` filters.
VARIABLE_NAME = r"^[A-Za-z_][A-Za-z0-9_\-]*$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# The unit of a draw, and of the parameters that are on its scale: the scenario's unit of
# the value it changes (slosh.scenario.units), or none when it multiplies that value.
_DRAW_UNIT = (
    "that of the scenario's value at the variable's path (mode 'set' or 'add'), dimensionless (mode 'scale')"
)


def _on_draw_scale(description: str) -> str:
    return with_unit_phrase(_DRAW_UNIT, description)


class Uniform(_Strict):
    """Uniform between low and high."""

    kind: Literal["uniform"] = Field(description="The distribution's name.")
    low: float = Field(description=_on_draw_scale("Lower end."))
    high: float = Field(description=_on_draw_scale("Upper end; above `low`."))

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if not self.high > self.low:
            raise ValueError("uniform needs high > low")
        return self


class Normal(_Strict):
    """Normal (Gaussian) with this mean and standard deviation."""

    kind: Literal["normal"] = Field(description="The distribution's name.")
    mean: float = Field(description=_on_draw_scale("Mean."))
    std: float = Field(gt=0.0, description=_on_draw_scale("Standard deviation."))


class TruncNormal(_Strict):
    """A normal distribution restricted to [low, high] (scipy.stats.truncnorm)."""

    kind: Literal["truncnorm"] = Field(description="The distribution's name.")
    mean: float = Field(description=_on_draw_scale("Mean of the normal before truncation."))
    std: float = Field(gt=0.0, description=_on_draw_scale("Its standard deviation."))
    low: float = Field(description=_on_draw_scale("Lower end."))
    high: float = Field(
        description=_on_draw_scale("Upper end; above `low`. [low, high] must come within 30 std of `mean`.")
    )

    @model_validator(mode="after")
    def _ordered(self) -> TruncNormal:
        if not self.high > self.low:
            raise ValueError("truncnorm needs high > low")
        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        if a > 30 or b < -30:  # no probability inside: every draw would round to an end
            raise ValueError("truncnorm's [low, high] lies more than 30 std from its mean")
        return self


class LogNormal(_Strict):
    """exp(N(ln median, sigma^2)): positive, with its median and the std of its logarithm."""

    kind: Literal["lognormal"] = Field(description="The distribution's name.")
    median: float = Field(gt=0.0, description=_on_draw_scale("Median."))
    sigma: float = Field(
        gt=0.0, description=with_unit("dimensionless", "Standard deviation of the natural logarithm.")
    )


class Choice(_Strict):
    """One of `values`, with probabilities proportional to `weights` (default: equal)."""

    kind: Literal["choice"] = Field(description="The distribution's name.")
    values: list[JsonValue] = Field(
        min_length=1,
        max_length=10_000,
        description="The values to choose from, in the unit of the scenario's value at the path.",
    )
    # One weight per value and one of them positive (_weights): the schema says the second.
    weights: (
        Annotated[
            list[Annotated[float, Field(ge=0.0)]],
            Field(json_schema_extra={"contains": {"type": "number", "exclusiveMinimum": 0.0}}),
        ]
        | None
    ) = Field(
        default=None,
        description=with_unit(
            "dimensionless", "Relative weights, one per value, at least one positive; default: equal."
        ),
    )

    @model_validator(mode="after")
    def _weights(self) -> Choice:
        if self.weights is not None:
            if len(self.weights) != len(self.values):
                raise ValueError(f"choice has {len(self.values)} values but {len(self.weights)} weights")
            if not max(self.weights) > 0:
                raise ValueError("choice needs a positive weight")
        return self


class Rotation(_Strict):
    """A small random rotation: rotation vector with independent N(0, std_deg) components."""

    kind: Literal["rotation"] = Field(description="The distribution's name.")
    std_deg: float = Field(
        gt=0.0, le=30.0, description=with_unit("angle_degrees", "Std of each rotation-vector component.")
    )


class Ball(_Strict):
    """A point uniform by volume in the unit ball between the planes x = x_low and x = x_high.

    For a particle's `position_normalized` (tank coordinates scaled to the unit ball, so
    uniform here is uniform over that part of the tank's volume); x is the tank's axis,
    -1 its aft end.
    """

    kind: Literal["ball"] = Field(description="The distribution's name.")
    x_low: float = Field(
        default=-1.0,
        ge=-1.0,
        le=1.0,
        description=with_unit("dimensionless", "Lower plane x = x_low, in the unit ball's coordinates."),
    )
    x_high: float = Field(
        default=1.0,
        ge=-1.0,
        le=1.0,
        description=with_unit("dimensionless", "Upper plane x = x_high; above x_low."),
    )

    @model_validator(mode="after")
    def _ordered(self) -> Ball:
        if not self.x_high > self.x_low:
            raise ValueError("ball needs x_high > x_low")
        return self


Distribution = Annotated[
    Uniform | Normal | TruncNormal | LogNormal | Choice | Rotation | Ball, Field(discriminator="kind")
]
Mode = Literal["set", "add", "scale"]
# Distributions that compose with the value at their path (and take no mode), and those
# that set it (mode 'set' or none); the others take any mode.
COMPOSING_KINDS = ("rotation",)
SETTING_KINDS = ("choice", "ball")
_KINDS = tuple(get_args(m.model_fields["kind"].annotation)[0] for m in get_args(get_args(Distribution)[0]))
_SCALAR_KINDS = tuple(k for k in _KINDS if k not in COMPOSING_KINDS + SETTING_KINDS)


def _kind_is(kinds: tuple[str, ...]) -> dict:
    return {"required": ["kind"], "properties": {"kind": {"enum": list(kinds)}}}


# What _mode checks, said in the JSON schema: which modes go with which distributions.
_MODE_SCHEMA = {
    "anyOf": [
        {"properties": {"distribution": _kind_is(_SCALAR_KINDS)}},
        {"properties": {"distribution": _kind_is(COMPOSING_KINDS), "mode": {"type": "null"}}},
        {"properties": {"distribution": _kind_is(SETTING_KINDS), "mode": {"enum": ["set", None]}}},
    ]
}


class Variable(_Strict):
    """One dispersed input: a dotted scenario path and the distribution of its value."""

    model_config = ConfigDict(json_schema_extra=_MODE_SCHEMA)

    name: str = Field(
        min_length=1,
        max_length=100,
        pattern=VARIABLE_NAME,
        description="Its key in every run's `sample` and in `sample.NAME` filters; unique.",
    )
    path: str = Field(
        min_length=1, max_length=500, description="Dotted path into the scenario, indices as numbers."
    )
    distribution: Distribution = Field(description="What its draws follow.")
    mode: Mode | None = Field(
        default=None,
        description="How a draw x changes the scenario's value v: 'set' (v = x, the default), 'add' "
        "(v + x) or 'scale' (v * x). A rotation always composes (R v) and takes no mode.",
    )

    @model_validator(mode="after")
    def _mode(self) -> Variable:
        kind = self.distribution.kind
        if kind in COMPOSING_KINDS and self.mode is not None:
            raise ValueError("a rotation always composes with the value at its path: leave out mode")
        if kind in SETTING_KINDS and self.mode not in (None, "set"):
            raise ValueError(f"a {kind} sets its value: mode must be 'set' or left out")
        return self

    @property
    def effective_mode(self) -> str:
        return "compose" if self.distribution.kind == "rotation" else (self.mode or "set")


Design = Literal["random", "lhs", "sobol", "halton"]


class Dispersions(_Strict):
    """`samples` draws of `variables` from the master `seed` (slosh.sweeps.dispersions)."""

    seed: int = Field(
        ge=0,
        lt=2**63,
        description=with_unit("dimensionless", "Master seed: the same seed gives the same draws."),
    )
    samples: int = Field(
        ge=1, le=MAX_SAMPLES, description=with_unit("count", "Draws; with a grid, in every grid cell.")
    )
    design: Design = Field(
        default="lhs", description="Independent draws, Latin hypercube, or scrambled Sobol/Halton points."
    )
    variables: list[Variable] = Field(
        min_length=1, max_length=MAX_VARIABLES, description="The dispersed inputs; names unique."
    )

    @model_validator(mode="after")
    def _unique(self) -> Dispersions:
        names = [v.name for v in self.variables]
        for i, name in enumerate(names):
            if names.index(name) != i:
                raise ValueError(f"variable name {name!r} is used twice")
        return self


class StopWhen(_Strict):
    """Stop the sweep after the shortest index-ordered prefix whose interval is narrow enough."""

    interval_half_width: float = Field(
        gt=0.0,
        lt=0.5,
        description=with_unit(
            "dimensionless", "Target half width of the interval on the retrograde fraction."
        ),
    )
    method: Literal[METHODS] = Field(  # type: ignore[valid-type]
        default=DEFAULT_METHOD, description="The interval's method (slosh.sweeps.intervals)."
    )
    confidence: float = Field(
        default=DEFAULT_CONFIDENCE,
        json_schema_extra={"enum": list(CONFIDENCES)},
        description=with_unit(
            "dimensionless", f"The interval's confidence level, one of {list(CONFIDENCES)}."
        ),
    )
    min_runs: int = Field(
        default=30,
        ge=1,
        description=with_unit("count", "Never stop on fewer grid runs than this (the interval needs some)."),
    )

    @model_validator(mode="after")
    def _confidence(self) -> StopWhen:
        if self.confidence not in CONFIDENCES:
            raise ValueError(f"confidence must be one of {list(CONFIDENCES)}")
        return self


class Verify(_Strict):
    """Re-run a seeded subset of the grid runs at tighter solver settings (verification.py)."""

    fraction: float = Field(
        gt=0.0, le=1.0, description=with_unit("dimensionless", "Share of the grid runs to re-run.")
    )
    rtol_factor: float = Field(
        default=0.01,
        gt=0.0,
        le=1.0,
        description=with_unit(
            "dimensionless", "Their rtol: this times the run's (1: the step cap alone tightened)."
        ),
    )
    max_step_factor: float = Field(
        default=0.25,
        gt=0.0,
        le=1.0,
        description=with_unit(
            "dimensionless", "Their solver.max_step: this times the run's (not 1 with rtol_factor 1)."
        ),
    )
    seed: int | None = Field(
        default=None,
        ge=0,
        lt=2**63,
        description=with_unit("dimensionless", "Picks the subset; default: the dispersions' seed."),
    )

    @field_validator("max_step_factor")
    @classmethod
    def _tightens_something(cls, value: float, info: ValidationInfo) -> float:
        if value == 1.0 and info.data.get("rtol_factor") == 1.0:
            raise ValueError("with rtol_factor 1 the re-run would be the run itself: tighten one of them")
        return value
