"""The nominal (no-slosh) baseline of a scenario (model.md, "Nominal (no-slosh) baseline")."""

from __future__ import annotations

from .schema import Scenario


def nominal_scenario(scenario: Scenario) -> Scenario:
    """The same scenario with the liquid frozen into the bus: m_B + m_P, no particle.

    Centre of mass and inertia are kept as given (model.md allows shifting them only
    when a scenario asks; this schema has no such option yet).
    """
    data = scenario.model_dump()
    data["spacecraft"]["mass"] += sum(tank.particle.mass for tank in scenario.tanks)
    data["tanks"] = []
    return Scenario.model_validate(data)
