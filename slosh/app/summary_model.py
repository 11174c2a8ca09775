"""The run summary as the API documents it: one typed field per engine summary field.

Each field's name, JSON type, quantity kind and meaning are defined once, beside the engine
(`slosh.engine.summary_fields.SUMMARY`); this makes the typed models of them and words each
unit from the one units table, so the document cannot drift from what runs return. Every
field may be null (a quantity that did not occur, as `retrograde_time` of a run that never
came back) or absent (a summary stored by an older version); extra fields are kept.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from slosh.engine.summary_fields import MEANINGS, SUMMARY, SummaryField
from slosh.scenario.units import with_unit


def _field(field: SummaryField, suffix: str = "") -> tuple[Any, Any]:
    """(its type or None, its pydantic Field) of one summary field, the unit worded from its
    quantity kind ("count" or "dimensionless" for a number without one)."""
    meaning = field.meaning + suffix
    if field.type in (int, float):
        meaning = with_unit(field.kind or ("count" if field.type is int else "dimensionless"), meaning)
    return field.type | None, Field(default=None, description=meaning)


class _Summary(BaseModel):
    model_config = ConfigDict(extra="allow")


TankSummary = create_model(
    "TankSummary",
    __base__=_Summary,
    __doc__="One tank's part of a run: its events and energies (units under `tanks.<field>`).",
    **{field.name: _field(field, " This tank's alone.") for field in SUMMARY if field.per_tank},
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
    **{field.name: _field(field) for field in SUMMARY},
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
