"""The database: one SQLite file, a connection per thread, its transactions and its space.

Why it looks the way it does:
- WAL mode, so the API reads while workers write; `synchronous=FULL`, so that a
  committed sweep or result survives a crash or kill -9.
- Every write transaction is `BEGIN IMMEDIATE`: writers queue on the database lock up
  front instead of failing half-way with SQLITE_BUSY on a lock upgrade.
- The schema (schema.py) is migrated forward on open, in one write transaction.
- Space comes back: incremental auto-vacuum (older files are converted once on open),
  `journal_size_limit`, and after every delete an incremental vacuum plus a TRUNCATE
  checkpoint, so that deleting sweeps shrinks the file and leaves no large WAL behind.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from .schema import MIGRATIONS, SCHEMA_VERSION

# Space: deletes give pages back (incremental auto-vacuum), the WAL is cut back to this
# size after checkpoints, and a checkpoint after a delete waits this long for readers.
AUTO_VACUUM_INCREMENTAL = 2  # PRAGMA auto_vacuum's value for INCREMENTAL
JOURNAL_SIZE_LIMIT = 64 * 1024 * 1024
BUSY_TIMEOUT_MS = 60_000
CHECKPOINT_WAIT_MS = 2_000

# The settings of every new connection, in this order. auto_vacuum comes before
# journal_mode, whose first use writes a new file's header: auto_vacuum only takes effect
# if set before the first table exists (an existing file without it is converted once,
# `Database._convert_to_incremental_vacuum`).
CONNECTION_PRAGMAS = (
    "PRAGMA auto_vacuum=INCREMENTAL",
    "PRAGMA journal_mode=WAL",
    f"PRAGMA journal_size_limit={JOURNAL_SIZE_LIMIT}",
    "PRAGMA synchronous=FULL",
    "PRAGMA foreign_keys=ON",
    f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}",
)
# The schema version of the file (0: a new file).
GET_SCHEMA_VERSION = "PRAGMA user_version"
# Record that the file now has schema version {version} (a pragma takes no parameters).
SET_SCHEMA_VERSION = "PRAGMA user_version = {version}"
# The file's journal mode ("wal").
GET_JOURNAL_MODE = "PRAGMA journal_mode"
# The file's auto-vacuum mode (AUTO_VACUUM_INCREMENTAL once converted).
GET_AUTO_VACUUM = "PRAGMA auto_vacuum"
# Switch the file to incremental auto-vacuum; takes effect with the VACUUM that follows.
SET_AUTO_VACUUM = "PRAGMA auto_vacuum=INCREMENTAL"
# Rewrite the whole file (outside any transaction).
VACUUM = "VACUUM"
# Hand every free page back to the file system (run with executescript, see reclaim_space).
INCREMENTAL_VACUUM = "PRAGMA incremental_vacuum"
# How long a statement waits for a lock during a checkpoint, and afterwards again.
CHECKPOINT_BUSY_TIMEOUT = f"PRAGMA busy_timeout={CHECKPOINT_WAIT_MS}"
RESTORE_BUSY_TIMEOUT = f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}"
# Copy the WAL into the file and truncate it; returns (busy, log, checkpointed).
CHECKPOINT = "PRAGMA wal_checkpoint(TRUNCATE)"


class Database:
    """Thread-safe handle on one SQLite file (one connection per thread).

    Opening it migrates the schema forward. The store's queries (sweeps.py, queue.py,
    reports.py) are mixins over it: they run on its connections, in its transactions.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self._local = threading.local()
        self._migrate()

    # ----- connections and transactions ---------------------------------------------------

    def _conn(self) -> sqlite3.Connection:
        """This thread's connection, opened (with CONNECTION_PRAGMAS) on first use."""
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(
                self.path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None, check_same_thread=False
            )
            conn.row_factory = sqlite3.Row
            for pragma in CONNECTION_PRAGMAS:
                conn.execute(pragma)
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
        """A write transaction (BEGIN IMMEDIATE): committed at the end, rolled back on any error."""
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

    # ----- schema -------------------------------------------------------------------------

    def _migrate(self) -> None:
        """Bring the file to SCHEMA_VERSION (refusing a newer one), then to incremental vacuum."""
        with self._write() as conn:
            version = conn.execute(GET_SCHEMA_VERSION).fetchone()[0]
            if version > SCHEMA_VERSION:
                raise RuntimeError(f"database schema v{version} is newer than this code (v{SCHEMA_VERSION})")
            for number in range(version, SCHEMA_VERSION):
                for statement in MIGRATIONS[number]:
                    conn.execute(statement)
                conn.execute(SET_SCHEMA_VERSION.format(version=number + 1))
        self._convert_to_incremental_vacuum()

    def _convert_to_incremental_vacuum(self) -> None:
        """Rebuild, once, a database made without incremental auto-vacuum (before it was set).

        Without it, deleted sweeps leave free pages that the file never gives back. VACUUM
        rewrites the whole file (it needs as much free disk again) and cannot run inside a
        transaction; two processes opening the same old file at once may both do it, the
        second finding little to do.
        """
        conn = self._conn()
        if conn.execute(GET_AUTO_VACUUM).fetchone()[0] != AUTO_VACUUM_INCREMENTAL:
            conn.execute(SET_AUTO_VACUUM)
            conn.execute(VACUUM)
            self._checkpoint(conn)

    def schema_version(self) -> int:
        return self._conn().execute(GET_SCHEMA_VERSION).fetchone()[0]

    def journal_mode(self) -> str:
        return self._conn().execute(GET_JOURNAL_MODE).fetchone()[0]

    # ----- space --------------------------------------------------------------------------

    def reclaim_space(self) -> dict[str, int]:
        """Give the free pages back to the file system and empty the WAL (after deletes).

        `incremental_vacuum` moves free pages to the end of the file and cuts them off
        (executescript steps the pragma to completion: one execute() frees a single page).
        The TRUNCATE checkpoint then copies the WAL into the file and truncates it to zero
        bytes; with a reader still on an older snapshot it cannot finish (`busy` 1) and the
        next checkpoint does it, the WAL kept at most JOURNAL_SIZE_LIMIT after that. Both
        run outside any write transaction. Returns the checkpoint's busy/log/checkpointed.
        """
        conn = self._conn()
        conn.executescript(INCREMENTAL_VACUUM)
        return self._checkpoint(conn)

    @staticmethod
    def _checkpoint(conn: sqlite3.Connection) -> dict[str, int]:
        """PRAGMA wal_checkpoint(TRUNCATE), waiting at most CHECKPOINT_WAIT_MS for readers."""
        conn.execute(CHECKPOINT_BUSY_TIMEOUT)
        try:
            busy, log, checkpointed = conn.execute(CHECKPOINT).fetchone()
        finally:
            conn.execute(RESTORE_BUSY_TIMEOUT)
        return {"busy": busy, "log": log, "checkpointed": checkpointed}
