"""The nominal (no-slosh) baseline of a scenario (model.md, "Nominal (no-slosh) baseline")."""

from __future__ import annotations

from .schema import Scenario


def nominal_document(scenario: Scenario, mode: str = "python") -> dict:
    """What `nominal_scenario` validates: the scenario's dump (`mode` as pydantic's) with the
    liquid's mass in the bus and no tanks. Validation is a pure function of it, so equal
    documents are equal baselines (the grid tells its baselines apart by it)."""
    data = scenario.model_dump(mode=mode)
    data["spacecraft"]["mass"] += sum(tank.particle.mass for tank in scenario.tanks)
    data["tanks"] = []
    return data


def nominal_scenario(scenario: Scenario) -> Scenario:
    """The same scenario with the liquid frozen into the bus: m_B + m_P, no particle.

    Centre of mass and inertia are kept as given (model.md allows shifting them only
    when a scenario asks; this schema has no such option yet).
    """
    return Scenario.model_validate(nominal_document(scenario))
