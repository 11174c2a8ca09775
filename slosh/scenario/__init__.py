"""The scenario document and the units table: the one definition of a run's inputs."""

from .nominal import nominal_scenario
from .schema import (
    DEFAULT_ENGINE,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    ENGINE_NAMES,
    MAX_RTOL,
    MIN_RTOL,
    Scenario,
    Tank,
)
from .units import UnitSystem, from_si_factor, to_si_factor, unit_name

__all__ = [
    "DEFAULT_ENGINE",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_RTOL",
    "ENGINE_NAMES",
    "MAX_RTOL",
    "MIN_RTOL",
    "Scenario",
    "Tank",
    "UnitSystem",
    "from_si_factor",
    "nominal_scenario",
    "to_si_factor",
    "unit_name",
]
