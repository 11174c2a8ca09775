"""The scenario document and the units table: the one definition of a run's inputs."""

from .schema import Scenario, Tank
from .units import UnitSystem, from_si_factor, to_si_factor, unit_name

__all__ = ["Scenario", "Tank", "UnitSystem", "from_si_factor", "to_si_factor", "unit_name"]
