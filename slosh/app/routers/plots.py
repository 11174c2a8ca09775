"""Plots of sweeps and runs (PNG, or SVG with format=svg or Accept: image/svg+xml)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Query, Request, Response

from slosh import plots

from .. import plotting
from ..deps import FactorLevels, OptionalQueryBool, QueryBool, SettingsDep, StoreDep
from ..problems import problem_responses
from . import data_router

router = data_router(tags=["plots"])
IMAGES = {200: {"content": {"image/png": {}, "image/svg+xml": {}}, "description": "The figure."}}
Format = Annotated[Literal["png", "svg"] | None, Query(description="png (default) or svg.")]
# Units said as the OpenAPI schema's fields say them (slosh.scenario.units): "Unit: <phrase>."
LENGTH = "Unit: the scenario's length unit, ft (units 'english') or m (units 'si')."
# The Hill window's largest radius and sphere: some thousand times the Moon's distance in ft,
# and short of the values (1e308) whose axis transforms overflow to NaN.
MAX_HILL_LENGTH = 1e15
End = Annotated[
    float | None, Query(gt=0, allow_inf_nan=False, description="Plot up to this time (> 0). Unit: s.")
]
Nominal = Annotated[QueryBool, Query(description="Overlay the nominal (no-slosh) baselines.")]
Radius = Annotated[
    float | None,
    Query(
        gt=0,
        le=MAX_HILL_LENGTH,
        allow_inf_nan=False,
        description="hill: the axes span ±radius around the CM (the Hill frame's origin); > 0, at most"
        " 1e15. Default: 2 × the largest closest approach of the retrograde runs shown, at least 1.5 ×"
        " keep_out; the whole paths if neither. Paths leaving the window are clipped. Other plots ignore"
        " it. " + LENGTH,
    ),
]
KeepOut = Annotated[
    float | None,
    Query(
        gt=0,
        le=MAX_HILL_LENGTH,
        allow_inf_nan=False,
        description="hill: draw the keep-out sphere of this radius around the CM (a circle in each"
        " projection); > 0, at most 1e15. Other plots ignore it. " + LENGTH,
    ),
]
Style = Annotated[
    Literal[plots.STYLES],
    Query(
        description="lines (default): every run a line. bands: per group (retrograde, other) the median"
        " and the 5–95 % envelope across runs at each time, over the runs that still have data then"
        f" (runs that ended early stop counting where they stopped); for {', '.join(plots.BAND_PLOTS)}"
        " only (another plot with bands is a 422 naming `style`). Nominal baselines stay lines.",
    ),
]
Tank = Annotated[
    int | None,
    Query(
        ge=0,
        description="particle_x: the index of the tank whose particle is drawn, from 0 (the default)"
        " to the scenario's number of tanks less one: tank i's history channel `particle_s[i]`,"
        " tank 0's `particle_s`. A tank the scenario does not have, or tank= on another plot, is a"
        " 422 naming `tank`.",
    ),
]


def _image(body: bytes, fmt: str) -> Response:
    headers = {"Cache-Control": "max-age=60", "Vary": "Accept"}  # PNG or SVG by Accept (negotiation)
    return Response(body, media_type=plots.FORMATS[fmt], headers=headers)


@router.get(
    "/v1/sweeps/{sweep_id}/plots/{name}",
    responses={**IMAGES, **problem_responses(404, 409, 422)},
    description="Plot names: "
    + "; ".join(f"`{n}`: {plots.DESCRIPTIONS[n]}" for n in plots.SWEEP_PLOTS)
    + ". Select runs by factor level with the factor's name as a query parameter"
    " (`?fill=3&sequence=original`). `style=bands` draws the time histories as median and 5–95 %"
    " envelope per group; `radius=` and `keep_out=` (length unit) zoom the Hill plot on the CM and"
    " draw the keep-out sphere; `tank=` picks the tank `particle_x` draws.",
)
def sweep_plot(
    sweep_id: str,
    name: str,
    request: Request,
    store: StoreDep,
    settings: SettingsDep,
    levels: FactorLevels,
    format: Format = None,
    retrograde: Annotated[OptionalQueryBool, Query(description="Only runs that came back (or not).")] = None,
    max_runs: Annotated[int | None, Query(ge=1, description="Overlay at most this many runs.")] = None,
    nominal: Nominal = True,
    x: Annotated[str | None, Query(max_length=200, description="Heatmap: factor on the x axis.")] = None,
    y: Annotated[str | None, Query(max_length=200, description="Heatmap: factor on the y axis.")] = None,
    end: End = None,
    bins: Annotated[int, Query(ge=1, le=200, description="Histogram bins, 1 to 200. Unit: count.")] = 30,
    threshold: Annotated[
        float | None,
        Query(
            ge=0,
            allow_inf_nan=False,
            description="closest_approach: a distance (the scenario's length unit, e.g. ft); the plot"
            " marks it and gives the fraction of runs with closest approach below it (Wilson 95 %).",
        ),
    ] = None,
    style: Style = "lines",
    radius: Radius = None,
    keep_out: KeepOut = None,
    tank: Tank = None,
) -> Response:
    """One figure of a finished sweep; 409 while it runs, 422 naming a bad plot, factor or level."""
    fmt = plotting.media_type(format, request.headers.get("accept", ""))
    body = plotting.sweep_plot(
        store,
        settings,
        sweep_id,
        name,
        levels,
        fmt=fmt,
        retrograde=retrograde,
        max_runs=max_runs,
        nominal=nominal,
        x=x,
        y=y,
        end=end,
        bins=bins,
        threshold=threshold,
        style=style,
        radius=radius,
        keep_out=keep_out,
        tank=tank,
    )
    return _image(body, fmt)


@router.get(
    "/v1/runs/{run_id}/plots/{name}",
    responses={**IMAGES, **problem_responses(404, 409, 422)},
    description="Plot names: "
    + "; ".join(f"`{n}`: {plots.DESCRIPTIONS[n]}" for n in plots.RUN_PLOTS)
    + ". `tank=` picks the tank `particle_x` draws.",
)
def run_plot(
    run_id: str,
    name: str,
    request: Request,
    store: StoreDep,
    format: Format = None,
    nominal: Nominal = True,
    end: End = None,
    radius: Radius = None,
    keep_out: KeepOut = None,
    tank: Tank = None,
) -> Response:
    """One figure of one finished run, over its nominal baseline."""
    fmt = plotting.media_type(format, request.headers.get("accept", ""))
    body = plotting.run_plot(
        store, run_id, name, fmt=fmt, nominal=nominal, end=end, radius=radius, keep_out=keep_out, tank=tank
    )
    return _image(body, fmt)
