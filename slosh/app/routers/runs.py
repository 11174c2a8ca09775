"""Runs: detail and time histories (columnar JSON or CSV)."""

from __future__ import annotations

from fastapi import Request, Response

from .. import exports
from ..deps import Channels, SettingsDep, StoreDep, WindowEnd, WindowStart, etag_json
from ..problems import ApiError, problem_responses
from ..schemas import HistoryOut, RunDetail
from ..services import histories
from . import data_router

router = data_router(prefix="/v1/runs", tags=["runs"])


@router.get(
    "/{run_id}",
    response_model=RunDetail,
    responses={304: {"description": "Not modified"}, **problem_responses(404)},
)
def read_run(run_id: str, request: Request, store: StoreDep) -> Response:
    """Resolved scenario, factor values, status, summary, error and attempts (ETag; 304)."""
    run = store.get_run(run_id)
    if run is None:
        raise ApiError(404, f"no run {run_id!r}")
    return etag_json(request, run, RunDetail)


@router.get(
    "/{run_id}/history",
    response_model=HistoryOut,
    responses={
        200: {"content": {"text/csv": {"schema": {"type": "string"}}}},
        **problem_responses(404, 409, 413, 422),
    },
)
def read_history(
    run_id: str,
    request: Request,
    store: StoreDep,
    settings: SettingsDep,
    channels: Channels = None,
    start: WindowStart = None,
    end: WindowEnd = None,
) -> Response:
    """Columnar JSON; `Accept: text/csv` gives CSV."""
    history = histories.select_history(
        histories.load_history(store, run_id), channels, start, end, settings.max_history_points
    )
    if exports.negotiated(request.headers.get("accept", ""), (exports.CSV_MEDIA_TYPE,)) is not None:
        return Response(histories.history_csv(history), media_type="text/csv", headers={"Vary": "Accept"})
    # HistoryOut by construction (histories.history_json); not validated again: 200,000 values
    response = etag_json(request, histories.history_json(run_id, history), None)
    response.headers["Vary"] = "Accept"
    return response
