"""Plot downsampling: bounded points per curve, peaks and the run's end kept."""

from __future__ import annotations

import numpy as np

from slosh.plots.downsample import BUCKETS, bucket_indices, for_plot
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
