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

from slosh.stored_history import StoredHistory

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


GRID_POINTS = 4 * BUCKETS  # the most times of a band's grid (as many as a line's points)


def _spacing(t: np.ndarray) -> float | None:
    """The output grid's spacing: the median step (event samples off the grid are few), to
    12 significant digits so that every run of a sweep gets the same value."""
    steps = np.diff(t)
    steps = steps[steps > 0]
    if steps.size == 0:
        return None
    return float(f"{float(np.median(steps)):.12g}")


def on_grid(
    history: StoredHistory,
    channels: Iterable[str],
    *,
    end: float | None = None,
    span: float | None = None,
    points: int = GRID_POINTS,
) -> StoredHistory:
    """The samples of `history` at the times of a grid every run of a sweep shares, for
    percentile bands across runs (slosh.plots.percentile_band), up to `end`.

    Why not for_plot: a band needs each run's value at the same times, and for_plot keeps
    each run's own extremes. The grid is t0 + k * step, step a whole number of output
    intervals, the fewest that leave at most `points` times over `span` (the longest
    run's end, or the window: the same for every run, so a run that ended early gets a
    prefix of the same times). Samples off that grid (an event's) are dropped; the run's
    last sample is kept whatever `end` is, so a plot knows where it stopped (the band
    ignores it unless it is on the grid).
    """
    names = [c for c in channels if c in history.channels]
    t = np.asarray(history.t, dtype=float)
    n = len(t)
    stop = n if end is None else int(np.searchsorted(t, end, side="right"))
    dt = _spacing(t[:stop]) if stop > 1 else None
    if dt is None:
        index = np.arange(stop)
    else:
        t0 = float(t[0])
        span = float(span) if span is not None and span > 0 else float(t[stop - 1]) - t0
        stride = max(1, int(np.ceil(span / dt / points - 1e-9)))
        step = stride * dt
        grid = t0 + step * np.arange(int(np.floor((float(t[stop - 1]) - t0) / step + 1e-9)) + 1)
        tol = 1e-6 * dt
        j = np.minimum(np.searchsorted(t[:stop], grid - tol, side="left"), stop - 1)
        index = j[np.abs(t[j] - grid) <= tol]
    if n and (index.size == 0 or index[-1] != n - 1):
        index = np.append(index, n - 1)
    return StoredHistory(
        t=np.array(t[index]),
        channels={c: np.array(np.asarray(history.channels[c])[index]) for c in names},
        units={k: v for k, v in history.units.items() if k == "t" or k in names},
        events=[],
    )
