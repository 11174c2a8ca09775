"""The sweep request body (docs/service.md), validated once with pydantic v2; and what
expanding it gives, each run (`ExpandedRun`), or why it cannot (`GridError`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, JsonValue, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError, ValidationError

from slosh.presets import PRESETS, preset_names
from slosh.scenario import DEFAULT_ENGINE, ENGINE_NAMES, Scenario
from slosh.scenario.schema import exactly_one_schema
from slosh.scenario.units import with_unit

from .dispersion_models import Dispersions, StopWhen, Verify
from .history import CHANNEL_NAMES

# Integrators a sweep may ask for; the worker passes the name to simulate().
ENGINES: tuple[str, ...] = tuple(sorted(ENGINE_NAMES))


class GridError(Exception):
    """A grid that parses but cannot be expanded into valid runs (422), or is too big (413)."""

    def __init__(self, errors: list[dict], status: int = 422, detail: str | None = None) -> None:
        self.errors = errors
        self.status = status
        self.detail = detail or "; ".join(e["msg"] for e in errors)
        super().__init__(self.detail)


@dataclass
class ExpandedRun:
    """One run of the sweep: its resolved scenario document and which level of each factor made it."""

    index: int
    scenario: dict
    factors: dict[str, Any]
    levels: list[int]
    nominal: bool = False
    sample: dict[str, Any] | None = None


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _error(loc: tuple, message: str, value: object) -> ValidationError:
    return ValidationError.from_exception_data(
        "SweepRequest",
        [InitErrorDetails(type=PydanticCustomError("value_error", message), loc=loc, input=value)],
    )


def _finite(value: JsonValue) -> JsonValue:
    """Every number in a grid value is finite: a NaN level would be stored and break every read."""
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            raise ValueError(f"{item} is not a finite number; every value in a grid must be finite")
        if isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return value


# A grid value: any JSON, every number in it finite (the error names the value's place).
FiniteJson = Annotated[JsonValue, AfterValidator(_finite)]

_VALUE_UNITS = "in the unit of the scenario's value at that path"


class Level(_Strict):
    """One labelled level: several paths set together (linked levels)."""

    label: str = Field(min_length=1, max_length=200, description="The level's name; unique in its factor.")
    set: dict[str, FiniteJson] = Field(
        min_length=1, description=f"Dotted path -> value, each value {_VALUE_UNITS}."
    )


class Factor(_Strict):
    """Either one dotted `path` varied over `values`, or labelled `levels` that each set several paths."""

    model_config = ConfigDict(
        json_schema_extra=exactly_one_schema(
            (("path", "values"), ("levels",), {"path": "string", "values": "array"}),
            (("levels",), ("path", "values"), {"levels": "array"}),
        )
    )

    name: str = Field(min_length=1, max_length=100, description="The factor's name; unique in the grid.")
    path: str | None = Field(
        default=None,
        min_length=1,
        max_length=500,
        description="Dotted path into the scenario, indices as numbers; with `values`.",
    )
    values: list[FiniteJson] | None = Field(
        default=None, min_length=1, description=f"The values at `path`, {_VALUE_UNITS}."
    )
    levels: list[Level] | None = Field(
        default=None, min_length=1, description="Labelled levels instead of `path` and `values`."
    )

    @model_validator(mode="after")
    def _one_kind(self) -> Factor:
        if self.levels is not None:
            if self.path is not None or self.values is not None:
                raise _error(("levels",), "give either path and values, or levels, not both", None)
        elif self.path is None:
            raise _error(("path",), "a factor needs path and values, or levels", None)
        elif self.values is None:
            raise _error(("values",), "a factor with a path needs values", None)
        return self

    @property
    def is_levels(self) -> bool:
        return self.levels is not None

    @property
    def size(self) -> int:
        return len(self.levels) if self.levels is not None else len(self.values or [])


class Grid(_Strict):
    """The full factorial of `factors` (no factors: one run)."""

    factors: list[Factor] = Field(default_factory=list, description="The factors; names unique.")

    @model_validator(mode="after")
    def _unique_names(self) -> Grid:
        seen: set[str] = set()
        for i, factor in enumerate(self.factors):
            if factor.name in seen:
                raise _error(
                    ("factors", i, "name"), f"factor name {factor.name!r} is used twice", factor.name
                )
            seen.add(factor.name)
            if factor.levels is not None:
                labels = [level.label for level in factor.levels]
                for j, label in enumerate(labels):
                    if labels.index(label) != j:
                        raise _error(
                            ("factors", i, "levels", j, "label"),
                            f"level label {label!r} is used twice",
                            label,
                        )
        return self


class HistorySpec(_Strict):
    """Store only some channels, or only the samples on a coarser grid (slosh.sweeps.history)."""

    channels: list[Literal[CHANNEL_NAMES]] | None = Field(
        default=None,
        min_length=1,
        description="Channels to store (t is always stored); default: all. Use history 'summary' for none.",
    )
    interval: float | None = Field(
        default=None,
        gt=0,
        allow_inf_nan=False,
        description=with_unit(
            "time",
            "Store only the samples at multiples of this time, plus each run's final sample; "
            "a whole multiple of every run's output.interval. Default: every sample.",
        ),
    )


HistoryMode = Literal["full", "summary", "none"]

# What _one_source and _monte_carlo_parts (and, for a preset, the service) check, said in
# the JSON schema: exactly one of scenario and preset; and without dispersions (the
# request's or its preset's) no stop_when, and a verify only with its own seed.
_SWEEP_REQUEST_SCHEMA = {
    "allOf": [
        exactly_one_schema(
            (("scenario",), ("preset",), {"scenario": "object"}),
            (("preset",), ("scenario",), {"preset": "string"}),
        ),
        {
            "anyOf": [
                {"required": ["dispersions"], "properties": {"dispersions": {"type": "object"}}},
                {
                    "required": ["preset"],
                    "properties": {
                        "preset": {"enum": [n for n, p in PRESETS.items() if p.get("dispersions")]}
                    },
                },
                {
                    "properties": {
                        "stop_when": {"type": "null"},
                        "verify": {
                            "anyOf": [
                                {"type": "null"},
                                {"required": ["seed"], "properties": {"seed": {"type": "integer"}}},
                            ]
                        },
                    }
                },
            ]
        },
    ]
}


class SweepRequest(_Strict):
    """A base scenario (inline or a preset's) plus its grid and/or Monte Carlo dispersions."""

    model_config = ConfigDict(json_schema_extra=_SWEEP_REQUEST_SCHEMA)

    name: str | None = Field(default=None, max_length=200, description="A name to know the sweep by.")
    scenario: Scenario | None = Field(default=None, description="The base scenario; or give `preset`.")
    # The service refuses a name not among the presets (422 naming body.preset).
    preset: Annotated[str, Field(json_schema_extra={"enum": preset_names()})] | None = Field(
        default=None, description="A preset name, e.g. apollo-sm-jettison; or give `scenario`."
    )
    grid: Grid | None = Field(default=None, description="Omitted with a preset: the preset's own grid.")
    dispersions: Dispersions | None = Field(
        default=None,
        description="Monte Carlo draws of uncertain inputs: `samples` runs, or `samples` in every grid "
        "cell (the same draws in each). Omitted with a preset: the preset's own, if it has any.",
    )
    stop_when: StopWhen | None = Field(
        default=None,
        description="Stop after the shortest index-ordered prefix whose overall interval is this narrow "
        "(needs dispersions).",
    )
    verify: Verify | None = Field(
        default=None, description="Re-run a seeded share of the runs at tighter solver settings."
    )
    include_nominal: bool = Field(
        default=True, description="Also run the no-slosh baselines (model.md: every sweep reports them)."
    )
    history: HistoryMode | HistorySpec = Field(
        default="full",
        description="What to store of each run's time history: 'full', 'summary' (none; 'none' is its"
        " old name) or {channels, interval}.",
    )
    engine: str = Field(
        default=DEFAULT_ENGINE,
        description=f"Integrator, one of {list(ENGINES)}.",
        json_schema_extra={"enum": list(ENGINES)},
    )

    @field_validator("engine")
    @classmethod
    def _known_engine(cls, value: str) -> str:
        if value not in ENGINES:
            raise ValueError(f"unknown engine {value!r}; known: {list(ENGINES)}")
        return value

    @field_validator("history", mode="before")
    @classmethod
    def _history(cls, value: object) -> object:
        """One error naming the field (not one per union branch); "none" becomes "summary"."""
        if isinstance(value, dict):
            try:
                spec = HistorySpec.model_validate(value)
            except ValidationError as error:
                raise ValidationError.from_exception_data(
                    "SweepRequest",
                    [
                        InitErrorDetails(
                            type=PydanticCustomError("value_error", e["msg"]), loc=e["loc"], input=e["input"]
                        )
                        for e in error.errors()
                    ],
                ) from None
            if spec.channels is not None:
                spec.channels = list(dict.fromkeys(spec.channels))
            return "full" if spec.channels is None and spec.interval is None else spec
        if value == "none":
            return "summary"
        if value in ("full", "summary") or isinstance(value, HistorySpec):
            return value
        raise ValueError("history must be 'full', 'summary' or an object {channels, interval}")

    @model_validator(mode="after")
    def _one_source(self) -> SweepRequest:
        if (self.scenario is None) == (self.preset is None):
            raise _error(("scenario",), "give exactly one of scenario and preset", None)
        return self

    @model_validator(mode="after")
    def _monte_carlo_parts(self) -> SweepRequest:
        # With a preset, its own dispersions may supply what these need (checked at submission).
        if self.preset is None and self.dispersions is None:
            if self.stop_when is not None:
                raise _error(
                    ("stop_when",),
                    "stop_when needs dispersions: a grid's index order is not a random sample",
                    None,
                )
            if self.verify is not None and self.verify.seed is None:
                raise _error(("verify", "seed"), "verify needs a seed without dispersions", None)
        return self
