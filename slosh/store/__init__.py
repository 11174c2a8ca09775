"""Persistence: SQLite schema, queue operations and history blobs (the only SQL in slosh)."""

from .sqlite import SCHEMA_VERSION, Claim, ConflictError, IdempotencyMismatchError, NewRun, Store

__all__ = ["SCHEMA_VERSION", "Claim", "ConflictError", "IdempotencyMismatchError", "NewRun", "Store"]
