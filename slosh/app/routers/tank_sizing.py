"""GET /v1/tank-sizing: a capsule's or sphere's ellipsoid semi-axes from its fill (reference data)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Query

from slosh.scenario import tank_sizing
from slosh.scenario.units import UnitSystem

from ..problems import ApiError, problem_responses
from ..schemas import TankSizingOut
from . import data_router

router = data_router(prefix="/v1/tank-sizing", tags=["tank sizing"])


def _in(kind: str) -> str:
    return f"Unit: the {kind} unit of `units`."


@router.get("", response_model=TankSizingOut, responses=problem_responses(422))
def size_tank(
    kind: Annotated[
        Literal[tank_sizing.TANK_KINDS],
        Query(description="capsule (a cylinder with hemispherical ends) or sphere."),
    ],
    radius: Annotated[float, Query(gt=0, allow_inf_nan=False, description="R, > 0. " + _in("length"))],
    fill_ratio: Annotated[
        float,
        Query(
            gt=0,
            lt=1,
            allow_inf_nan=False,
            description="Liquid volume / tank volume, between 0 and 1 exclusive. Unit: dimensionless.",
        ),
    ],
    units: Annotated[
        UnitSystem,
        Query(
            description="The unit system of the numbers given and answered, 'english' (ft, lbm/ft^3) or "
            "'si' (m, kg/m^3); required, as a scenario's `units` is."
        ),
    ],
    cylinder_length: Annotated[
        float | None,
        Query(
            ge=0,
            allow_inf_nan=False,
            description="L, >= 0, the cylinder's length between the ends: required for a capsule, "
            "refused for a sphere. " + _in("length"),
        ),
    ] = None,
    density: Annotated[
        float | None,
        Query(
            gt=0,
            allow_inf_nan=False,
            description="The liquid's density, > 0: the answer then has particle_mass. " + _in("density"),
        ),
    ] = None,
) -> dict:
    """The semi-axes [a1, a2] a scenario's tank of this geometry and fill would have, with the
    liquid's volume, heights and (given a density) mass: the computation a scenario's tank
    given by `geometry` makes. A 422 names the refused parameter."""
    try:
        return tank_sizing.sizing_report(kind, radius, cylinder_length, fill_ratio, units, density)
    except tank_sizing.SizingInputError as error:
        raise ApiError(
            422, str(error), slug="validation", errors=[{"loc": ["query", error.field], "msg": str(error)}]
        ) from None
