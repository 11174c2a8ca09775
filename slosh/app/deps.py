"""Every FastAPI dependency in one place: settings, store, API key, paging, ETags, the
query-parameter check and the run filters."""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from fastapi import Depends, Query, Request
from fastapi.dependencies.models import Dependant
from fastapi.responses import Response
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, BeforeValidator

from slosh.scenario.units import with_unit
from slosh.settings import Settings
from slosh.store import TERMINATIONS, RunStatus, Store
from slosh.sweeps import intervals

from . import finite_json
from .problems import ApiError

_bearer = HTTPBearer(
    auto_error=False,
    description="Needed on mutating endpoints when SLOSH_API_KEY is set, and on every endpoint but"
    " /v1/health when SLOSH_PROTECT_READS is true as well.",
)


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    return request.app.state.store


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]


async def get_submitted_json(request: Request) -> Any:
    """The request body as the client sent it, parsed (strict_json.StrictRequest), before
    validation filled in defaults: what a sweep keeps as its `request`."""
    return getattr(request.state, "submitted_json", None)


SubmittedJson = Annotated[Any, Depends(get_submitted_json)]


async def require_api_key(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 unless the configured key (if any) is presented as a Bearer token."""
    if not settings.api_key:
        return
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise ApiError(
            401, "this endpoint needs Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer"}
        )
    if not hmac.compare_digest(credentials.credentials.encode(), settings.api_key.encode()):
        raise ApiError(
            401, "the API key is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'}
        )


async def require_read_key(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """With SLOSH_PROTECT_READS, reads need the key as well (every router but health's has this)."""
    if settings.protect_reads:
        await require_api_key(settings, credentials)


ApiKey = Depends(require_api_key)
ReadKey = Depends(require_read_key)


def declare_security(schema: dict, routes: Any, settings: Settings) -> None:
    """Make the OpenAPI document's bearer requirements say what this app enforces.

    FastAPI declares the bearer scheme on every operation whose dependencies read it, which
    is every operation but health's, whatever the settings: a client generated from the
    document would send a key that no one asked for. Here an operation keeps `security` only
    when its requests need the key: the mutating ones (ApiKey) when SLOSH_API_KEY is set, the
    reads (ReadKey) only under SLOSH_PROTECT_READS as well; without a key, no operation has
    one and `components.securitySchemes` loses the scheme.
    """
    name = _bearer.scheme_name
    needed = False
    for context in iter_route_contexts(routes):
        route = context.original_route
        if not isinstance(route, APIRoute) or not route.include_in_schema:
            continue
        calls = {d.call for d in _walk(route.dependant)}
        needs = bool(settings.api_key) and (
            require_api_key in calls or (settings.protect_reads and require_read_key in calls)
        )
        for method in context.methods or ():
            operation = schema.get("paths", {}).get(context.path_format, {}).get(method.lower())
            if operation is None:
                continue
            if needs:
                operation["security"] = [{name: []}]
                needed = True
            else:
                operation.pop("security", None)
    schemes = schema.get("components", {}).get("securitySchemes", {})
    if not needed:
        schemes.pop(name, None)
        if not schemes:
            schema.get("components", {}).pop("securitySchemes", None)


MAX_POSITION = 2**62  # keyset positions are SQLite integers (below 2**63); headroom for +1
MAX_TOKEN_LENGTH = 200


def _bad_token(why: str) -> ApiError:
    return ApiError(
        400,
        f"page_token is not a token this service issued ({why}); use next_page_token of the previous page",
        slug="invalid-page-token",
        errors=[{"loc": ["query", "page_token"], "msg": f"invalid page token: {why}"}],
    )


def _position(token: str) -> int:
    """The keyset position in a token, or a 400 naming page_token for anything else.

    Tokens are opaque base64 of {"k": position}: a client can forge one, so whatever it
    holds is checked here (an int in [0, 2**62)) and never reaches SQLite unchecked,
    which would raise OverflowError (a 500) for an integer over 2**63.
    """
    if len(token) > MAX_TOKEN_LENGTH:
        raise _bad_token(f"longer than {MAX_TOKEN_LENGTH} characters")
    try:
        data = json.loads(base64.urlsafe_b64decode(token.encode() + b"==="))
    except (ValueError, RecursionError):  # not base64, not UTF-8 or not JSON
        raise _bad_token("not base64 of JSON") from None
    position = data.get("k") if isinstance(data, dict) else None
    if type(position) is not int or not 0 <= position < MAX_POSITION:
        raise _bad_token("its position is not an integer in [0, 2**62)")
    return position


class Page:
    """`page_size` and an opaque `page_token` (a keyset position) from the query."""

    def __init__(self, page_size: int = 100, page_token: str | None = None) -> None:
        self.size = page_size
        self.position: int | None = _position(page_token) if page_token else None

    @staticmethod
    def token(position: int) -> str:
        return base64.urlsafe_b64encode(json.dumps({"k": position}).encode()).decode().rstrip("=")


async def page_params(
    page_size: Annotated[int, Query(ge=1, le=1000, description=with_unit("count", "Items per page."))] = 100,
    page_token: Annotated[
        str | None,
        Query(description="From `next_page_token`; anything else is a 400 naming page_token."),
    ] = None,
) -> Page:
    """The page a query asks for (an async dependency: FastAPI runs a plain one in a thread)."""
    return Page(page_size, page_token)


PageDep = Annotated[Page, Depends(page_params)]


def etag_json(
    request: Request, payload: Any, model: type[BaseModel] | None, status_code: int = 200
) -> Response:
    """JSON with an ETag over its bytes; 304 when If-None-Match already has it.

    The payload is validated by `model` (the route's response_model) first, as FastAPI does
    for the routes that return data: what is sent is what the OpenAPI document promises,
    with nothing added (exclude_unset: a field the payload leaves out stays out). None skips
    this, for a payload built to the model by construction whose size makes validating it
    cost as much as sending it (a run's history: up to SLOSH_MAX_HISTORY_POINTS values).
    Non-finite floats are written as null (finite_json.py): a stored NaN never makes a read a 500.
    """
    if model is not None:
        payload = model.model_validate(payload).model_dump(mode="json", exclude_unset=True)
    body = finite_json.dumps(payload).encode()
    tag = 'W/"' + hashlib.sha256(body).hexdigest()[:32] + '"'
    wanted = request.headers.get("if-none-match")
    if wanted:
        candidates = {c.strip() for c in wanted.split(",")}
        if "*" in candidates or tag in candidates or tag[2:] in candidates:
            return Response(status_code=304, headers={"ETag": tag})
    return Response(
        content=body, status_code=status_code, media_type="application/json", headers={"ETag": tag}
    )


# ----- interval choice (tally, convergence) -------------------------------------------------


@dataclass(frozen=True)
class IntervalChoice:
    """The interval method and confidence a request asks for (slosh.sweeps.intervals)."""

    method: str
    confidence: float


async def interval_choice(
    method: Annotated[
        Literal[intervals.METHODS], Query(description="Interval method of every `interval`.")
    ] = intervals.DEFAULT_METHOD,
    confidence: Annotated[
        float,
        Query(
            allow_inf_nan=False,
            json_schema_extra={"enum": list(intervals.CONFIDENCES)},
            description=f"Confidence level of every `interval`, one of {list(intervals.CONFIDENCES)}.",
        ),
    ] = intervals.DEFAULT_CONFIDENCE,
) -> IntervalChoice:
    """`method=` and `confidence=`; a confidence not offered is a 422 naming it."""
    if confidence not in intervals.CONFIDENCES:
        msg = f"confidence must be one of {list(intervals.CONFIDENCES)}"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", "confidence"], "msg": msg}])
    return IntervalChoice(method, confidence)


IntervalDep = Annotated[IntervalChoice, Depends(interval_choice)]


# ----- query parameters: none is ever silently ignored --------------------------------------
#
# A route's query parameters are those its signature and dependencies declare, plus, where
# it depends on `factor_levels`, the sweep's factor names (`?fill=3&sequence=original`) and,
# where it depends on `sample_terms`, the `sample.NAME<op>VALUE` terms. Anything else is a
# 422 naming it: a misspelt filter must never answer as if it were not there.


@dataclass(frozen=True)
class QueryShape:
    """What the query of one route may hold."""

    declared: frozenset[str]
    repeatable: frozenset[str]  # the declared ones that take a list (`by`); others come once
    factor_levels: bool  # names not declared are factor levels, checked against the sweep
    sample_terms: bool  # `sample.` terms are drawn-value filters, parsed from the raw query


def _walk(dependant: Dependant):
    yield dependant
    for sub in dependant.dependencies:
        yield from _walk(sub)


def query_shape(route: APIRoute) -> QueryShape:
    """The query parameters `route` takes, from its dependency tree (a handful of nodes)."""
    parts = list(_walk(route.dependant))
    calls = {d.call for d in parts}
    params = [p for d in parts for p in d.query_params]
    declared = frozenset(p.alias for p in params)
    repeatable = frozenset(p.alias for p in params if _is_list(p.field_info.annotation))
    return QueryShape(declared, repeatable, factor_levels in calls, sample_terms in calls)


def _is_list(annotation: Any) -> bool:
    """Whether a parameter's annotation takes a list (`list[str] | None`, Annotated or not)."""
    if typing.get_origin(annotation) in (list, tuple, set, frozenset):
        return True
    return any(_is_list(a) for a in typing.get_args(annotation))


def level_route_names(routes: Any) -> frozenset[str]:
    """Every parameter name declared by a route (of `routes`) that takes factor levels: a
    factor may not be named so, or `?status=...` would mean the run's status on /runs and
    the factor on /tally (the app factory keeps this set; submission checks names with it)."""
    shapes = [query_shape(r) for r in routes if isinstance(r, APIRoute)]
    return frozenset(n for shape in shapes if shape.factor_levels for n in shape.declared)


def _shape(request: Request) -> QueryShape:
    route = request.scope.get("route")
    if isinstance(route, APIRoute):
        return query_shape(route)
    return QueryShape(frozenset(), frozenset(), True, True)


async def get_reserved_factor_names(request: Request) -> frozenset[str]:
    return request.app.state.reserved_factor_names


ReservedFactorNames = Annotated[frozenset[str], Depends(get_reserved_factor_names)]


async def reject_unknown_query(request: Request) -> None:
    """A 422 naming the first query parameter an operation of the API does not take (every
    route has this; pages outside the OpenAPI document, the dashboard's and /docs, are let be)."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute) or not route.include_in_schema:
        return
    shape = query_shape(route)
    for key in request.query_params:
        if key in shape.declared:
            if key not in shape.repeatable and len(request.query_params.getlist(key)) > 1:
                msg = f"query parameter {key!r} is given more than once; give it once"
                raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])
            continue
        if key.startswith("sample."):
            if shape.sample_terms:
                continue
        elif shape.factor_levels:
            continue
        takes = sorted(shape.declared)
        if shape.factor_levels:
            takes.append("the sweep's factor names")
        if shape.sample_terms:
            takes.append("sample.NAME<op>VALUE")
        msg = f"unknown query parameter {key!r}; this endpoint takes: {', '.join(takes) or 'none'}"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])


async def factor_levels(request: Request) -> list[tuple[str, str]]:
    """The query's factor-level terms: every (name, value) the route does not declare, bar the
    `sample.` terms. slosh.app.services.run_filters.level_selection checks them against the sweep."""
    declared = _shape(request).declared
    pairs = request.query_params.multi_items()
    return [(k, v) for k, v in pairs if k not in declared and not k.startswith("sample.")]


FactorLevels = Annotated[list[tuple[str, str]], Depends(factor_levels)]


async def sample_terms(request: Request) -> str:
    """The raw query, for its `sample.NAME<op>VALUE` terms (slosh.app.services.run_filters.sample_filters
    parses them once the sweep's variables are known; `<` and `>` do not split as `=` does)."""
    return request.url.query


SampleTerms = Annotated[str, Depends(sample_terms)]


# ----- run filters (runs, their exports, tallies) ---------------------------------------------

def _true_or_false(value: object) -> object:
    """A boolean query parameter is `true` or `false` (any case), nothing else: pydantic
    would also take yes/no, on/off, 1/0, t/f, y/n, and `retrograde=yes` would filter when
    a misspelt `retrograde=ture` is refused."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    raise ValueError("a boolean query parameter is true or false")


# A boolean query parameter (Annotated with its Query(...) where used).
QueryBool = Annotated[bool, BeforeValidator(_true_or_false)]
OptionalQueryBool = Annotated[bool | None, BeforeValidator(_true_or_false)]

Termination = Literal[TERMINATIONS]  # the known `terminated_by` values (slosh.store); others are a 422


@dataclass(frozen=True)
class RunFilterTerms:
    """The run filters of a query as written; slosh.app.services.run_filters.resolve_filters turns them
    into the store's filters once the sweep's factors and variables are known."""

    status: RunStatus | None
    retrograde: bool | None
    terminated_by: str | None
    incomplete: bool | None
    levels: list[tuple[str, str]]
    query: str  # the raw query, for its `sample.NAME<op>VALUE` terms


async def run_filters(
    levels: FactorLevels,
    query: SampleTerms,
    status: Annotated[RunStatus | None, Query()] = None,
    retrograde: Annotated[OptionalQueryBool, Query(description="Only runs whose summary says so.")] = None,
    terminated_by: Annotated[
        Termination | None, Query(description="Only runs that ended this way (summary `terminated_by`).")
    ] = None,
    incomplete: Annotated[
        OptionalQueryBool,
        Query(description="Only runs that ended early (true) or reached their end (false)."),
    ] = None,
) -> RunFilterTerms:
    """The run filters of `GET .../runs`, its exports and the tally: these four, factor levels
    (`?fill=3&sequence=original`) and drawn values (`sample.C_f>=300`)."""
    return RunFilterTerms(status, retrograde, terminated_by, incomplete, levels, query)


RunFilters = Annotated[RunFilterTerms, Depends(run_filters)]


# ----- a history window (one run's history and a sweep's history exports) --------------------

Channels = Annotated[str | None, Query(max_length=1000, description="Comma-separated channel names.")]
WindowStart = Annotated[
    float | None, Query(allow_inf_nan=False, description=with_unit("time", "Window start time."))
]
WindowEnd = Annotated[
    float | None, Query(allow_inf_nan=False, description=with_unit("time", "Window end time."))
]
