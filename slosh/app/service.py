"""What the routes do, kept out of the routes: submission, resources, tallies, histories."""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
import uuid
from typing import Any
from urllib.parse import unquote_plus

import numpy as np
from pydantic import ValidationError

from slosh.presets import get_preset, preset_names
from slosh.provenance import environment
from slosh.settings import Settings
from slosh.store import IdempotencyMismatchError, NewRun, RunStatus, Store, TallyCounts
from slosh.store.blobs import StoredHistory, decode
from slosh.sweeps import Grid, GridError, SweepRequest, intervals, sensitivity, storage
from slosh.sweeps import convergence as running
from slosh.sweeps import dispersions as sampling
from slosh.sweeps import history as history_modes
from slosh.sweeps.dispersion_models import Dispersions
from slosh.sweeps.grid import Plan
from slosh.sweeps.verification import verify_runs

from .deps import RunFilterTerms
from .problems import ApiError
from .strict_json import MAX_DEPTH, TooDeepError, loads_query, nesting_depth

STATES = tuple(RunStatus)
ROLE_BUCKETS = ("runs", "nominal", "verify")  # a sweep's run counts, by RunRole.bucket


def _counts(by_state: dict[str, int]) -> dict[str, int]:
    return {"total": sum(by_state.values()), **{s.value: by_state.get(s, 0) for s in STATES}}


def sweep_status(row: dict) -> RunStatus:
    """A sweep's state, named as a run's: from the run counts of its grid and nominal runs.

    The runs a stop rule cancelled beyond the stop (`not_needed`) count as neither failed
    nor cancelled: a sweep that stopped early and has no other failure succeeded.
    """
    merged = {s: sum(row["counts"][k][s] for k in ROLE_BUCKETS) for s in STATES}
    if row["cancelled"]:
        return RunStatus.CANCELLED
    if merged[RunStatus.QUEUED] + merged[RunStatus.RUNNING] == 0 and not _stop_unjudged(row):
        not_needed = sum(row.get("not_needed", {}).values())
        failed = merged[RunStatus.FAILED] + merged[RunStatus.CANCELLED] - not_needed
        return RunStatus.SUCCEEDED if failed == 0 else RunStatus.FAILED
    if merged[RunStatus.RUNNING] or merged[RunStatus.SUCCEEDED] or merged[RunStatus.FAILED]:
        return RunStatus.RUNNING
    return RunStatus.QUEUED


def _stop_unjudged(row: dict) -> bool:
    """A stop rule that has not judged every prefix length yet: the sweep is still running
    (its judgement, moments after its last run, may stop it and cancel runs)."""
    if row.get("stop_rule") is None or row.get("stopped_at") is not None or row["cancelled"]:
        return False
    return row.get("stop_checked", 0) < sum(row["counts"]["runs"].values())


def ended_early_warnings(ended_early: dict[str, dict[str, int]]) -> list[str]:
    """One line per way of ending early, with its count: an incomplete run never passes silently."""
    out = []
    for kind, what in (("runs", "run"), ("nominal", "nominal run"), ("verify", "verify run")):
        for terminated_by, n in ended_early.get(kind, {}).items():
            out.append(f"{n} {what}{'' if n == 1 else 's'} ended early: {terminated_by}")
    return out


COMPUTE_READY, COMPUTE_WARMING, COMPUTE_NONE = "ready", "warming", "no workers"


def live_workers(store: Store, settings: Settings) -> list[dict]:
    """The workers seen within the lease window (or three heartbeats, if longer)."""
    return store.live_workers(max(settings.lease_seconds, 3 * settings.heartbeat_seconds))


def compute_state(workers: list[dict]) -> str:
    """Whether a run queued now can start: a worker takes work ("ready"), every worker is
    still readying the fast engine ("warming"), or none is running ("no workers")."""
    if any(w["state"] != "warming" for w in workers):
        return COMPUTE_READY
    return COMPUTE_WARMING if workers else COMPUTE_NONE


def not_ready_warning(workers: list[dict]) -> str | None:
    """The line a sweep accepted while no worker takes work carries; None when one does."""
    state = compute_state(workers)
    if state == COMPUTE_READY:
        return None
    if state == COMPUTE_NONE:
        return "no worker is running: the runs wait in the queue until one starts (GET /v1/health)"
    since = min(w["started_at"] for w in workers)
    return (
        f"no worker is ready yet: {len(workers)} readying the fast engine (compiling it, or loading"
        f" numba's cache) since {since}; the runs wait in the queue (GET /v1/health)"
    )


def sweep_resource(row: dict) -> dict:
    """The sweep resource (docs/service.md), with `warnings` (empty when every run reached its end)."""
    return {
        "id": row["id"],
        "name": row["name"],
        "status": sweep_status(row),
        "runs": _counts(row["counts"]["runs"]),
        "nominal": _counts(row["counts"]["nominal"]),
        "verify": _counts(row["counts"]["verify"]),
        "engine": row["engine"],
        "history": history_modes.mode_of(row["history"]),
        "factors": row["factors"],
        "created_at": row["created_at"],
        "started_at": row["started_at"],
        "finished_at": row["finished_at"],
        "warnings": ended_early_warnings(row["ended_early"]),
        "request": row["request"],
        "provenance": row["provenance"],
        "stop": stop_resource(row),
    }


def stop_resource(row: dict) -> dict | None:
    """The sweep's stop rule (request stop_when, with its prefix `step`), the prefix length it
    stopped at (null while it has not) and how many grid runs beyond it were not needed
    (cancelled); null for a sweep without a rule (docs/service.md, "Convergence and stopping early")."""
    if row.get("stop_rule") is None:
        return None
    return {
        "rule": row["stop_rule"],
        "stopped_at": row["stopped_at"],
        "not_needed": row.get("not_needed", {}).get("runs", 0),
    }


# Request fields added after idempotency keys existed: left out of the hash when unset, so
# that a request sent again after an upgrade keeps its hash.
_LATER_FIELDS = ("dispersions", "stop_when", "verify")


def _request_hash(request: SweepRequest) -> str:
    doc = request.model_dump(mode="json")
    for name in _LATER_FIELDS:
        if doc[name] is None:
            del doc[name]
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def submit_sweep(
    store: Store,
    settings: Settings,
    request: SweepRequest,
    idempotency_key: str | None,
    *,
    submitted: Any = None,
    reserved_names: frozenset[str] = frozenset(),
) -> tuple[dict, bool]:
    """Expand, validate and insert a sweep with all its runs; (sweep resource, created).

    The sweep keeps `submitted`, the request as the client wrote it (default: the validated
    one), so that posting it again is posting the same thing, whatever defaults a later
    version fills in differently.

    What can be refused from the request alone is refused first (the run count, the
    expansion's cost: SLOSH_MAX_EXPANSION_VALUES); then the runs are made one at a time
    and streamed into the store inside the transaction that inserts the sweep (grid runs,
    nominal baselines, verify re-runs, in that order), so memory does not grow with them.
    An invalid run, an interval that does not suit a run, or the storage estimate
    (checked once the last run is made) raises there, and the transaction stores nothing.
    """
    dispersions = request.dispersions
    if request.preset is not None:
        if request.preset not in preset_names():
            raise ApiError(
                422,
                f"unknown preset {request.preset!r}; known: {preset_names()}",
                slug="validation",
                errors=[{"loc": ["body", "preset"], "msg": f"unknown preset; known: {preset_names()}"}],
            )
        preset = get_preset(request.preset)
        base = preset["scenario"]
        try:
            grid = request.grid if request.grid is not None else Grid.model_validate(preset["grid"])
            if dispersions is None and preset.get("dispersions") is not None:
                dispersions = Dispersions.model_validate(preset["dispersions"])
        except ValidationError as error:  # a broken preset is our bug, not the client's
            raise RuntimeError(f"preset {request.preset} is invalid: {error}") from error
    else:
        assert request.scenario is not None
        base = request.scenario.model_dump(mode="json")
        grid = request.grid if request.grid is not None else Grid()
    _check_monte_carlo_parts(request, dispersions)
    _check_factor_names(grid, reserved_names)
    try:
        plan = Plan(
            base,
            grid,
            include_nominal=request.include_nominal,
            max_runs=settings.max_runs_per_sweep,
            dispersions=dispersions,
            max_values=settings.max_expansion_values,
            verify_fraction=None if request.verify is None else request.verify.fraction,
        )
    except GridError as error:
        raise _grid_problem(error) from None
    digest = _request_hash(request)  # after the cheap refusals: it dumps the whole request
    spec = history_modes.spec_of(request.history)
    tally = StorageTally(settings, spec)

    def runs():
        try:
            for r in plan.grid_runs():
                yield tally.add(NewRun(r.index, False, r.factors, r.levels, r.scenario, r.sample))
            for r in plan.nominal_runs():
                yield tally.add(NewRun(r.index, True, r.factors, r.levels, r.scenario, r.sample))
            if request.verify is not None:
                seed = request.verify.seed if request.verify.seed is not None else dispersions.seed
                for r in verify_runs(plan.runs, request.verify, seed, request.engine):
                    yield tally.add(NewRun(r.index, False, r.factors, r.levels, r.scenario, r.sample, True))
        except GridError as error:
            raise _grid_problem(error) from None
        tally.finish()  # inside the transaction: a refusal here stores nothing

    stop_rule = None
    if request.stop_when is not None:
        stop_rule = {**request.stop_when.model_dump(mode="json"), "step": plan.cells}
    try:
        sweep_id, created = store.create_sweep(
            sweep_id=uuid.uuid4().hex,
            name=request.name,
            request=submitted if submitted is not None else request.model_dump(mode="json"),
            factors=plan.factors,
            store_history=spec is not None,
            history=spec,
            engine=request.engine,
            runs=runs(),
            idempotency_key=idempotency_key,
            request_hash=digest,
            variables=sampling.variables_meta(dispersions, plan.units),
            stop_rule=stop_rule,
            provenance=environment(),
        )
    except IdempotencyMismatchError:
        raise idempotency_mismatch() from None
    row = store.get_sweep(sweep_id)
    assert row is not None
    return sweep_resource(row), created


def _check_factor_names(grid: Grid, reserved: frozenset[str]) -> None:
    """A 422 for a factor named like a query parameter of the endpoints that take factor
    levels (`status`, `by`, ...) or like a drawn-value term (`sample.x`): its name is how a
    query picks its levels, and there it would mean something else."""
    for i, factor in enumerate(grid.factors):
        if factor.name in reserved or factor.name.startswith("sample."):
            msg = (
                f"a factor may not be named {factor.name!r}: a query picks a factor's levels by its"
                " name, and this one is a query parameter already (or a drawn-value term); names"
                f" taken: {sorted(reserved)}"
            )
            raise ApiError(
                422,
                msg,
                slug="validation",
                errors=[{"loc": ["body", "grid", "factors", i, "name"], "msg": msg}],
            )


def _check_monte_carlo_parts(request: SweepRequest, dispersions: Dispersions | None) -> None:
    """What stop_when and verify need, once a preset's dispersions are known (models.py
    checks the same for a request without a preset)."""
    if dispersions is not None:
        return
    if request.stop_when is not None:
        msg = "stop_when needs dispersions (this preset has none): a grid's index order is no random sample"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["body", "stop_when"], "msg": msg}])
    if request.verify is not None and request.verify.seed is None:
        msg = "verify needs a seed without dispersions (this preset has none)"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["body", "verify", "seed"], "msg": msg}])


def _grid_problem(error: GridError) -> ApiError:
    return ApiError(
        error.status,
        error.detail,
        slug="validation" if error.status == 422 else "too-large",
        errors=error.errors,
    )


class StorageTally:
    """The sweep's estimated stored bytes, summed as its runs stream by (`add`); `finish`
    raises a 422 for an interval that does not suit a run, a 413 above `max_sweep_bytes`
    (slosh.sweeps.storage says how it is estimated)."""

    def __init__(self, settings: Settings, spec: dict | None) -> None:
        self.settings, self.spec = settings, spec
        self.runs = self.estimate = 0
        self.why: str | None = None

    def add(self, run: NewRun) -> NewRun:
        if self.why is None:
            self.why = history_modes.interval_error(self.spec, [run.scenario], start=self.runs)
        self.estimate += storage.run_bytes(run.scenario, self.spec)
        self.runs += 1
        return run

    def finish(self) -> int:
        """The estimate, once every run has been added; or the 422 or 413."""
        check_storage(self.settings, self.spec, self.runs, self.estimate, self.why)
        return self.estimate


def check_storage(settings: Settings, spec: dict | None, runs: int, estimate: int, why: str | None) -> None:
    """422 for an interval that does not suit a run (`why`), 413 when the estimate of `runs`
    runs is above `max_sweep_bytes`."""
    if why is not None:
        errors = [{"loc": ["body", "history", "interval"], "msg": why}]
        raise ApiError(422, why, slug="validation", errors=errors)
    if estimate > settings.max_sweep_bytes:
        detail = (
            f"this sweep would store about {storage.human(estimate)} ({estimate} bytes, {runs} runs"
            f" with history {json.dumps(history_modes.mode_of(spec))}); the limit is"
            f" {storage.human(settings.max_sweep_bytes)} ({settings.max_sweep_bytes} bytes,"
            ' SLOSH_MAX_SWEEP_BYTES). To fit, store less of each history: "history": "summary"'
            ' (no histories), or {"channels": [...], "interval": s} (fewer channels, a coarser'
            " grid), or submit fewer runs"
        )
        raise ApiError(
            413,
            detail,
            slug="too-large",
            errors=[{"loc": ["body", "history"], "msg": f"{estimate} bytes > {settings.max_sweep_bytes}"}],
        )


def idempotency_mismatch() -> ApiError:
    return ApiError(
        422,
        "this Idempotency-Key was already used with a different request body",
        slug="idempotency-key-reused",
        errors=[{"loc": ["header", "Idempotency-Key"], "msg": "key reused with another body"}],
    )


def find_sweep(store: Store, sweep_id: str) -> dict:
    row = store.get_sweep(sweep_id)
    if row is None:
        raise ApiError(404, f"no sweep {sweep_id!r}")
    return row


def tally(
    store: Store,
    row: dict,
    by: list[str],
    *,
    levels: dict[int, int] | None = None,
    sample: list[tuple[str, str, Any]] = (),
    method: str = intervals.DEFAULT_METHOD,
    confidence: float = intervals.DEFAULT_CONFIDENCE,
) -> dict:
    """Marginals for every `by` factor, the cross table of the first two, and summary statistics,
    over the grid runs at `levels` whose drawn values pass `sample` (default all); every count
    with its fraction and interval (slosh.sweeps.intervals)."""
    factors = row["factors"]
    names = [f["name"] for f in factors]
    positions = []
    for i, name in enumerate(by):
        if name not in names:
            raise ApiError(
                422,
                f"unknown factor {name!r}; this sweep's factors: {names}",
                slug="validation",
                errors=[{"loc": ["query", "by", i], "msg": f"unknown factor; known: {names}"}],
            )
        if names.index(name) not in positions:
            positions.append(names.index(name))
    raw = store.tally(row["seq"], positions, levels=levels, sample=sample)

    def _cell(counts: TallyCounts | None) -> dict:
        return _tally_cell(counts, method, confidence)

    out_by = {}
    for pos in positions:
        counts = raw["marginals"][pos]
        out_by[names[pos]] = [
            {"level": level, **_cell(counts.get(j))} for j, level in enumerate(factors[pos]["levels"])
        ]
    cross = None
    if raw["cross"] is not None:
        a, b = positions[0], positions[1]
        cells = [
            {"levels": [la, lb], **_cell(raw["cross"].get((i, j)))}
            for i, la in enumerate(factors[a]["levels"])
            for j, lb in enumerate(factors[b]["levels"])
        ]
        cross = {"factors": [names[a], names[b]], "cells": cells}
    verify_counts = row["counts"]["verify"]
    verify_pending = verify_counts[RunStatus.QUEUED] + verify_counts[RunStatus.RUNNING]
    return {
        **_cell(raw["total"]),
        # final only once the verify re-runs are done too: they move runs to `unsettled`
        "complete": raw["pending"] == 0 and verify_pending == 0,
        "pending": raw["pending"],
        "by": out_by,
        "cross": cross,
        "stats": raw["stats"],
        "verify": _verification(store, row, method, confidence),
    }


def _verification(store: Store, row: dict, method: str, confidence: float) -> dict | None:
    """How often the tightened re-runs disagree with their grid runs (slosh.sweeps.verification).

    A pair counts when both runs succeeded and both answers are known (flagged, or
    complete); `flag_changes` are the counted pairs whose retrograde flags differ.
    """
    counts = row["counts"]["verify"]
    total = sum(counts.values())
    if total == 0:
        return None
    pairs = store.verify_pairs(row["seq"])
    known = [(rg, rv) for _, rg, ig, rv, iv, _ in pairs if (rg or not ig) and (rv or not iv)]
    changes = sum(1 for rg, rv in known if rg != rv)
    compared = [pair[-1] for pair in pairs if (pair[1] or not pair[2]) and (pair[3] or not pair[4])]
    spreads = sorted(s for s in (c["closest_approach_spread"] for c in compared) if s is not None)
    interval = intervals.retrograde_interval(
        changes, len(known) - changes, method=method, confidence=confidence
    )
    return {
        "runs": total,
        "pending": counts[RunStatus.QUEUED] + counts[RunStatus.RUNNING],
        "verified": len(known),
        "flag_changes": changes,
        "fraction": intervals.fraction(changes, len(known) - changes),
        "interval": None if interval is None else interval.as_dict(),
        "settled": sum(c["settled"] for c in compared),
        "event_count_changes": sum(bool({"contacts", "separations"} & set(c["changed"])) for c in compared),
        "closest_approach_spread": {
            "runs": len(spreads),
            "median": float(np.median(spreads)) if spreads else None,
            "max": spreads[-1] if spreads else None,
        },
    }


def convergence(
    store: Store,
    row: dict,
    *,
    points: int = running.DEFAULT_POINTS,
    method: str = intervals.DEFAULT_METHOD,
    confidence: float = intervals.DEFAULT_CONFIDENCE,
) -> dict:
    """The running estimate in run-index order (slosh.sweeps.convergence), with the stop rule.

    The prefix step is the stop rule's; without a rule it is the grid's cell count for a
    sweep with dispersions (a point per whole replica), else 1.
    """
    if row.get("stop_rule"):
        step = int(row["stop_rule"].get("step", 1))
    elif row.get("variables"):
        step = math.prod(len(f["levels"]) for f in row["factors"])
    else:
        step = 1
    result = running.convergence(
        store.outcome_rows(row["seq"]),
        step=step,
        stopped_at=row.get("stopped_at"),
        points=points,
        method=method,
        confidence=confidence,
    )
    return {**result, "stop": stop_resource(row)}


def _tally_cell(counts: TallyCounts | None, method: str, confidence: float) -> dict:
    """runs, retrograde, incomplete, not_retrograde and failed of one tally cell (zeros for
    an empty one), its retrograde fraction over the runs whose answer is known, and its
    interval over every succeeded and failed run, widened for the unknown ones (None for
    a cell without runs)."""
    counts = counts or TallyCounts(0, 0, 0, 0, 0)
    interval = intervals.retrograde_interval(
        counts.retrograde, counts.not_retrograde, counts.unknown, method=method, confidence=confidence
    )
    return {
        **counts._asdict(),
        "fraction": intervals.fraction(counts.retrograde, counts.not_retrograde),
        "interval": None if interval is None else interval.as_dict(),
    }


# A drawn-value filter of `GET .../runs`, as written in the query: sample.C_f>=300.
_SAMPLE_FILTER = re.compile(
    r"^sample\.(?P<name>[A-Za-z_][A-Za-z0-9_\-]*)(?P<op><=|>=|!=|<|>|=)(?P<value>.*)$"
)


def sample_filters(
    query: str, variables: list[dict], factors: list[dict] = ()
) -> list[tuple[str, str, Any]]:
    """The (JSON path, operator, value) triples of the `sample.NAME<op>VALUE` terms of a
    raw query string; a 422 naming the term for an unknown variable or a bad value (a
    grid factor's name gets a pointer to `NAME=LEVEL`, how a factor is chosen).

    A rotation compares by its angle (degrees), a ball point by its axial coordinate.
    """
    kinds = {v["name"]: v["kind"] for v in variables}
    out = []
    for term in query.split("&"):
        term = unquote_plus(term)
        if not term.startswith("sample."):
            continue
        match = _SAMPLE_FILTER.match(term)

        def bad(msg: str, term: str = term) -> ApiError:
            return ApiError(422, msg, slug="validation", errors=[{"loc": ["query", term], "msg": msg}])

        if match is None:
            raise bad(f"{term!r} is not a filter sample.NAME<op>VALUE with op one of = != < <= > >=")
        name, op, text = match["name"], match["op"], match["value"]
        if text[:1] in ("<", ">", "=", "!"):  # sample.x=>0, sample.x==0: a typo, not a value "=0"
            raise bad(f"{term!r} is not a filter sample.NAME<op>VALUE with op one of = != < <= > >=")
        if name not in kinds:
            if name in {f["name"] for f in factors}:
                raise bad(
                    f"{name!r} is a grid factor of this sweep, not a dispersed variable: choose its"
                    f" levels with {name}=LEVEL (sample.NAME terms compare Monte Carlo draws)"
                )
            raise bad(f"this sweep has no dispersed variable {name!r}; its variables: {list(kinds)}")
        try:
            value = loads_query(text)
        except TooDeepError as error:
            raise bad(f"the value of sample.{name} is {error}; compare with a number or a string") from None
        except ValueError:  # not JSON: a string (a choice's value)
            value = text
        if isinstance(value, (dict, list)) or value is None:
            raise bad(f"compare sample.{name} with a number or a string, not {text!r}")
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if isinstance(value, int) and numeric and not -(2**63) <= value < 2**63:
            try:
                value = float(value)  # beyond SQLite's integers (a drawn value is a double anyway)
            except OverflowError:  # beyond a double as well: refused as infinite, below
                value = math.inf if value > 0 else -math.inf
        if op not in ("=", "!=") and not numeric:
            raise bad(f"{op} needs a number, not {text!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise bad(f"{text!r} is not a finite number")
        suffix = {"rotation": ".angle_deg", "ball": "[0]"}.get(kinds[name], "")
        out.append((f'$."{name}"{suffix}', op, value))
    return out


def resolve_filters(terms: RunFilterTerms, row: dict) -> dict:
    """The store's run filters (Store.list_runs) for the terms of a query on this sweep: a 422
    naming the parameter for an unknown factor, level or drawn variable."""
    return {
        "status": terms.status,
        "retrograde": terms.retrograde,
        "terminated_by": terms.terminated_by,
        "incomplete": terms.incomplete,
        "levels": level_selection(row, terms.levels),
        "sample": sample_filters(terms.query, row["variables"], row["factors"]),
    }


def level_selection(row: dict, query: list[tuple[str, str]]) -> dict[int, int]:
    """Factor levels chosen by the query (`?sequence=original&fill=3`): position -> level
    index; a 422 naming the parameter for an unknown factor or level, or a factor given twice."""
    names = [f["name"] for f in row["factors"]]
    out = {}
    for key, text in query:
        if key in names and names.index(key) in out:
            msg = f"factor {key!r} is given twice; choose one level of it"
            raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])
        if key not in names:
            msg = f"{key!r} is not a factor of this sweep; its factors: {names}"
            raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])
        pos = names.index(key)
        levels = row["factors"][pos]["levels"]
        j = level_index(row["factors"][pos], text)
        if j is None and nesting_depth(text) > MAX_DEPTH:
            msg = f"factor {key!r}: the value is nested deeper than {MAX_DEPTH} levels, as no level is"
            raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])
        if j is None:
            msg = f"factor {key!r} has no level {text!r}; its levels: {levels}"
            raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", key], "msg": msg}])
        out[pos] = j
    return out


def level_index(factor: dict, text: str) -> int | None:
    """The index of the level of `factor` that `text` names (its label, its value as a
    number: `?fill=3`, `?C_f=300.0`, or a list or object value as JSON: `?w=[0,0,0.001]`),
    or None."""
    try:
        parsed = loads_query(text)
    except ValueError:  # not JSON, or nested too deep (TooDeepError): no list or object level
        parsed = None
    for j, level in enumerate(factor["levels"]):
        if str(level) == text:
            return j
        if isinstance(level, list | dict) and parsed == level:
            return j
        if isinstance(level, bool):
            if text.lower() == str(level).lower():  # ?flag=true
                return j
        elif isinstance(level, int | float):
            try:
                if float(text) == float(level):
                    return j
            except (ValueError, OverflowError):  # not a number, or beyond a double
                pass
    return None


def sensitivity_of(store: Store, row: dict, query: list[tuple[str, str]]) -> dict:
    """Sensitivity over the grid runs at the chosen factor levels (all of them by default).

    With dispersions, every grid cell has the same draws: tested over several cells, each
    draw counts once per cell, so a note says so (choose a level of every factor to test
    within one cell).
    """
    chosen = level_selection(row, query)
    rows = [r for r in store.outcome_rows(row["seq"]) if all(r["levels"][p] == j for p, j in chosen.items())]
    result = sensitivity.sensitivity(row["factors"], row["variables"], rows)
    names = [f["name"] for f in row["factors"]]
    result["selection"] = {names[p]: row["factors"][p]["levels"][j] for p, j in chosen.items()}
    cells = math.prod(len(f["levels"]) for p, f in enumerate(row["factors"]) if p not in chosen)
    if row["variables"] and cells > 1:
        result["notes"].append(
            f"the {cells} grid cells tested together share their draws: each draw is counted once per"
            " cell, which makes the variables' p-values too small and mixes their effect across cells;"
            " choose a level of every factor (?factor=level) to test within one cell"
        )
    return result


def load_history(store: Store, run_id: str) -> StoredHistory:
    run = store.get_run(run_id)
    if run is None:
        raise ApiError(404, f"no run {run_id!r}")
    blob = store.get_history_blob(run_id)
    if blob is None:
        if run["status"] in RunStatus.ACTIVE:
            raise ApiError(409, f"run {run_id} is {run['status']}; its history is not there yet")
        raise ApiError(
            404, f"run {run_id} has no stored history (status {run['status']}, or history 'summary')"
        )
    return decode(blob)


def _columns(name: str, unit: str | None, a: np.ndarray) -> list[str]:
    suffix = f" [{unit}]" if unit else ""
    if a.ndim == 1:
        return [f"{name}{suffix}"]
    return [f"{name}_{k + 1}{suffix}" for k in range(a.shape[1])]


def select_history(
    history: StoredHistory, channels: str | None, start: float | None, end: float | None, max_points: int
) -> StoredHistory:
    """The channels and time window asked for; 422 for an unknown channel, 413 over the limit."""
    known = list(history.channels)
    if channels:
        wanted = [c.strip() for c in channels.split(",") if c.strip()]
        unknown = [c for c in wanted if c not in history.channels]
        if unknown:
            raise ApiError(
                422,
                f"unknown channel(s) {unknown}; known channels: {known}",
                slug="validation",
                errors=[{"loc": ["query", "channels"], "msg": f"unknown {unknown}; known: {known}"}],
            )
    else:
        wanted = known
    t = history.t
    lo = 0 if start is None else int(np.searchsorted(t, start, side="left"))
    hi = len(t) if end is None else int(np.searchsorted(t, end, side="right"))
    hi = max(lo, hi)
    rows = hi - lo
    width = 1 + sum(int(np.prod(history.channels[c].shape[1:])) for c in wanted)
    if rows * width > max_points:
        raise ApiError(
            413,
            f"this history request has {rows * width} values ({rows} samples x {width} columns);"
            f" the limit is "
            f"{max_points}: narrow it with channels=, start= and end=",
            slug="too-large",
        )
    events = [
        e
        for e in history.events
        if (start is None or e.get("t", 0) >= start) and (end is None or e.get("t", 0) <= end)
    ]
    return StoredHistory(
        t=t[lo:hi],
        channels={c: history.channels[c][lo:hi] for c in wanted},
        units={k: v for k, v in history.units.items() if k in wanted or k == "t"},
        events=events,
    )


def _plain(a: np.ndarray) -> list[Any]:
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        return np.where(np.isfinite(a), a, None).tolist()
    return a.tolist()


def history_json(run_id: str, h: StoredHistory) -> dict:
    return {
        "run_id": run_id,
        "t": _plain(h.t),
        "channels": {name: _plain(a) for name, a in h.channels.items()},
        "units": h.units,
        "events": h.events,
    }


def history_csv(h: StoredHistory) -> str:
    """The engine's CSV layout: `t [s]`, then `name [unit]`; vectors as name_1, name_2, name_3."""
    header = ["t [s]"]
    blocks = [h.t.reshape(-1, 1).astype(float)]
    for name, a in h.channels.items():
        header += _columns(name, h.units.get(name), a)
        blocks.append(a.reshape(len(h.t), -1).astype(float))
    out = io.StringIO()
    out.write(",".join(header) + "\n")
    np.savetxt(out, np.hstack(blocks), delimiter=",", fmt="%.17g")
    return out.getvalue()
