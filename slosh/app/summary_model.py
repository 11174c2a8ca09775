"""The run summary as the API documents it: one typed field per engine summary field.

The engine names the fields and their quantity kinds (`slosh.engine.SUMMARY_FIELDS`); this
adds each one's JSON type and meaning (docs/model.md, section 6) and words its unit from the
one units table. A field missing here, or one the engine no longer writes, fails at import:
the document cannot drift from what runs return. Every field may be null (a quantity that
did not occur, as `retrograde_time` of a run that never came back) or absent (a summary
stored by an older version); extra fields are kept.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from slosh.engine import SUMMARY_FIELDS, TANK_SUMMARY_FIELDS
from slosh.scenario.units import with_unit

# field -> (JSON type, what it is); the unit comes from SUMMARY_FIELDS' kind ("count" or
# "dimensionless" where the engine gives none and the value is a number).
MEANINGS: dict[str, tuple[type, str]] = {
    "retrograde": (bool, "The vehicles closed again: the separation speed went below zero before the end."),
    "retrograde_time": (float, "The retrograde onset: when the separation speed first fell below zero."),
    "min_separation_speed": (
        float,
        "The least separation speed from its first local maximum on (negative: closing).",
    ),
    "min_separation_speed_time": (float, "When the separation speed was least."),
    "closest_approach": (
        float,
        "The least separation distance from the onset to the end; null if never retrograde.",
    ),
    "closest_approach_time": (float, "When the closest approach was."),
    "final_separation_distance": (float, "The separation distance at the end."),
    "final_separation_speed": (float, "The separation speed at the end."),
    "cos_theta_negative_time": (
        float,
        "When cos(theta) (relative position against relative velocity) first went below zero.",
    ),
    "contacts": (int, "Times a particle reached its wall (all tanks: `tanks` has each)."),
    "separations": (int, "Times a particle left its wall (all tanks)."),
    "grazes": (int, "Contacts located with no approaching velocity (an exact tangency): no impulse."),
    "last_contact_time": (float, "When a particle last reached its wall; null if never."),
    "energy_dissipated_friction": (float, "Energy lost to wall friction (the integrated C_f |u|^2)."),
    "energy_dissipated_impacts": (float, "Energy lost in impacts (the sum of the exact losses)."),
    "energy_dissipated_projection": (
        float,
        "Energy removed by projecting the particles onto their walls (numerical).",
    ),
    "max_constraint_violation": (
        float,
        "The largest |C| of a wall constraint while its particle is on the wall.",
    ),
    "max_normal_speed": (
        float,
        "The largest speed of a particle on its wall along the wall's normal, relative to the wall "
        "(0 on the constraint: how well the drift correction holds it).",
    ),
    "max_held_tension": (float, "The largest pull of the wall on a particle that stayed on it."),
    "light_contacts": (
        int,
        "Times a particle began a light contact: sliding on its wall with the wall force at its limit "
        "(the adhesion force, 0 by default) and a share of its friction acting, so that the wall never "
        "pulls beyond it.",
    ),
    "light_contact_time": (float, "The time some particle spent in light contact (all tanks)."),
    "chatter_guard_trips": (
        int,
        "Times the chattering guard held particles on their walls (a fast chatter, or particles that "
        "would leave together but not all inward).",
    ),
    "unsolved_releases": (
        int,
        "Separation tests with several particles on their walls that found no set of them whose "
        "release every particle's own test agrees with (their friction's coupling through the bus); "
        "the most likely to leave then left first, the others tested again.",
    ),
    "terminated_by": (str, "How the run ended: duration, stop_radius or event_limit."),
    "incomplete": (bool, "The run ended before its duration (its not-retrograde answer is unknown)."),
    "t_end": (float, "The simulated time the run reached."),
    "rtol": (float, "The integrator's relative tolerance."),
    "steps": (int, "Integrator steps taken."),
    "rhs_evaluations": (int, "Evaluations of the equations of motion."),
    "wall_time": (float, "The computation's own time (the engine's compile not included)."),
    "engine": (str, "The engine that computed it: fast or reference."),
    "engine_version": (str, "The engine's version."),
}
if set(MEANINGS) != set(SUMMARY_FIELDS):
    raise RuntimeError(
        f"MEANINGS and the engine's SUMMARY_FIELDS differ: {set(MEANINGS) ^ set(SUMMARY_FIELDS)}"
    )


def _field(name: str) -> tuple[Any, Any]:
    kind, (json_type, meaning) = SUMMARY_FIELDS[name], MEANINGS[name]
    if json_type in (int, float):
        meaning = with_unit(kind or ("count" if json_type is int else "dimensionless"), meaning)
    return json_type | None, Field(default=None, description=meaning)


class _Summary(BaseModel):
    model_config = ConfigDict(extra="allow")


# the per-tank entries' fields: the totals' meanings, for that tank alone
TANK_MEANINGS = {name: MEANINGS[name] for name in TANK_SUMMARY_FIELDS}


def _tank_field(name: str) -> tuple[Any, Any]:
    kind, (json_type, meaning) = TANK_SUMMARY_FIELDS[name], TANK_MEANINGS[name]
    meaning = f"{meaning} This tank's alone."
    if json_type in (int, float):
        meaning = with_unit(kind or ("count" if json_type is int else "dimensionless"), meaning)
    return json_type | None, Field(default=None, description=meaning)


TankSummary = create_model(
    "TankSummary",
    __base__=_Summary,
    __doc__="One tank's part of a run: its events and energies (units under `tanks.<field>`).",
    **{name: _tank_field(name) for name in TANK_SUMMARY_FIELDS},
    sizing=(
        dict[str, Any] | None,
        Field(
            default=None,
            description="A tank given by geometry and fill: fill_ratio, semi_axes, particle_mass, "
            "density, volumes and liquid heights, `computed` (what was not given) and their `units`; "
            "null for a tank given by semi_axes.",
        ),
    ),
)


RunSummary = create_model(
    "RunSummary",
    __base__=_Summary,
    __doc__="What a run returned, in the scenario's units (`units` names each field's unit).",
    **{name: _field(name) for name in SUMMARY_FIELDS},
    tanks=(
        list[TankSummary] | None,
        Field(default=None, description="Per tank, in the scenario's order: its own events and energies."),
    ),
    units=(
        dict[str, str] | None,
        Field(
            default=None,
            description="The unit of each dimensional field, by field name (`tanks.<field>` for the "
            "per-tank entries).",
        ),
    ),
    provenance=(
        dict[str, Any] | None,
        Field(
            default=None,
            description="What computed it: the sweep's provenance fields, plus engine, rtol and max_step.",
        ),
    ),
)


def column_type(name: str) -> type | None:
    """The JSON type of a summary field (bool, int, float or str), None for one it does not know."""
    return MEANINGS.get(name, (None, ""))[0]
