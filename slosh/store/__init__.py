"""Persistence: SQLite schema, queue operations and history blobs (the only SQL in slosh)."""

from .sqlite import (
    COMPLETE_ENDINGS,
    SCHEMA_VERSION,
    TERMINATIONS,
    Claim,
    ConflictError,
    IdempotencyMismatchError,
    NewRun,
    Store,
    TallyCounts,
    ending,
)

__all__ = [
    "COMPLETE_ENDINGS",
    "SCHEMA_VERSION",
    "TERMINATIONS",
    "Claim",
    "ConflictError",
    "IdempotencyMismatchError",
    "NewRun",
    "Store",
    "TallyCounts",
    "ending",
]
