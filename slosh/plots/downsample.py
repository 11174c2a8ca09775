"""Bounded plot data: every curve cut to a few points per pixel column, its peaks kept.

Why: a run stored at a 1 ms grid has 600,000 samples per channel; drawing 200 of them
means 120 million points that no figure can show (it is 900 pixels wide). So before a
curve is drawn, its time axis is cut into `BUCKETS` equal spans and each span keeps
only its first and last sample and, for every column of every plotted channel, the
sample where it is smallest and where it is largest (the "min/max per pixel column"
rule: a peak or a dip one sample wide survives, unlike with a stride), plus the first
NaN (a gap in the line stays a gap). A curve has at most about 4 x BUCKETS points per
column (fewer than that: kept whole), whatever the run's sample count.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from slosh.store.blobs import StoredHistory

BUCKETS = 1000  # about one per pixel column of a 900-px-wide figure


def _first_per_bucket(mask: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """For each bucket (starting at `starts`), the first index where `mask` holds."""
    hits = np.flatnonzero(mask)
    if hits.size == 0:
        return hits
    bucket = np.searchsorted(starts, hits, side="right") - 1
    first = np.concatenate(([True], bucket[1:] != bucket[:-1]))
    return hits[first]


def bucket_indices(t: np.ndarray, columns: Iterable[np.ndarray], buckets: int = BUCKETS) -> np.ndarray:
    """Sorted indices of the samples to keep: per time bucket, its first and last sample and
    the minimum and maximum of every column (NaN ignored; the first NaN kept)."""
    n = len(t)
    if n <= 4 * buckets:
        return np.arange(n)
    edges = np.searchsorted(t, np.linspace(float(t[0]), float(t[-1]), buckets + 1)[1:-1], side="left")
    starts = np.unique(np.concatenate(([0], edges)))
    starts = starts[starts < n]
    lengths = np.diff(np.append(starts, n))
    keep = [starts, starts + lengths - 1]
    for column in columns:
        values = np.asarray(column, dtype=float)
        for reduce in (np.fmin, np.fmax):
            extreme = np.repeat(reduce.reduceat(values, starts), lengths)
            keep.append(_first_per_bucket(values == extreme, starts))
        keep.append(_first_per_bucket(np.isnan(values), starts))
    return np.unique(np.concatenate(keep))


def for_plot(
    history: StoredHistory, channels: Iterable[str], *, end: float | None = None, buckets: int = BUCKETS
) -> StoredHistory:
    """A small copy of `history` for drawing `channels` up to `end` (all of it if None).

    The samples up to `end` are bucketed over that window (zooming in keeps detail); the
    run's last sample is kept whatever `end` is, so a plot still knows where the run
    stopped. The copy holds only new arrays: the decoded blob can be freed.
    """
    names = [c for c in channels if c in history.channels]
    t = history.t
    stop = len(t) if end is None else int(np.searchsorted(t, end, side="right"))
    columns = [np.asarray(history.channels[c])[:stop].reshape(stop, -1).T for c in names] if stop else []
    index = bucket_indices(t[:stop], [col for block in columns for col in block], buckets)
    if len(t) and (index.size == 0 or index[-1] != len(t) - 1):
        index = np.append(index, len(t) - 1)
    return StoredHistory(
        t=np.array(t[index]),
        channels={c: np.array(np.asarray(history.channels[c])[index]) for c in names},
        units={k: v for k, v in history.units.items() if k == "t" or k in names},
        events=[],
    )
