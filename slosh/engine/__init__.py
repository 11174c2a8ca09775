"""The slosh engine: a rigid bus, one liquid particle in an ellipsoidal tank, a CM beside.

Public surface:

- `simulate(scenario, history=True, engine="reference")` -> `RunResult`
- `nominal_scenario(scenario)`: the no-slosh baseline of a scenario
- `ENGINES`, `ENGINE_VERSION`, `HISTORY_CHANNELS`, `SUMMARY_FIELDS`

The machinery lives in private modules: `_kernels` (the physics on flat arrays),
`_model` (scenario -> arrays), `_driver` (the hybrid loop), `_reference` (solve_ivp),
`_results` (summary and histories). docs/model.md gives the equations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from slosh.scenario import Scenario

from . import _kernels, _reference
from ._driver import Integrator, run_hybrid
from ._model import build_model
from ._results import HISTORY_CHANNELS, SUMMARY_FIELDS, History, build_history, convert_summary, summarize

ENGINE_VERSION = "0.1.0"
ENGINES = {"reference": Integrator("reference", _reference.integrate_segment, _kernels)}

__all__ = [
    "ENGINES",
    "ENGINE_VERSION",
    "HISTORY_CHANNELS",
    "SUMMARY_FIELDS",
    "History",
    "RunResult",
    "nominal_scenario",
    "simulate",
]


@dataclass
class RunResult:
    """A run's summary (JSON-ready, scenario units) and, if asked for, its histories."""

    summary: dict
    history: History | None


def simulate(scenario: Scenario, *, history: bool = True, engine: str = "reference") -> RunResult:
    """Run one validated scenario to its end time (or its stop condition)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; known: {sorted(ENGINES)}")
    started = time.perf_counter()
    model = build_model(scenario)
    raw = run_hybrid(model, ENGINES[engine], history=history)
    wall_time = time.perf_counter() - started
    summary = convert_summary(summarize(raw, engine, ENGINE_VERSION, wall_time), scenario.units)
    return RunResult(summary=summary, history=build_history(raw, scenario.units) if history else None)


def nominal_scenario(scenario: Scenario) -> Scenario:
    """The same scenario with the liquid frozen into the bus: m_B + m_P, no particle.

    Centre of mass and inertia are kept as given (model.md allows shifting them only
    when a scenario asks; this schema has no such option yet).
    """
    data = scenario.model_dump()
    data["spacecraft"]["mass"] += sum(tank.particle.mass for tank in scenario.tanks)
    data["tanks"] = []
    return Scenario.model_validate(data)
