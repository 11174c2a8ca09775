"""Plot downsampling: bounded points per curve, peaks and the run's end kept."""

from __future__ import annotations

import numpy as np
import pytest

from slosh.plots.downsample import BUCKETS, GRID_POINTS, bucket_indices, for_plot, on_grid
from slosh.store.blobs import StoredHistory


def _long(n: int = 600_001) -> StoredHistory:
    t = np.arange(n) * 0.001
    distance = 100.0 + np.sin(t)
    distance[123_457] = 500.0  # a one-sample spike
    distance[400_001] = -50.0  # and a one-sample dip
    distance[300_300] = np.nan  # and a one-sample gap, in the middle of a bucket
    hill = np.stack([t, np.cos(t), np.full(n, np.nan)], axis=1)
    hill[:10, 2] = 1.0
    return StoredHistory(
        t=t,
        channels={"separation_distance": distance, "hill_r": hill, "omega": np.zeros((n, 3))},
        units={"t": "s", "separation_distance": "ft", "hill_r": "ft", "omega": "rad/s"},
        events=[{"t": 1.0, "kind": "contact"}],
    )


def test_a_long_curve_is_bounded_and_keeps_its_peaks_and_ends():
    h = _long()
    out = for_plot(h, ["separation_distance"])
    assert len(out.t) <= 4 * BUCKETS + 1
    assert np.nanmax(out.channels["separation_distance"]) == 500.0
    assert np.nanmin(out.channels["separation_distance"]) == -50.0
    assert np.isnan(out.channels["separation_distance"]).sum() == 1  # the gap stays a gap
    assert out.t[0] == 0.0 and out.t[-1] == h.t[-1]
    assert np.all(np.diff(out.t) >= 0)
    assert list(out.channels) == ["separation_distance"] and set(out.units) == {"t", "separation_distance"}
    # each kept sample is an original sample, paired with its own time
    index = np.searchsorted(h.t, out.t)
    assert np.array_equal(
        out.channels["separation_distance"], h.channels["separation_distance"][index], equal_nan=True
    )


def test_vector_channels_keep_each_columns_extremes_and_nan_gaps():
    h = _long()
    out = for_plot(h, ["hill_r"])
    r = out.channels["hill_r"]
    assert r.shape[1] == 3 and len(r) <= 10 * BUCKETS
    assert r[:, 1].max() == h.channels["hill_r"][:, 1].max()
    assert r[:, 1].min() == h.channels["hill_r"][:, 1].min()
    assert np.isnan(r[:, 2]).any() and (r[:, 2] == 1.0).any()  # the gap stays a gap


def test_end_zooms_in_and_keeps_where_the_run_stopped():
    h = _long()
    out = for_plot(h, ["separation_distance"], end=60.0)
    inside = out.t[out.t <= 60.0]
    assert len(inside) > BUCKETS  # buckets over the window, not over the whole run (~200 here)
    assert out.t[-1] == h.t[-1]  # one sample beyond: the plot still knows the run went on
    assert len(out.t) == len(inside) + 1


def test_short_histories_are_kept_whole():
    t = np.linspace(0, 10, 3 * BUCKETS)
    assert np.array_equal(bucket_indices(t, [np.sin(t)]), np.arange(len(t)))
    h = StoredHistory(t=t, channels={"cos_theta": np.cos(t)}, units={})
    out = for_plot(h, ["cos_theta", "particle_s"])  # a channel it lacks is left out
    assert np.array_equal(out.t, t) and list(out.channels) == ["cos_theta"]
    assert len(for_plot(h, ["cos_theta"], end=-1.0).t) == 1  # nothing in the window: the end only


def _engine_like(n: int, interval: float = 0.001, events=(0.0123, 7.5005)) -> StoredHistory:
    """A run on the engine's grid k * interval, with a sample at each event instant between."""
    t = np.arange(n) * interval
    t = np.sort(np.concatenate([t, [e for e in events if e < t[-1]]]))
    distance = 10.0 + t
    return StoredHistory(t=t, channels={"separation_distance": distance}, units={"t": "s"}, events=[])


def test_runs_of_a_sweep_share_one_band_grid_whatever_their_length():
    """A complete run and one that ended early keep the same times (a prefix of them), on the
    output grid, event samples dropped, and at most GRID_POINTS of them over the span."""
    full, early = _engine_like(600_001), _engine_like(250_001)
    a = on_grid(full, ["separation_distance"], span=600.0)
    b = on_grid(early, ["separation_distance"], span=600.0)
    assert GRID_POINTS - 1 <= len(a.t) <= GRID_POINTS + 1
    assert np.array_equal(b.t[:-1], a.t[: len(b.t) - 1])  # a prefix of the same times, then its stop
    assert b.t[-2] < early.t[-1] < a.t[len(b.t) - 1]
    step = np.diff(a.t)
    assert step == pytest.approx(np.full(len(step), step[0]), abs=1e-9)
    assert round(step[0] / 0.001) * 0.001 == pytest.approx(step[0], abs=1e-12)  # whole output intervals
    assert not np.isin([0.0123, 7.5005], a.t).any()  # the events' samples are off the grid
    assert b.t[-1] == early.t[-1] and a.t[-1] == full.t[-1]  # where each run stopped
    index = np.searchsorted(full.t, a.t)  # each kept sample is the run's own, with its own time
    assert np.array_equal(a.channels["separation_distance"], full.channels["separation_distance"][index])


def test_a_short_window_keeps_every_sample_on_the_grid():
    h = _engine_like(2001, interval=0.5, events=(3.25,))
    out = on_grid(h, ["separation_distance"], end=60.0, span=60.0)
    assert out.t.tolist()[:-1] == (np.arange(121) * 0.5).tolist()  # 0 .. 60 s, every sample
    assert out.t[-1] == h.t[-1]  # and where the run stopped, beyond the window
    assert len(on_grid(h, ["separation_distance"], end=-1.0).t) == 1  # nothing in the window
