"""The queue: workers claim runs under leases, compute them, and store their results.

Why it looks the way it does:
- The queue is the `runs` table: a claim is one UPDATE ... RETURNING that sets a lease
  (worker id, attempt number, expiry); completion is fenced on (run, attempt, worker),
  so a stale worker can never overwrite a newer result; `results` has the run as its
  primary key, so there is exactly one stored result per run.
- A claim is not an attempt: a try is charged only to the run a worker was computing
  (`executing`, set by `begin`) when it died or hung; the rest of its batch goes back as
  it was.
- A worker that stops renewing its leases (`heartbeat`) loses them: the next claim, by
  any worker, first puts its runs back on the queue (`requeue_expired`).
"""

from __future__ import annotations

import sqlite3
import time
from dataclasses import dataclass

from .database import Database
from .schema import SQL_ACTIVE, SUMMARY_COLUMNS, RunStatus, _dump, _load, ending, sql_marks, utcnow
from .sweeps import finish_sweeps, history_spec

# How long a worker row outlives its last sign of life (killed workers never unregister).
WORKER_ROW_SECONDS = 3600.0

# ----- pieces of the statements below (SQL expressions and conditions over a `runs` row) --

# The lease of one attempt of a run: still running, under this worker, at this attempt
# (parameters: run seq, attempt, worker id). `begin`, `heartbeat` and every write that
# ends a run are fenced on it, so a worker that lost the run writes nothing.
LEASE_HELD = f"seq = ? AND attempt = ? AND worker_id = ? AND status = '{RunStatus.RUNNING}'"
# Whether the run's sweep was cancelled.
SWEEP_CANCELLED = "(SELECT cancelled FROM sweeps WHERE sweeps.seq = runs.sweep_seq)"
# The status of a run given back to the queue: cancelled if its sweep was, else queued.
BACK_ON_QUEUE = f"CASE WHEN {SWEEP_CANCELLED} THEN '{RunStatus.CANCELLED}' ELSE '{RunStatus.QUEUED}' END"
# The error a run is left with when its worker died or hung while computing it.
LOST_ERROR = (
    "'worker ' || COALESCE(worker_id, '?') || ' died or stopped renewing its lease while computing this run'"
)

# ----- workers ----------------------------------------------------------------------------

# Forget the workers not seen since a time (killed ones).
PRUNE_WORKERS = "DELETE FROM workers WHERE last_seen < ?"
# Record a worker (replacing an earlier row under its id).
REGISTER_WORKER = """
    INSERT OR REPLACE INTO workers (id, pid, host, started_at, last_seen, state) VALUES (?, ?, ?, ?, ?, ?)"""
# Forget a worker that stops.
UNREGISTER_WORKER = "DELETE FROM workers WHERE id = ?"
# The workers seen since a time, what each was doing at its last heartbeat, oldest first.
LIVE_WORKERS = """
    SELECT id, host, pid, state, run_id, compute_seconds, last_seen, started_at FROM workers
    WHERE last_seen >= ? ORDER BY started_at, id"""
# A worker's sign of life (a claim).
SEEN_WORKER = "UPDATE workers SET last_seen = ? WHERE id = ?"
# A worker's sign of life (a heartbeat), with what it is doing (parameters: now, state,
# the run it computes, that run's compute seconds, the worker id).
TOUCH_WORKER = "UPDATE workers SET last_seen = ?, state = ?, run_id = ?, compute_seconds = ? WHERE id = ?"

# ----- the queue --------------------------------------------------------------------------

# The active runs counted by status.
COUNT_ACTIVE = f"SELECT status, COUNT(*) FROM runs WHERE status IN ({SQL_ACTIVE}) GROUP BY status"
# Whether there is a queued run, or a running one whose lease expired before a time.
HAS_WORK = f"""
    SELECT EXISTS (SELECT 1 FROM runs WHERE status = '{RunStatus.QUEUED}')
        OR EXISTS (SELECT 1 FROM runs WHERE status = '{RunStatus.RUNNING}' AND lease_expires < ?)"""
# Fail the expired runs whose worker was computing them and that have used their last
# try (parameters: now stamp, now, max attempts).
FAIL_EXPIRED = f"""
    UPDATE runs SET status = '{RunStatus.FAILED}', finished_at = ?, worker_id = NULL,
        lease_expires = NULL, executing = 0, tries = tries + 1,
        error = 'gave up after ' || (tries + 1) || ' attempts; last error: ' || {LOST_ERROR}
    WHERE status = '{RunStatus.RUNNING}' AND lease_expires < ? AND executing = 1
        AND tries + 1 >= ?"""
# Put the other expired runs back on the queue (or cancel them, if their sweep was); only
# the one being computed is charged a try. A run back on the queue has not begun: the dead
# attempt's started_at goes (parameters: now stamp, now).
REQUEUE_EXPIRED = f"""
    UPDATE runs SET worker_id = NULL, lease_expires = NULL,
        error = CASE WHEN executing = 1 THEN {LOST_ERROR} ELSE error END,
        tries = tries + executing, executing = 0,
        started_at = CASE WHEN {SWEEP_CANCELLED} THEN started_at ELSE NULL END,
        status = {BACK_ON_QUEUE},
        finished_at = CASE WHEN {SWEEP_CANCELLED} THEN ? ELSE NULL END
    WHERE status = '{RunStatus.RUNNING}' AND lease_expires < ?"""
# Lease the oldest queued runs to a worker, one attempt more each (parameters: worker id,
# lease expiry, how many). A queued run has no started_at (RELEASE_RUN, REQUEUE_EXPIRED).
CLAIM_QUEUED = f"""
    UPDATE runs SET status = '{RunStatus.RUNNING}', attempt = attempt + 1, worker_id = ?,
        lease_expires = ?, executing = 0
    WHERE seq IN (SELECT seq FROM runs WHERE status = '{RunStatus.QUEUED}' ORDER BY seq LIMIT ?)
    RETURNING seq, id, attempt, scenario, sweep_seq"""
# Stamp the sweeps in ({marks}) whose first run was just claimed as started.
START_SWEEPS = "UPDATE sweeps SET started_at = ? WHERE started_at IS NULL AND seq IN ({marks})"
# What a worker needs of the sweeps in ({marks}) to compute their runs.
CLAIMED_SWEEPS = "SELECT seq, engine, store_history, history FROM sweeps WHERE seq IN ({marks})"
# The run a worker has finished computing (it may be stored later, in a batch).
STOP_EXECUTING = "UPDATE runs SET executing = 0 WHERE seq = ? AND attempt = ? AND worker_id = ?"
# The run a worker starts computing now (parameters: now stamp, then the lease).
START_EXECUTING = f"UPDATE runs SET executing = 1, started_at = ? WHERE {LEASE_HELD}"
# Extend a held lease (parameters: new expiry, then the lease).
RENEW_LEASE = f"UPDATE runs SET lease_expires = ? WHERE {LEASE_HELD}"
# Who holds a run now, at which attempt, and its status.
RUN_HOLDER = "SELECT status, worker_id, attempt FROM runs WHERE seq = ?"
# The small write of `begin` skips the fsync (FULL again right after).
SYNCHRONOUS_NORMAL = "PRAGMA synchronous=NORMAL"
SYNCHRONOUS_FULL = "PRAGMA synchronous=FULL"

# ----- results ----------------------------------------------------------------------------

# A held run succeeded; this try counts (parameters: now stamp, then the lease).
SUCCEED_RUN = f"""
    UPDATE runs SET status = '{RunStatus.SUCCEEDED}', finished_at = ?, error = NULL,
        lease_expires = NULL, executing = 0, tries = tries + 1
    WHERE {LEASE_HELD}"""
# Its result: the summary, and the fields tallied in their own columns.
INSERT_RESULT = (
    "INSERT INTO results (run_seq, attempt, worker_id, summary, retrograde, terminated_by,"
    " incomplete, "
    + ", ".join(SUMMARY_COLUMNS)
    + ", created_at) VALUES (?, ?, ?, ?, ?, ?, ?, "
    + ", ".join("?" * len(SUMMARY_COLUMNS))
    + ", ?)"
)
# Its history blob.
INSERT_HISTORY = "INSERT INTO histories (run_seq, blob) VALUES (?, ?)"
# A held run failed for good (parameters: now stamp, error, terminated_by, then the lease).
FAIL_RUN = f"""
    UPDATE runs SET status = '{RunStatus.FAILED}', finished_at = ?, error = ?, lease_expires = NULL,
        executing = 0, tries = tries + 1, terminated_by = ?
    WHERE {LEASE_HELD}"""
# Give a held run back to the queue without counting the try (parameters: the lease).
RELEASE_RUN = f"""
    UPDATE runs SET worker_id = NULL, lease_expires = NULL, executing = 0, started_at = NULL,
        status = {BACK_ON_QUEUE}
    WHERE {LEASE_HELD}"""


@dataclass
class Claim:
    """A run handed to one worker for one attempt."""

    run_seq: int
    run_id: str
    attempt: int
    scenario: dict
    engine: str
    store_history: bool
    # What to store of its history (slosh.sweeps.history): {} all of it, {"channels",
    # "interval"} part of it, None nothing; the worker applies it with reduce_history.
    history: dict | None = None


def _requeue_expired(conn: sqlite3.Connection, max_attempts: int, now: float) -> int:
    """Runs whose worker stopped renewing their lease (killed, hung) go back to the queue.

    Only the run that worker was computing (`executing`) is charged an attempt: it may
    be the cause, a poison run that kills its worker; the rest of its claimed batch
    was only waiting and goes back as it was. A run charged `max_attempts` times fails.
    """
    stamp = utcnow()
    failed = conn.execute(FAIL_EXPIRED, (stamp, now, max_attempts)).rowcount
    requeued = conn.execute(REQUEUE_EXPIRED, (stamp, now)).rowcount
    if failed or requeued:
        finish_sweeps(conn, stamp)
    return failed + requeued


def _why_lost(conn: sqlite3.Connection, worker_id: str, held: list[tuple[int, int]]) -> dict[int, str]:
    """Of the held (run_seq, attempt) pairs, those no longer this worker's: run → why."""
    lost = {}
    for run_seq, attempt in held:
        row = conn.execute(RUN_HOLDER, (run_seq,)).fetchone()
        if row is None:
            lost[run_seq] = "deleted"
        elif row["worker_id"] == worker_id and row["attempt"] == attempt:
            continue  # still ours: running, or finished by us
        else:
            lost[run_seq] = "cancelled" if row["status"] == RunStatus.CANCELLED else "taken over"
    return lost


def _store_result(
    conn: sqlite3.Connection,
    stamp: str,
    worker_id: str,
    claim: Claim,
    summary: dict,
    history_blob: bytes | None,
) -> bool:
    """Mark a held run succeeded and insert its result (and history); False if the lease was lost."""
    n = conn.execute(SUCCEED_RUN, (stamp, claim.run_seq, claim.attempt, worker_id)).rowcount
    if not n:
        return False
    retro = summary.get("retrograde")
    terminated_by, incomplete = ending(summary)
    conn.execute(
        INSERT_RESULT,
        (
            claim.run_seq,
            claim.attempt,
            worker_id,
            _dump(summary),
            None if retro is None else int(bool(retro)),
            terminated_by,
            int(incomplete),
            *(summary.get(c) for c in SUMMARY_COLUMNS),
            stamp,
        ),
    )
    if history_blob is not None:
        conn.execute(INSERT_HISTORY, (claim.run_seq, history_blob))
    return True


class QueueOperations(Database):
    """Workers and the run queue, on the Database's connections and transactions."""

    # ----- workers ------------------------------------------------------------------------

    def register_worker(self, worker_id: str, pid: int, host: str, state: str = "idle") -> None:
        """Record a worker; rows of workers unseen for an hour (killed ones) are pruned here."""
        with self._write() as conn:
            conn.execute(PRUNE_WORKERS, (time.time() - WORKER_ROW_SECONDS,))
            conn.execute(REGISTER_WORKER, (worker_id, pid, host, utcnow(), time.time(), state))

    def unregister_worker(self, worker_id: str) -> None:
        with self._write() as conn:
            conn.execute(UNREGISTER_WORKER, (worker_id,))

    def live_workers(self, within: float) -> list[dict]:
        """The workers seen (a heartbeat) in the last `within` seconds, each with what it
        was doing then: state, run_id, compute_seconds, and seen (seconds ago)."""
        now = time.time()
        rows = self._conn().execute(LIVE_WORKERS, (now - within,)).fetchall()
        return [
            {"id": id_, "host": host, "pid": pid, "state": state, "run_id": run_id,
             "compute_seconds": seconds, "seen": max(0.0, now - last_seen), "started_at": started}
            for id_, host, pid, state, run_id, seconds, last_seen, started in rows
        ]  # fmt: skip

    # ----- the queue ----------------------------------------------------------------------

    def queue_counts(self) -> dict[str, int]:
        counts = dict.fromkeys(RunStatus.ACTIVE, 0)
        for row in self._conn().execute(COUNT_ACTIVE):
            counts[row[0]] = row[1]
        return counts

    def requeue_expired(self, *, max_attempts: int, now: float | None = None) -> int:
        """Put runs whose lease expired back on the queue (or fail them after max_attempts)."""
        with self._write() as conn:
            return _requeue_expired(conn, max_attempts, time.time() if now is None else now)

    def has_work(self, now: float | None = None) -> bool:
        """Whether a claim could find anything: a queued run, or a lease that has expired.

        A read, so that an idle worker's poll costs no write transaction (and no fsync).
        """
        row = self._conn().execute(HAS_WORK, (time.time() if now is None else now,)).fetchone()
        return bool(row[0])

    def claim(
        self, worker_id: str, *, batch: int = 1, lease_seconds: float, max_attempts: int
    ) -> list[Claim]:
        """Atomically take up to `batch` queued runs (oldest first) under a lease.

        A claim is not an attempt: `attempt` (the fencing token) grows, but a try is charged
        only if the worker dies while computing the run (`begin`, `_requeue_expired`).
        """
        now = time.time()
        stamp = utcnow()
        with self._write() as conn:
            _requeue_expired(conn, max_attempts, now)
            rows = conn.execute(CLAIM_QUEUED, (worker_id, now + lease_seconds, batch)).fetchall()
            conn.execute(SEEN_WORKER, (now, worker_id))
            if not rows:
                return []
            sweeps = {r["sweep_seq"] for r in rows}
            marks = sql_marks(len(sweeps))
            conn.execute(START_SWEEPS.format(marks=marks), (stamp, *sweeps))
            info = {
                s["seq"]: (s["engine"], bool(s["store_history"]), history_spec(s[2], s[3]))
                for s in conn.execute(CLAIMED_SWEEPS.format(marks=marks), [*sweeps])
            }
        claims = [
            Claim(
                run_seq=r["seq"],
                run_id=r["id"],
                attempt=r["attempt"],
                scenario=_load(r["scenario"]),
                engine=info[r["sweep_seq"]][0],
                store_history=info[r["sweep_seq"]][1],
                history=info[r["sweep_seq"]][2],
            )
            for r in rows
        ]
        return sorted(claims, key=lambda c: c.run_seq)

    def begin(self, claim: Claim, worker_id: str, previous: Claim | None = None) -> bool:
        """Mark `claim` as the run this worker computes now (and `previous` as done computing).

        False if the run is no longer this worker's (cancelled, deleted, taken over): it
        must not be computed. Its `started_at` becomes now. The mark is what charges an
        attempt to this run alone if the worker dies (`_requeue_expired`); a killed worker
        process loses nothing the OS has, so this small write skips the fsync.
        """
        stamp = utcnow()
        conn = self._conn()
        conn.execute(SYNCHRONOUS_NORMAL)
        try:
            with self._write() as conn:
                if previous is not None:
                    conn.execute(STOP_EXECUTING, (previous.run_seq, previous.attempt, worker_id))
                n = conn.execute(START_EXECUTING, (stamp, claim.run_seq, claim.attempt, worker_id)).rowcount
        finally:
            conn.execute(SYNCHRONOUS_FULL)
        return bool(n)

    def heartbeat(
        self,
        worker_id: str,
        held: list[tuple[int, int]],
        *,
        lease_seconds: float,
        activity: tuple[str, str | None, float | None] = ("idle", None, None),
    ) -> dict[int, str]:
        """Extend the leases of the (run_seq, attempt) pairs still held; returns the runs lost.

        Lost runs map to why: "cancelled", "deleted" or "taken over". A run this worker
        has just finished (stored before the heartbeat saw it go) is not lost. `activity`
        (state, run id, compute seconds) is what the worker is doing, for /v1/health.
        """
        now = time.time()
        with self._write() as conn:
            conn.execute(TOUCH_WORKER, (now, *activity, worker_id))
            kept = [
                (run_seq, attempt)
                for run_seq, attempt in held
                if conn.execute(RENEW_LEASE, (now + lease_seconds, run_seq, attempt, worker_id)).rowcount
            ]
            return _why_lost(conn, worker_id, [h for h in held if h not in kept])

    def lost_runs(self, worker_id: str, held: list[tuple[int, int]]) -> dict[int, str]:
        """Which of the held (run_seq, attempt) pairs this worker no longer holds, and why (a read)."""
        with self._read() as conn:
            return _why_lost(conn, worker_id, held)

    # ----- results ------------------------------------------------------------------------

    def complete(self, claim: Claim, worker_id: str, summary: dict, history_blob: bytes | None) -> bool:
        """Store the result of (run, attempt); False (nothing written) if the lease was lost."""
        return self.complete_many([(claim, summary, history_blob)], worker_id)[0]

    def complete_many(self, results: list[tuple[Claim, dict, bytes | None]], worker_id: str) -> list[bool]:
        """Store several results in one transaction, each fenced on its (run, attempt).

        Returns, per result, whether it was stored (False: that lease was lost)."""
        stamp = utcnow()
        with self._write() as conn:
            stored = [_store_result(conn, stamp, worker_id, *result) for result in results]
            if any(stored):
                finish_sweeps(conn, stamp)
        return stored

    def fail(self, claim: Claim, worker_id: str, error: str, terminated_by: str | None = None) -> bool:
        """Fail (run, attempt) for good with a readable error; False if the lease was lost.

        `terminated_by` says how a run without a result ended ("budget": a run limit).
        """
        stamp = utcnow()
        with self._write() as conn:
            n = conn.execute(
                FAIL_RUN, (stamp, error, terminated_by, claim.run_seq, claim.attempt, worker_id)
            ).rowcount
            if n:
                finish_sweeps(conn, stamp)
        return bool(n)

    def release(self, claim: Claim, worker_id: str) -> bool:
        """Give (run, attempt) back to the queue without counting it as a try (graceful shutdown)."""
        stamp = utcnow()
        with self._write() as conn:
            n = conn.execute(RELEASE_RUN, (claim.run_seq, claim.attempt, worker_id)).rowcount
            if n:
                finish_sweeps(conn, stamp)
        return bool(n)
