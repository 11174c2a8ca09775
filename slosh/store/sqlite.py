"""The SQLite store: the one module that owns the schema and every SQL statement.

Why it looks the way it does:
- WAL mode, so the API reads while workers write; `synchronous=FULL`, so that a
  committed sweep or result survives a crash or kill -9.
- Every write transaction is `BEGIN IMMEDIATE`: writers queue on the database lock up
  front instead of failing half-way with SQLITE_BUSY on a lock upgrade.
- The schema is versioned with `PRAGMA user_version` and migrated forward on open.
- The queue is the `runs` table: a claim is one UPDATE ... RETURNING that sets a lease
  (worker id, attempt number, expiry); completion is fenced on (run, attempt, worker),
  so a stale worker can never overwrite a newer result; `results` has the run as its
  primary key, so there is exactly one stored result per run.
- Summaries keep the fields that are tallied in their own columns, so tallies are SQL
  aggregates; histories are one compressed blob per run in their own table.
- How a run ended (`terminated_by`) and whether it is therefore incomplete are columns
  too (v2), so that tallies, filters and sweep warnings never count a run that ended early
  as if it had reached its end. Summaries stored before v2 (or by an engine before
  `incomplete` existed) get both derived on migration: no `terminated_by` means "duration".
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, NamedTuple

RUN_STATES = ("queued", "running", "succeeded", "failed", "cancelled")
ACTIVE = ("queued", "running")
# Summary fields kept in columns of `results` (and tallied in SQL).
SUMMARY_COLUMNS = (
    "retrograde_time",
    "min_separation_speed",
    "closest_approach",
    "cos_theta_negative_time",
    "final_separation_distance",
    "final_separation_speed",
)
STAT_FIELDS = ("closest_approach", "retrograde_time", "min_separation_speed", "cos_theta_negative_time")
# How a run can end (the summary's `terminated_by`), and the endings of a complete run: a
# run that ended any other way did not simulate all its time (`incomplete`). The one copy
# outside the engine, which owns them (slosh.engine.COMPLETE_ENDINGS, its driver's values):
# importing the engine here would load numba into the API process. tests/store checks that
# the two agree; a new engine ending must be added here to be accepted as a run filter.
TERMINATIONS = ("duration", "stop_radius", "event_limit")
COMPLETE_ENDINGS = ("duration", "stop_radius")
_SQL_COMPLETE = ", ".join(f"'{e}'" for e in COMPLETE_ENDINGS)  # constants, not input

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
        f" ELSE COALESCE(json_extract(summary, '$.terminated_by'), 'duration') NOT IN ({_SQL_COMPLETE}) END",
    ],
]
SCHEMA_VERSION = len(MIGRATIONS)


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


class TallyCounts(NamedTuple):
    """One tally cell. `retrograde` counts retrograde flags (a run that came back before it
    ended early did come back); `incomplete` counts runs that ended early; `not_retrograde`
    counts only complete runs without the flag: for an incomplete one the answer is unknown."""

    runs: int
    retrograde: int
    incomplete: int
    not_retrograde: int


class ConflictError(Exception):
    """A state conflict (409), e.g. deleting a sweep that still runs."""


class IdempotencyMismatchError(Exception):
    """An Idempotency-Key reused with another request body (422)."""


@dataclass
class Claim:
    """A run handed to one worker for one attempt."""

    run_seq: int
    run_id: str
    attempt: int
    scenario: dict
    engine: str
    store_history: bool


@dataclass
class NewRun:
    """A run to insert (from grid expansion)."""

    index: int
    nominal: bool
    factors: dict
    levels: list[int]
    scenario: dict


class Store:
    """Thread-safe handle on one SQLite file (one connection per thread)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._local = threading.local()
        self._migrate()

    # ----- connections and transactions -------------------------------------------------

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=60.0, isolation_level=None, check_same_thread=False)
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute("PRAGMA busy_timeout=60000")
            self._local.conn = conn
        return conn

    def close(self) -> None:
        """Close this thread's connection."""
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        """A read transaction: one consistent snapshot for several statements."""
        conn = self._conn()
        conn.execute("BEGIN")
        try:
            yield conn
        finally:
            conn.execute("COMMIT")

    def _migrate(self) -> None:
        with self._write() as conn:
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise RuntimeError(f"database schema v{version} is newer than this code (v{SCHEMA_VERSION})")
            for number in range(version, SCHEMA_VERSION):
                for statement in MIGRATIONS[number]:
                    conn.execute(statement)
                conn.execute(f"PRAGMA user_version = {number + 1}")

    def schema_version(self) -> int:
        return self._conn().execute("PRAGMA user_version").fetchone()[0]

    def journal_mode(self) -> str:
        return self._conn().execute("PRAGMA journal_mode").fetchone()[0]

    # ----- sweeps ---------------------------------------------------------------------

    def create_sweep(
        self,
        *,
        sweep_id: str,
        name: str | None,
        request: dict,
        factors: list[dict],
        store_history: bool,
        engine: str,
        runs: list[NewRun],
        idempotency_key: str | None = None,
        request_hash: str | None = None,
    ) -> tuple[str, bool]:
        """Insert a sweep and all its runs in one transaction; (sweep id, created).

        With an idempotency key already used for the same request hash, the original
        sweep id is returned and nothing is inserted; with another hash,
        IdempotencyMismatchError.
        """
        now = utcnow()
        with self._write() as conn:
            if idempotency_key is not None:
                row = conn.execute(
                    "SELECT id, request_hash FROM sweeps WHERE idempotency_key = ?", (idempotency_key,)
                ).fetchone()
                if row is not None:
                    if row["request_hash"] != request_hash:
                        raise IdempotencyMismatchError(idempotency_key)
                    return row["id"], False
            cur = conn.execute(
                "INSERT INTO sweeps (id, name, request, factors, store_history, engine, idempotency_key,"
                " request_hash, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    sweep_id,
                    name,
                    json.dumps(request),
                    json.dumps(factors),
                    int(store_history),
                    engine,
                    idempotency_key,
                    request_hash,
                    now,
                ),
            )
            sweep_seq = cur.lastrowid
            conn.executemany(
                "INSERT INTO runs (id, sweep_seq, nominal, idx, factors, levels, scenario, status)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, 'queued')",
                (
                    (
                        f"{sweep_id}-{'n' if r.nominal else ''}{r.index}",
                        sweep_seq,
                        int(r.nominal),
                        r.index,
                        json.dumps(r.factors),
                        json.dumps(r.levels),
                        json.dumps(r.scenario),
                    )
                    for r in runs
                ),
            )
        return sweep_id, True

    def _sweep_row(self, conn: sqlite3.Connection, sweep_id: str) -> sqlite3.Row | None:
        return conn.execute("SELECT * FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()

    def _counts(self, conn: sqlite3.Connection, seqs: list[int]) -> dict[int, dict[str, dict[str, int]]]:
        out = {
            s: {"runs": dict.fromkeys(RUN_STATES, 0), "nominal": dict.fromkeys(RUN_STATES, 0)} for s in seqs
        }
        if not seqs:
            return out
        marks = ",".join("?" * len(seqs))
        for row in conn.execute(
            f"SELECT sweep_seq, nominal, status, COUNT(*) AS n FROM runs WHERE sweep_seq IN ({marks})"
            " GROUP BY sweep_seq, nominal, status",
            seqs,
        ):
            out[row["sweep_seq"]]["nominal" if row["nominal"] else "runs"][row["status"]] = row["n"]
        return out

    def _ended_early(self, conn: sqlite3.Connection, seqs: list[int]) -> dict[int, dict[str, dict[str, int]]]:
        """Per sweep, grid ("runs") and nominal runs that ended early, counted by `terminated_by`."""
        out: dict[int, dict[str, dict[str, int]]] = {s: {"runs": {}, "nominal": {}} for s in seqs}
        if not seqs:
            return out
        marks = ",".join("?" * len(seqs))
        for row in conn.execute(
            "SELECT r.sweep_seq, r.nominal, res.terminated_by, COUNT(*) FROM results res"
            f" JOIN runs r ON r.seq = res.run_seq WHERE res.incomplete = 1 AND r.sweep_seq IN ({marks})"
            " GROUP BY r.sweep_seq, r.nominal, res.terminated_by ORDER BY res.terminated_by",
            seqs,
        ):
            out[row[0]]["nominal" if row[1] else "runs"][row[2]] = row[3]
        return out

    @staticmethod
    def _sweep_dict(
        row: sqlite3.Row, counts: dict[str, dict[str, int]], ended_early: dict[str, dict[str, int]]
    ) -> dict:
        return {
            "seq": row["seq"],
            "id": row["id"],
            "name": row["name"],
            "cancelled": bool(row["cancelled"]),
            "engine": row["engine"],
            "store_history": bool(row["store_history"]),
            "factors": json.loads(row["factors"]),
            "request": json.loads(row["request"]),
            "created_at": row["created_at"],
            "started_at": row["started_at"],
            "finished_at": row["finished_at"],
            "counts": counts,
            "ended_early": ended_early,
        }

    def get_sweep(self, sweep_id: str) -> dict | None:
        """The sweep row plus run counts by state and the runs that ended early, or None."""
        with self._read() as conn:
            row = self._sweep_row(conn, sweep_id)
            if row is None:
                return None
            seq = row["seq"]
            return self._sweep_dict(row, self._counts(conn, [seq])[seq], self._ended_early(conn, [seq])[seq])

    def list_sweeps(self, *, before_seq: int | None, limit: int) -> list[dict]:
        """Newest first, keyset-paged on the sweep sequence number."""
        with self._read() as conn:
            rows = conn.execute(
                "SELECT * FROM sweeps WHERE seq < ? ORDER BY seq DESC LIMIT ?",
                (before_seq if before_seq is not None else 2**62, limit),
            ).fetchall()
            seqs = [r["seq"] for r in rows]
            counts, early = self._counts(conn, seqs), self._ended_early(conn, seqs)
            return [self._sweep_dict(r, counts[r["seq"]], early[r["seq"]]) for r in rows]

    def cancel_sweep(self, sweep_id: str) -> bool:
        """Cancel the queued runs of a sweep at once; running ones finish. False if unknown."""
        now = utcnow()
        with self._write() as conn:
            row = self._sweep_row(conn, sweep_id)
            if row is None:
                return False
            conn.execute("UPDATE sweeps SET cancelled = 1 WHERE seq = ?", (row["seq"],))
            conn.execute(
                "UPDATE runs SET status = 'cancelled', finished_at = ?"
                " WHERE sweep_seq = ? AND status = 'queued'",
                (now, row["seq"]),
            )
            self._finish_sweeps(conn, now)
        return True

    def delete_sweep(self, sweep_id: str) -> bool:
        """Delete a sweep with its runs, results and histories; Conflict while it runs."""
        with self._write() as conn:
            row = self._sweep_row(conn, sweep_id)
            if row is None:
                return False
            active = conn.execute(
                "SELECT COUNT(*) FROM runs WHERE sweep_seq = ? AND status IN ('queued', 'running')",
                (row["seq"],),
            ).fetchone()[0]
            if active:
                raise ConflictError(
                    f"sweep {sweep_id} still has {active} queued or running runs; cancel it first"
                )
            conn.execute("DELETE FROM sweeps WHERE seq = ?", (row["seq"],))
        return True

    @staticmethod
    def _finish_sweeps(conn: sqlite3.Connection, now: str) -> None:
        conn.execute(
            "UPDATE sweeps SET finished_at = ? WHERE finished_at IS NULL AND NOT EXISTS"
            " (SELECT 1 FROM runs WHERE runs.sweep_seq = sweeps.seq"
            " AND runs.status IN ('queued', 'running'))",
            (now,),
        )

    # ----- runs -----------------------------------------------------------------------

    @staticmethod
    def _summary(row: sqlite3.Row) -> dict | None:
        """The stored summary, with `terminated_by` and `incomplete` filled in where it lacks them."""
        if row["summary"] is None:
            return None
        summary = json.loads(row["summary"])
        if summary.get("terminated_by") is None:
            summary["terminated_by"] = row["terminated_by"]
        if not isinstance(summary.get("incomplete"), bool):
            summary["incomplete"] = bool(row["incomplete"])
        return summary

    @staticmethod
    def _run_dict(row: sqlite3.Row, *, scenario: bool = False) -> dict:
        out = {
            "id": row["id"],
            "index": row["idx"],
            "nominal": bool(row["nominal"]),
            "factors": json.loads(row["factors"]),
            "status": row["status"],
            "summary": Store._summary(row),
            "error": row["error"],
            "attempts": row["attempt"],
            "started_at": row["started_at"],
            "finished_at": row["finished_at"],
        }
        if scenario:
            out["scenario"] = json.loads(row["scenario"])
            out["sweep_id"] = row["sweep_id"]
            out["has_history"] = bool(row["has_history"])
        return out

    def list_runs(
        self,
        sweep_seq: int,
        *,
        nominal: bool = False,
        status: str | None = None,
        retrograde: bool | None = None,
        terminated_by: str | None = None,
        incomplete: bool | None = None,
        after_index: int = -1,
        limit: int = 100,
    ) -> list[dict]:
        """Runs of a sweep in index order, keyset-paged, optionally filtered.

        The result filters (`retrograde`, `terminated_by`, `incomplete`) only match runs
        that have a result.
        """
        sql = [
            "SELECT r.*, res.summary, res.terminated_by, res.incomplete"
            " FROM runs r LEFT JOIN results res ON res.run_seq = r.seq",
            "WHERE r.sweep_seq = ? AND r.nominal = ? AND r.idx > ?",
        ]
        params: list[Any] = [sweep_seq, int(nominal), after_index]
        filters = (
            ("r.status", status),
            ("res.retrograde", None if retrograde is None else int(retrograde)),
            ("res.terminated_by", terminated_by),
            ("res.incomplete", None if incomplete is None else int(incomplete)),
        )
        for column, value in filters:
            if value is not None:
                sql.append(f"AND {column} = ?")
                params.append(value)
        sql.append("ORDER BY r.idx LIMIT ?")
        params.append(limit)
        with self._read() as conn:
            return [self._run_dict(r) for r in conn.execute(" ".join(sql), params)]

    def get_run(self, run_id: str) -> dict | None:
        """A run with its resolved scenario, summary and error, or None."""
        row = (
            self._conn()
            .execute(
                "SELECT r.*, res.summary, res.terminated_by, res.incomplete, s.id AS sweep_id,"
                " EXISTS (SELECT 1 FROM histories h WHERE h.run_seq = r.seq) AS has_history"
                " FROM runs r JOIN sweeps s ON s.seq = r.sweep_seq"
                " LEFT JOIN results res ON res.run_seq = r.seq WHERE r.id = ?",
                (run_id,),
            )
            .fetchone()
        )
        return None if row is None else self._run_dict(row, scenario=True)

    def get_history_blob(self, run_id: str) -> bytes | None:
        row = (
            self._conn()
            .execute(
                "SELECT h.blob FROM histories h JOIN runs r ON r.seq = h.run_seq WHERE r.id = ?", (run_id,)
            )
            .fetchone()
        )
        return None if row is None else bytes(row[0])

    def plot_runs(
        self,
        sweep_seq: int,
        *,
        nominal: bool,
        levels: dict[int, int] | None = None,
        retrograde: bool | None = None,
        limit: int = 200,
        history: bool = True,
    ) -> list[dict]:
        """Succeeded runs of a sweep for plotting, in index order: id, factors, levels, summary,
        retrograde, incomplete, terminated_by, blob.

        `levels` maps factor positions to level indices; a nominal run whose level is -1
        (its baseline serves every level of that factor) matches any level.
        """
        sql = [
            "SELECT r.id, r.idx, r.factors, r.levels, res.summary, res.retrograde, res.incomplete,"
            " res.terminated_by" + (", h.blob" if history else ", NULL AS blob"),
            "FROM runs r JOIN results res ON res.run_seq = r.seq",
            "JOIN histories h ON h.run_seq = r.seq" if history else "",
            "WHERE r.sweep_seq = ? AND r.nominal = ? AND r.status = 'succeeded'",
        ]
        params: list[Any] = [sweep_seq, int(nominal)]
        for pos, level in (levels or {}).items():
            sql.append(
                "AND json_extract(r.levels, ?) IN (?, -1)" if nominal else "AND json_extract(r.levels, ?) = ?"
            )
            params += [f"$[{pos}]", level]
        if retrograde is not None and not nominal:
            sql.append("AND res.retrograde = ?")
            params.append(int(retrograde))
        sql.append("ORDER BY r.idx LIMIT ?")
        params.append(limit)
        with self._read() as conn:
            return [
                {
                    "id": row[0],
                    "index": row[1],
                    "factors": json.loads(row[2]),
                    "levels": json.loads(row[3]),
                    "summary": json.loads(row[4]),
                    "retrograde": bool(row[5]),
                    "incomplete": bool(row[6]),
                    "terminated_by": row[7],
                    "blob": None if row[8] is None else bytes(row[8]),
                }
                for row in conn.execute(" ".join(p for p in sql if p), params)
            ]

    # ----- tallies (SQL aggregates over the summary columns) ----------------------------

    _SUCCEEDED = (
        " FROM runs r JOIN results res ON res.run_seq = r.seq"
        " WHERE r.sweep_seq = ? AND r.nominal = 0 AND r.status = 'succeeded'"
    )
    # The four numbers of a TallyCounts, in its order. A run that ended early without the
    # retrograde flag is in `runs` and `incomplete` but in neither of the other two.
    _COUNTS = (
        "COUNT(*), COALESCE(SUM(res.retrograde), 0), COALESCE(SUM(res.incomplete), 0),"
        " COALESCE(SUM(res.incomplete = 0 AND COALESCE(res.retrograde, 0) = 0), 0)"
    )

    def tally(self, sweep_seq: int, by: list[int]) -> dict:
        """TallyCounts overall, by each factor position in `by`, across the first two, and stats.

        Levels come back as level indices (the caller maps them to labels). Each statistic
        is over the runs where its quantity occurs, incomplete ones included (what their
        simulated part showed), and says how many of those runs were incomplete.
        """
        with self._read() as conn:
            total = TallyCounts(
                *conn.execute("SELECT " + self._COUNTS + self._SUCCEEDED, (sweep_seq,)).fetchone()
            )
            marginals = {}
            for pos in by:
                marginals[pos] = {
                    row[0]: TallyCounts(*row[1:])
                    for row in conn.execute(
                        "SELECT json_extract(r.levels, ?) AS lv, "
                        + self._COUNTS
                        + self._SUCCEEDED
                        + " GROUP BY lv",
                        (f"$[{pos}]", sweep_seq),
                    )
                }
            cross = None
            if len(by) >= 2:
                cross = {
                    (row[0], row[1]): TallyCounts(*row[2:])
                    for row in conn.execute(
                        "SELECT json_extract(r.levels, ?) AS a, json_extract(r.levels, ?) AS b, "
                        + self._COUNTS
                        + self._SUCCEEDED
                        + " GROUP BY a, b",
                        (f"$[{by[0]}]", f"$[{by[1]}]", sweep_seq),
                    )
                }
            stats = {}
            for name in STAT_FIELDS:
                row = conn.execute(
                    f"WITH v AS (SELECT res.{name} AS x, res.incomplete AS inc"
                    + self._SUCCEEDED
                    + f" AND res.{name} IS NOT NULL),"
                    " o AS (SELECT x, inc, ROW_NUMBER() OVER (ORDER BY x) AS rn, COUNT(*) OVER () AS n"
                    " FROM v) SELECT MIN(x), MAX(x),"
                    " AVG(CASE WHEN rn IN ((n + 1) / 2, (n + 2) / 2) THEN x END), COUNT(*),"
                    " COALESCE(SUM(inc), 0) FROM o",
                    (sweep_seq,),
                ).fetchone()
                unit = conn.execute(
                    "SELECT json_extract(res.summary, ?)" + self._SUCCEEDED + " LIMIT 1",
                    (f'$.units."{name}"', sweep_seq),
                ).fetchone()
                stats[name] = {
                    "runs": row[3],
                    "incomplete": row[4],
                    "min": row[0],
                    "median": row[2],
                    "max": row[1],
                    "unit": unit[0] if unit else None,
                }
        return {"total": total, "marginals": marginals, "cross": cross, "stats": stats}

    # ----- the queue --------------------------------------------------------------------

    def register_worker(self, worker_id: str, pid: int, host: str) -> None:
        """Record a worker; rows of workers unseen for an hour (killed ones) are pruned here."""
        with self._write() as conn:
            conn.execute("DELETE FROM workers WHERE last_seen < ?", (time.time() - 3600.0,))
            conn.execute(
                "INSERT OR REPLACE INTO workers (id, pid, host, started_at, last_seen)"
                " VALUES (?, ?, ?, ?, ?)",
                (worker_id, pid, host, utcnow(), time.time()),
            )

    def unregister_worker(self, worker_id: str) -> None:
        with self._write() as conn:
            conn.execute("DELETE FROM workers WHERE id = ?", (worker_id,))

    def live_workers(self, within: float) -> int:
        """Workers seen (heartbeat or claim) in the last `within` seconds."""
        return (
            self._conn()
            .execute("SELECT COUNT(*) FROM workers WHERE last_seen >= ?", (time.time() - within,))
            .fetchone()[0]
        )

    def queue_counts(self) -> dict[str, int]:
        counts = dict.fromkeys(("queued", "running"), 0)
        for row in self._conn().execute(
            "SELECT status, COUNT(*) FROM runs WHERE status IN ('queued', 'running') GROUP BY status"
        ):
            counts[row[0]] = row[1]
        return counts

    def requeue_expired(self, *, max_attempts: int, now: float | None = None) -> int:
        """Put runs whose lease expired back on the queue (or fail them after max_attempts)."""
        with self._write() as conn:
            return self._requeue_expired(conn, max_attempts, time.time() if now is None else now)

    @staticmethod
    def _requeue_expired(conn: sqlite3.Connection, max_attempts: int, now: float) -> int:
        lost = (
            "'attempt ' || attempt || ': worker ' || COALESCE(worker_id, '?')"
            " || ' stopped renewing its lease'"
        )
        stamp = utcnow()
        failed = conn.execute(
            "UPDATE runs SET status = 'failed', finished_at = ?, worker_id = NULL, lease_expires = NULL,"
            f" error = 'gave up after ' || tries || ' attempts; last error: ' || {lost}"
            " WHERE status = 'running' AND lease_expires < ? AND tries >= ?",
            (stamp, now, max_attempts),
        ).rowcount
        requeued = conn.execute(
            "UPDATE runs SET worker_id = NULL, lease_expires = NULL,"
            f" error = {lost},"
            " status = CASE WHEN (SELECT cancelled FROM sweeps WHERE sweeps.seq = runs.sweep_seq)"
            " THEN 'cancelled' ELSE 'queued' END,"
            " finished_at = CASE WHEN (SELECT cancelled FROM sweeps WHERE sweeps.seq = runs.sweep_seq)"
            " THEN ? ELSE NULL END"
            " WHERE status = 'running' AND lease_expires < ?",
            (stamp, now),
        ).rowcount
        if failed or requeued:
            Store._finish_sweeps(conn, stamp)
        return failed + requeued

    def claim(
        self, worker_id: str, *, batch: int = 1, lease_seconds: float, max_attempts: int
    ) -> list[Claim]:
        """Atomically take up to `batch` queued runs (oldest first) under a lease."""
        now = time.time()
        stamp = utcnow()
        with self._write() as conn:
            self._requeue_expired(conn, max_attempts, now)
            rows = conn.execute(
                "UPDATE runs SET status = 'running', attempt = attempt + 1, tries = tries + 1, worker_id = ?,"
                " lease_expires = ?, started_at = COALESCE(started_at, ?)"
                " WHERE seq IN (SELECT seq FROM runs WHERE status = 'queued' ORDER BY seq LIMIT ?)"
                " RETURNING seq, id, attempt, scenario, sweep_seq",
                (worker_id, now + lease_seconds, stamp, batch),
            ).fetchall()
            conn.execute("UPDATE workers SET last_seen = ? WHERE id = ?", (now, worker_id))
            if not rows:
                return []
            sweeps = {r["sweep_seq"] for r in rows}
            marks = ",".join("?" * len(sweeps))
            conn.execute(
                f"UPDATE sweeps SET started_at = ? WHERE started_at IS NULL AND seq IN ({marks})",
                (stamp, *sweeps),
            )
            info = {
                s["seq"]: (s["engine"], bool(s["store_history"]))
                for s in conn.execute(
                    f"SELECT seq, engine, store_history FROM sweeps WHERE seq IN ({marks})", [*sweeps]
                )
            }
        claims = [
            Claim(
                run_seq=r["seq"],
                run_id=r["id"],
                attempt=r["attempt"],
                scenario=json.loads(r["scenario"]),
                engine=info[r["sweep_seq"]][0],
                store_history=info[r["sweep_seq"]][1],
            )
            for r in rows
        ]
        return sorted(claims, key=lambda c: c.run_seq)

    def heartbeat(self, worker_id: str, held: list[tuple[int, int]], *, lease_seconds: float) -> list[int]:
        """Extend the leases of the (run_seq, attempt) pairs still held; returns the run seqs lost."""
        now = time.time()
        lost = []
        with self._write() as conn:
            conn.execute("UPDATE workers SET last_seen = ? WHERE id = ?", (now, worker_id))
            for run_seq, attempt in held:
                n = conn.execute(
                    "UPDATE runs SET lease_expires = ? WHERE seq = ? AND attempt = ? AND worker_id = ?"
                    " AND status = 'running'",
                    (now + lease_seconds, run_seq, attempt, worker_id),
                ).rowcount
                if not n:
                    lost.append(run_seq)
        return lost

    def complete(self, claim: Claim, worker_id: str, summary: dict, history_blob: bytes | None) -> bool:
        """Store the result of (run, attempt); False (nothing written) if the lease was lost."""
        return self.complete_many([(claim, summary, history_blob)], worker_id)[0]

    def complete_many(self, results: list[tuple[Claim, dict, bytes | None]], worker_id: str) -> list[bool]:
        """Store several results in one transaction, each fenced on its (run, attempt).

        Returns, per result, whether it was stored (False: that lease was lost)."""
        stamp = utcnow()
        with self._write() as conn:
            stored = [self._store_result(conn, stamp, worker_id, *result) for result in results]
            if any(stored):
                self._finish_sweeps(conn, stamp)
        return stored

    @staticmethod
    def _store_result(
        conn: sqlite3.Connection,
        stamp: str,
        worker_id: str,
        claim: Claim,
        summary: dict,
        history_blob: bytes | None,
    ) -> bool:
        n = conn.execute(
            "UPDATE runs SET status = 'succeeded', finished_at = ?, error = NULL, lease_expires = NULL"
            " WHERE seq = ? AND attempt = ? AND worker_id = ? AND status = 'running'",
            (stamp, claim.run_seq, claim.attempt, worker_id),
        ).rowcount
        if not n:
            return False
        retro = summary.get("retrograde")
        terminated_by, incomplete = ending(summary)
        conn.execute(
            "INSERT INTO results (run_seq, attempt, worker_id, summary, retrograde, terminated_by,"
            " incomplete, "
            + ", ".join(SUMMARY_COLUMNS)
            + ", created_at) VALUES (?, ?, ?, ?, ?, ?, ?, "
            + ", ".join("?" * len(SUMMARY_COLUMNS))
            + ", ?)",
            (
                claim.run_seq,
                claim.attempt,
                worker_id,
                json.dumps(summary),
                None if retro is None else int(bool(retro)),
                terminated_by,
                int(incomplete),
                *(summary.get(c) for c in SUMMARY_COLUMNS),
                stamp,
            ),
        )
        if history_blob is not None:
            conn.execute("INSERT INTO histories (run_seq, blob) VALUES (?, ?)", (claim.run_seq, history_blob))
        return True

    def fail(self, claim: Claim, worker_id: str, error: str) -> bool:
        """Fail (run, attempt) with a readable error; False if the lease was lost."""
        stamp = utcnow()
        with self._write() as conn:
            n = conn.execute(
                "UPDATE runs SET status = 'failed', finished_at = ?, error = ?, lease_expires = NULL"
                " WHERE seq = ? AND attempt = ? AND worker_id = ? AND status = 'running'",
                (stamp, error, claim.run_seq, claim.attempt, worker_id),
            ).rowcount
            if n:
                self._finish_sweeps(conn, stamp)
        return bool(n)

    def release(self, claim: Claim, worker_id: str) -> bool:
        """Give (run, attempt) back to the queue without counting it as a try (graceful shutdown)."""
        stamp = utcnow()
        with self._write() as conn:
            n = conn.execute(
                "UPDATE runs SET worker_id = NULL, lease_expires = NULL, tries = MAX(tries - 1, 0),"
                " status = CASE WHEN (SELECT cancelled FROM sweeps WHERE sweeps.seq = runs.sweep_seq)"
                " THEN 'cancelled' ELSE 'queued' END"
                " WHERE seq = ? AND attempt = ? AND worker_id = ? AND status = 'running'",
                (claim.run_seq, claim.attempt, worker_id),
            ).rowcount
            if n:
                self._finish_sweeps(conn, stamp)
        return bool(n)

    def result_rows(self, sweep_seq: int) -> list[dict]:
        """Every stored result of a sweep (tests and exports): run id, attempt, worker, summary."""
        return [
            {"run_id": r[0], "attempt": r[1], "worker_id": r[2], "summary": json.loads(r[3])}
            for r in self._conn().execute(
                "SELECT r.id, res.attempt, res.worker_id, res.summary FROM results res"
                " JOIN runs r ON r.seq = res.run_seq WHERE r.sweep_seq = ? ORDER BY r.nominal, r.idx",
                (sweep_seq,),
            )
        ]
