"""Sweeps: create, list, get, cancel, delete; their runs, nominal baselines, tallies and sensitivity."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Query, Request, Response
from fastapi.responses import StreamingResponse

from slosh.scenario.units import with_unit
from slosh.store import RunRole
from slosh.sweeps import SweepRequest, convergence

from .. import exports, history_exports
from ..deps import (
    ApiKey,
    Channels,
    FactorLevels,
    IntervalDep,
    Page,
    PageDep,
    ReservedFactorNames,
    RunFilters,
    RunFilterTerms,
    SampleTerms,
    SettingsDep,
    StoreDep,
    SubmittedJson,
    WindowEnd,
    WindowStart,
    etag_json,
)
from ..finite_json import FiniteJSONResponse
from ..problems import ApiError, problem_responses
from ..schemas import ConvergenceOut, RunPage, SensitivityOut, SweepOut, SweepPage, TallyOut
from ..services import run_filters, submission, sweeps, tallies, worker_states
from . import data_router

router = data_router(prefix="/v1/sweeps", tags=["sweeps"])
NOT_MODIFIED = {304: {"description": "Not modified (If-None-Match matched the ETag)"}}


@router.post(
    "",
    status_code=202,
    response_model=SweepOut,
    dependencies=[ApiKey],
    responses=problem_responses(401, 413, 415, 422),
)
def create_sweep(
    body: SweepRequest,
    submitted: SubmittedJson,
    reserved: ReservedFactorNames,
    store: StoreDep,
    settings: SettingsDep,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200)] = None,
) -> FiniteJSONResponse:
    """Expand and validate the grid, queue every run, answer 202 with the sweep's Location."""
    resource, _ = submission.submit_sweep(
        store, settings, body, idempotency_key, submitted=submitted, reserved_names=reserved
    )
    waiting = worker_states.not_ready_warning(worker_states.live_workers(store, settings))
    if waiting is not None:
        resource = {**resource, "warnings": [*resource["warnings"], waiting]}
    body = SweepOut.model_validate(resource).model_dump(mode="json", exclude_unset=True)
    return FiniteJSONResponse(body, status_code=202, headers={"Location": f"/v1/sweeps/{resource['id']}"})


@router.get("", response_model=SweepPage, responses=problem_responses(400, 422))
def list_sweeps(store: StoreDep, page: PageDep) -> dict:
    """Newest first."""
    rows = store.list_sweeps(before_seq=page.position, limit=page.size + 1)
    more = len(rows) > page.size
    rows = rows[: page.size]
    return {
        "sweeps": [sweeps.sweep_resource(r) for r in rows],
        "next_page_token": Page.token(rows[-1]["seq"]) if more else None,
    }


@router.get("/{sweep_id}", response_model=SweepOut, responses={**NOT_MODIFIED, **problem_responses(404)})
def read_sweep(sweep_id: str, request: Request, store: StoreDep) -> Response:
    """The sweep and its run counts (ETag; If-None-Match gives 304)."""
    return etag_json(request, sweeps.sweep_resource(sweeps.find_sweep(store, sweep_id)), SweepOut)


@router.post(
    "/{sweep_id}/cancel",
    response_model=SweepOut,
    dependencies=[ApiKey],
    responses=problem_responses(401, 404, 415),
)
def cancel_sweep(sweep_id: str, store: StoreDep) -> dict:
    """Cancel queued and running runs at once (running ones stop within about a second). Idempotent."""
    if not store.cancel_sweep(sweep_id):
        raise ApiError(404, f"no sweep {sweep_id!r}")
    return sweeps.sweep_resource(sweeps.find_sweep(store, sweep_id))


@router.delete("/{sweep_id}", status_code=204, dependencies=[ApiKey], responses=problem_responses(401, 404))
def delete_sweep(sweep_id: str, store: StoreDep) -> Response:
    """Cancel and delete the sweep at once, with its runs, results and histories, running or not.

    Workers computing one of its runs stop within about a second (their run is gone); the
    space comes back to the file system before the 204.
    """
    if not store.delete_sweep(sweep_id):
        raise ApiError(404, f"no sweep {sweep_id!r}")
    return Response(status_code=204)


def _runs_page(store, sweep_id: str, page: Page, *, nominal: bool, **filters) -> dict:
    row = sweeps.find_sweep(store, sweep_id)
    runs = store.list_runs(
        row["seq"],
        nominal=nominal,
        **filters,
        after_index=page.position if page.position is not None else -1,
        limit=page.size + 1,
    )
    more = len(runs) > page.size
    runs = runs[: page.size]
    return {"runs": runs, "next_page_token": Page.token(runs[-1]["index"]) if more else None}


def _export(store, row: dict, filters: RunFilterTerms, media_type: str) -> StreamingResponse:
    """The runs as CSV or Parquet (slosh.app.exports), streamed."""
    resolved = run_filters.resolve_filters(filters, row)
    cols = exports.columns(row, exports.summary_units(store, row))
    runs = exports.pages(store, row, resolved)
    if media_type == exports.PARQUET_MEDIA_TYPE:
        body, suffix = exports.parquet_stream(cols, runs), "parquet"
    else:
        body, suffix = exports.csv_stream(cols, runs), "csv"
    disposition = f'attachment; filename="{row["id"]}-runs.{suffix}"'
    return StreamingResponse(body, media_type=media_type, headers={"Content-Disposition": disposition})


EXPORT_RESPONSES = {
    200: {
        "content": {
            exports.CSV_MEDIA_TYPE: {"schema": {"type": "string"}},
            exports.PARQUET_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}},
        }
    },
    **problem_responses(404, 422),
}


@router.get(
    "/{sweep_id}/runs",
    response_model=RunPage,
    responses={**EXPORT_RESPONSES, **problem_responses(400, 404, 422)},
)
def list_runs(
    sweep_id: str, request: Request, store: StoreDep, page: PageDep, filters: RunFilters
) -> Response:
    """The grid runs in index order, with factor levels, drawn values, status and summary;
    filters combine (AND). Drawn values filter as `sample.NAME<op>VALUE` terms of the query
    (op one of = != < <= > >=, e.g. `sample.C_f>=300`; a rotation by its angle in degrees).
    `Accept: text/csv` or `application/vnd.apache.parquet` gives the whole table instead
    (as `.../runs.csv`, `.../runs.parquet`)."""
    row = sweeps.find_sweep(store, sweep_id)
    media_type = exports.negotiated(request.headers.get("accept", ""))
    if media_type is not None:
        for name in ("page_size", "page_token"):  # a table is whole: paging would be ignored
            if name in request.query_params:
                msg = f"{name} pages the JSON answer; a table (Accept: {media_type}) is always whole"
                raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", name], "msg": msg}])
        response: Response = _export(store, row, filters, media_type)
    else:
        body = _runs_page(store, sweep_id, page, nominal=False, **run_filters.resolve_filters(filters, row))
        response = FiniteJSONResponse(RunPage.model_validate(body).model_dump(mode="json"))
    response.headers["Vary"] = "Accept"  # one URL, two representations: caches must key on Accept
    return response


@router.get("/{sweep_id}/runs.csv", response_class=StreamingResponse, responses=EXPORT_RESPONSES)
def export_runs_csv(sweep_id: str, store: StoreDep, filters: RunFilters) -> StreamingResponse:
    """Every run (grid, then nominal) as one CSV table, units in the header; the filters of `.../runs`."""
    return _export(store, sweeps.find_sweep(store, sweep_id), filters, exports.CSV_MEDIA_TYPE)


@router.get("/{sweep_id}/runs.parquet", response_class=StreamingResponse, responses=EXPORT_RESPONSES)
def export_runs_parquet(sweep_id: str, store: StoreDep, filters: RunFilters) -> StreamingResponse:
    """Every run (grid, then nominal) as one Parquet table, units in the field metadata."""
    return _export(store, sweeps.find_sweep(store, sweep_id), filters, exports.PARQUET_MEDIA_TYPE)


async def history_window(
    channels: Channels = None,
    start: WindowStart = None,
    end: WindowEnd = None,
    every: Annotated[
        int, Query(ge=1, le=1_000_000, description=with_unit("count", "Keep every n-th sample."))
    ] = 1,
) -> history_exports.Window:
    names = [c.strip() for c in channels.split(",") if c.strip()] if channels else None
    return history_exports.Window(names, start, end, every)


HistoryWindow = Annotated[history_exports.Window, Depends(history_window)]
HISTORY_EXPORT_RESPONSES = {
    200: {
        "content": {
            history_exports.NETCDF_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}},
            exports.PARQUET_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}},
        }
    },
    **problem_responses(404, 413, 422),
}


@router.get("/{sweep_id}/histories.nc", response_class=Response, responses=HISTORY_EXPORT_RESPONSES)
def export_histories_netcdf(
    sweep_id: str, store: StoreDep, settings: SettingsDep, filters: RunFilters, window: HistoryWindow
) -> Response:
    """The stored histories of the succeeded runs as one NetCDF file: dims run x time, a
    variable per channel with its units, factors as coordinates; the filters of `.../runs`."""
    row = sweeps.find_sweep(store, sweep_id)
    resolved = run_filters.resolve_filters(filters, row)
    body = history_exports.netcdf(store, row, resolved, window, settings.max_export_values)
    disposition = f'attachment; filename="{row["id"]}-histories.nc"'
    return Response(
        body, media_type=history_exports.NETCDF_MEDIA_TYPE, headers={"Content-Disposition": disposition}
    )


@router.get(
    "/{sweep_id}/histories.parquet", response_class=StreamingResponse, responses=HISTORY_EXPORT_RESPONSES
)
def export_histories_parquet(
    sweep_id: str, store: StoreDep, settings: SettingsDep, filters: RunFilters, window: HistoryWindow
) -> StreamingResponse:
    """The stored histories in long format (one row per run and time), streamed a run at a time."""
    row = sweeps.find_sweep(store, sweep_id)
    resolved = run_filters.resolve_filters(filters, row)
    body = history_exports.parquet(store, row, resolved, window, settings.max_export_values)
    disposition = f'attachment; filename="{row["id"]}-histories.parquet"'
    return StreamingResponse(
        body, media_type=exports.PARQUET_MEDIA_TYPE, headers={"Content-Disposition": disposition}
    )


@router.get("/{sweep_id}/nominal", response_model=RunPage, responses=problem_responses(400, 404, 422))
def list_nominal(sweep_id: str, store: StoreDep, page: PageDep) -> dict:
    """The no-slosh baseline runs (one per distinct nominal scenario) with their summaries."""
    return _runs_page(store, sweep_id, page, nominal=True)


@router.get("/{sweep_id}/verify", response_model=RunPage, responses=problem_responses(400, 404, 422))
def list_verify(sweep_id: str, store: StoreDep, page: PageDep) -> dict:
    """The verification re-runs (request `verify`): each has the index of the grid run it re-runs."""
    return _runs_page(store, sweep_id, page, nominal=False, role=RunRole.VERIFY)


@router.get(
    "/{sweep_id}/tally", response_model=TallyOut, responses={**NOT_MODIFIED, **problem_responses(404, 422)}
)
def read_tally(
    sweep_id: str,
    request: Request,
    store: StoreDep,
    choice: IntervalDep,
    levels: FactorLevels,
    query: SampleTerms,
    by: Annotated[list[str] | None, Query(description="Factor names; default all of them.")] = None,
) -> Response:
    """Retrograde tallies over succeeded and failed runs: marginals, the cross table of the
    first two, statistics.

    Every count comes with `incomplete` (runs that ended early), `not_retrograde` (complete
    runs only) and `failed`, so that a run that ended early or failed never counts as not
    retrograde; its `fraction` and `interval` cover the unknown ones. Factor levels
    (`?fill=3&sequence=original`) and drawn values (`sample.C_f>=300`) restrict the runs
    counted, as on `.../runs`; `complete` and `pending` are then those runs'.
    """
    row = sweeps.find_sweep(store, sweep_id)
    names = by if by else [f["name"] for f in row["factors"]]
    tally = tallies.tally(
        store,
        row,
        names,
        levels=run_filters.level_selection(row, levels),
        sample=run_filters.sample_filters(query, row["variables"], row["factors"]),
        method=choice.method,
        confidence=choice.confidence,
    )
    return etag_json(request, tally, TallyOut)


@router.get(
    "/{sweep_id}/sensitivity",
    response_model=SensitivityOut,
    responses={**NOT_MODIFIED, **problem_responses(404, 422)},
)
def read_sensitivity(sweep_id: str, request: Request, store: StoreDep, levels: FactorLevels) -> Response:
    """Which inputs drive retrograde motion: every grid factor and dispersed variable tested, ranked.

    Chi-square (Cramér's V) for grid factors and choice variables, Mann-Whitney U (AUC) for
    continuous ones, over the succeeded runs whose answer is known (docs/service.md).
    Factor levels as query parameters (`?sequence=original&fill=3`) test within them.
    """
    row = sweeps.find_sweep(store, sweep_id)
    return etag_json(request, tallies.sensitivity_of(store, row, levels), SensitivityOut)


@router.get(
    "/{sweep_id}/convergence",
    response_model=ConvergenceOut,
    responses={**NOT_MODIFIED, **problem_responses(404, 422)},
)
def read_convergence(
    sweep_id: str,
    request: Request,
    store: StoreDep,
    choice: IntervalDep,
    points: Annotated[
        int,
        Query(
            ge=1,
            le=convergence.MAX_POINTS,
            description=with_unit("count", "Most points; evenly spaced, the last always there."),
        ),
    ] = convergence.DEFAULT_POINTS,
) -> Response:
    """The running retrograde estimate and its interval over index-ordered prefixes of the grid runs.

    Over the finished prefix (the grid runs below the first one still queued or running, and
    below the stop), at prefix lengths that are multiples of the step (whole replicas of the
    grid); with the stop rule and where it stopped (docs/service.md, "Convergence and
    stopping early").
    """
    row = sweeps.find_sweep(store, sweep_id)
    result = tallies.convergence(
        store, row, points=points, method=choice.method, confidence=choice.confidence
    )
    return etag_json(request, result, ConvergenceOut)
