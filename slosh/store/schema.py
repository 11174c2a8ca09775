"""The schema: its migrations, the states of a run, and the column formats every store module shares.

Why it looks the way it does:
- The schema is versioned with `PRAGMA user_version`; `Database` migrates it forward on
  open, one list of statements per version (MIGRATIONS[n] takes v`n` to v`n + 1`).
- Summaries keep the fields that are tallied in their own columns, so tallies are SQL
  aggregates; histories are one compressed blob per run in their own table.
- How a run ended (`terminated_by`) and whether it is therefore incomplete are columns
  too (v2), so that tallies, filters and sweep warnings never count a run that ended early
  as if it had reached its end. Summaries stored before v2 (or by an engine before
  `incomplete` existed) get both derived on migration: no `terminated_by` means "duration".

SQL in the store spells run states and endings from the constants here, through f-strings
(`sql_literals`, `f"'{RunStatus.QUEUED}'"`): they are constants of this module, never input,
so nothing a caller sends is ever formatted into a statement.
"""

from __future__ import annotations

import enum
import json
from collections.abc import Iterable
from datetime import UTC, datetime
from typing import Any


class RunStatus(enum.StrEnum):
    """The state of a run (`runs.status`).

    A run is queued, then running under a worker's lease (`queue.py`), then finished one
    of three ways; a lease that expires or is released puts it back on the queue.
    """

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    # Not states but groups of them, as their plain string values (in this class body a
    # member's name still means its value).
    ACTIVE = enum.nonmember((QUEUED, RUNNING))  # on the queue or being computed
    FINISHED = enum.nonmember((SUCCEEDED, FAILED, CANCELLED))  # for good


class RunRole(enum.IntEnum):
    """What a run is for (`runs.nominal`, which kept its v1 name when a third role came).

    GRID runs are the sweep's own (what tallies count); NOMINAL runs its no-slosh
    baselines; VERIFY runs re-run the grid run of the same index at tighter solver
    settings, to measure how often integration error alone flips its retrograde flag.
    """

    GRID = 0
    NOMINAL = 1
    VERIFY = 2

    @property
    def bucket(self) -> str:
        """The key of this role's run counts in a sweep resource."""
        return {RunRole.GRID: "runs", RunRole.NOMINAL: "nominal", RunRole.VERIFY: "verify"}[self]


def sql_literals(values: Iterable[str]) -> str:
    """Constants as an SQL list of string literals: "'queued', 'running'" (never input)."""
    return ", ".join(f"'{value}'" for value in values)


def sql_marks(n: int) -> str:
    """`n` parameter marks for an IN list: "?,?,?"."""
    return ",".join("?" * n)


SQL_ACTIVE = sql_literals(RunStatus.ACTIVE)  # "'queued', 'running'"


# Summary fields kept in columns of `results` (and tallied in SQL).
SUMMARY_COLUMNS = (
    "retrograde_time",
    "min_separation_speed",
    "closest_approach",
    "cos_theta_negative_time",
    "final_separation_distance",
    "final_separation_speed",
)
# The summary columns a tally gives min, median and max of.
STAT_FIELDS = ("closest_approach", "retrograde_time", "min_separation_speed", "cos_theta_negative_time")
# How a run stopped by one of its limits (slosh.worker) ended: it failed, with no result.
BUDGET = "budget"
# How a run in which a number went non-finite (NaN, an infinity) ended: it failed at once.
NUMERICAL = "numerical"
# How a run can end (the summary's `terminated_by`, BUDGET or NUMERICAL), and the endings of a
# complete run: a run that ended any other way did not simulate all its time
# (`incomplete`). The one copy outside the engine, which owns them
# (slosh.engine.COMPLETE_ENDINGS, its driver's values): importing the engine here would
# load numba into the API process. tests/store checks that the two agree; a new engine
# ending must be added here to be accepted as a run filter.
TERMINATIONS = ("duration", "stop_radius", "event_limit", BUDGET, NUMERICAL)
COMPLETE_ENDINGS = ("duration", "stop_radius")
SQL_COMPLETE_ENDINGS = sql_literals(COMPLETE_ENDINGS)

MIGRATIONS: list[list[str]] = [
    # v1
    [
        """CREATE TABLE sweeps (
            seq INTEGER PRIMARY KEY AUTOINCREMENT,
            id TEXT NOT NULL UNIQUE,
            name TEXT,
            request TEXT NOT NULL,
            factors TEXT NOT NULL,
            store_history INTEGER NOT NULL,
            engine TEXT NOT NULL,
            idempotency_key TEXT UNIQUE,
            request_hash TEXT,
            cancelled INTEGER NOT NULL DEFAULT 0,
            created_at TEXT NOT NULL,
            started_at TEXT,
            finished_at TEXT)""",
        """CREATE TABLE runs (
            seq INTEGER PRIMARY KEY AUTOINCREMENT,
            id TEXT NOT NULL UNIQUE,
            sweep_seq INTEGER NOT NULL REFERENCES sweeps(seq) ON DELETE CASCADE,
            nominal INTEGER NOT NULL,
            idx INTEGER NOT NULL,
            factors TEXT NOT NULL,
            levels TEXT NOT NULL,
            scenario TEXT NOT NULL,
            status TEXT NOT NULL,
            attempt INTEGER NOT NULL DEFAULT 0,
            tries INTEGER NOT NULL DEFAULT 0,
            worker_id TEXT,
            lease_expires REAL,
            error TEXT,
            started_at TEXT,
            finished_at TEXT,
            UNIQUE (sweep_seq, nominal, idx))""",
        "CREATE INDEX runs_queue ON runs(status, seq)",
        "CREATE INDEX runs_sweep_status ON runs(sweep_seq, status)",
        """CREATE TABLE results (
            run_seq INTEGER PRIMARY KEY REFERENCES runs(seq) ON DELETE CASCADE,
            attempt INTEGER NOT NULL,
            worker_id TEXT,
            summary TEXT NOT NULL,
            retrograde INTEGER,
            retrograde_time REAL,
            min_separation_speed REAL,
            closest_approach REAL,
            cos_theta_negative_time REAL,
            final_separation_distance REAL,
            final_separation_speed REAL,
            created_at TEXT NOT NULL)""",
        """CREATE TABLE histories (
            run_seq INTEGER PRIMARY KEY REFERENCES runs(seq) ON DELETE CASCADE,
            blob BLOB NOT NULL)""",
        """CREATE TABLE workers (
            id TEXT PRIMARY KEY,
            pid INTEGER,
            host TEXT,
            started_at TEXT NOT NULL,
            last_seen REAL NOT NULL)""",
    ],
    # v2: how each run ended, derived for the results already stored (an explicit
    # `incomplete` in the summary wins; else it follows from `terminated_by`)
    [
        "ALTER TABLE results ADD COLUMN terminated_by TEXT NOT NULL DEFAULT 'duration'",
        "ALTER TABLE results ADD COLUMN incomplete INTEGER NOT NULL DEFAULT 0",
        "UPDATE results SET terminated_by = COALESCE(json_extract(summary, '$.terminated_by'), 'duration'),"
        " incomplete = CASE json_type(summary, '$.incomplete') WHEN 'true' THEN 1 WHEN 'false' THEN 0"
        " ELSE COALESCE(json_extract(summary, '$.terminated_by'), 'duration')"
        f" NOT IN ({SQL_COMPLETE_ENDINGS}) END",
    ],
    # v3: which claimed run a worker is computing right now (only that one is charged an
    # attempt when its worker dies), how a run without a result ended (a budget), and
    # what a sweep stores of each run's history (NULL: as store_history says)
    [
        "ALTER TABLE runs ADD COLUMN executing INTEGER NOT NULL DEFAULT 0",
        "ALTER TABLE runs ADD COLUMN terminated_by TEXT",
        "ALTER TABLE sweeps ADD COLUMN history TEXT",
    ],
    # v4: Monte Carlo dispersions: each run's drawn values (NULL for a grid run without
    # dispersions) and the sweep's dispersed variables (JSON, NULL without); a sweep's
    # stop rule (stop_when, JSON), the prefix length it stopped at, and the last
    # index-ordered prefix length (in runs) the rule has been checked for; runs may now have the
    # VERIFY role (RunRole) in `nominal`
    [
        "ALTER TABLE runs ADD COLUMN sample TEXT",
        "ALTER TABLE sweeps ADD COLUMN variables TEXT",
        "ALTER TABLE sweeps ADD COLUMN stop_rule TEXT",
        "ALTER TABLE sweeps ADD COLUMN stopped_at INTEGER",
        "ALTER TABLE sweeps ADD COLUMN stop_checked INTEGER NOT NULL DEFAULT 0",
    ],
    # v5: what accepted the sweep (slosh.provenance: versions, commit, CPU; JSON)
    [
        "ALTER TABLE sweeps ADD COLUMN provenance TEXT",
    ],
    # v6: what each worker is doing, as of its last heartbeat (slosh.worker: warming, idle,
    # computing, over budget), the run it computes and that run's compute seconds
    [
        "ALTER TABLE workers ADD COLUMN state TEXT NOT NULL DEFAULT 'idle'",
        "ALTER TABLE workers ADD COLUMN run_id TEXT",
        "ALTER TABLE workers ADD COLUMN compute_seconds REAL",
    ],
]
SCHEMA_VERSION = len(MIGRATIONS)


def _dump(value: Any) -> str:
    """JSON for a column. Non-finite numbers are refused (ValueError inside the write
    transaction, so nothing is stored): NaN is not JSON and would break every read."""
    return json.dumps(value, allow_nan=False)


def _load(text: str) -> Any:
    """A JSON column; a NaN or infinity stored by an older version reads as null."""
    return json.loads(text, parse_constant=lambda _name: None)


def utcnow() -> str:
    """ISO-8601 UTC timestamp with microseconds (sortable as text)."""
    return datetime.now(UTC).isoformat(timespec="microseconds").replace("+00:00", "Z")


def ending(summary: dict) -> tuple[str, bool]:
    """(terminated_by, incomplete) of a summary; older summaries lack one or both fields."""
    terminated_by = summary.get("terminated_by") or "duration"
    incomplete = summary.get("incomplete")
    if not isinstance(incomplete, bool):
        incomplete = terminated_by not in COMPLETE_ENDINGS
    return terminated_by, incomplete
