"""What the figures show, read off the matplotlib Figure objects (slosh.plots, no server):
percentile bands against numpy, units on every axis, the Hill plot's window and keep-out
circle, and the × of every run that ended early."""

from __future__ import annotations

import re

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from slosh import plots
from slosh.store.blobs import StoredHistory
from slosh.store.reports import TallyCounts

UNITS = {"t": "s", "separation_distance": "ft", "separation_speed": "ft/s", "cos_theta": "1", "hill_r": "ft"}
DT = 0.5
SAMPLES = 41  # t = 0 .. 20 s


def _history(rng: np.random.Generator, n: int, scale: float) -> StoredHistory:
    t = np.arange(n) * DT
    distance = scale * t + rng.normal(0.0, 2.0, n)
    hill = np.stack([distance, 0.1 * distance, rng.normal(0.0, 1.0, n)], axis=1)
    return StoredHistory(
        t=t,
        channels={
            "separation_distance": distance,
            "separation_speed": np.gradient(distance, DT),
            "cos_theta": np.cos(0.05 * t * scale),
            "hill_r": hill,
            "particle_s": np.stack([np.sin(t), 0 * t, 0 * t], axis=1),
        },
        units={**UNITS, "particle_s": "ft"},
    )


def _runs(seed: int = 7) -> list[plots.Trace]:
    """13 retrograde runs (4 ended early, after 17 or 25 samples) and 9 other runs (2 ended
    early), random around their group's trend, and one nominal baseline."""
    rng = np.random.default_rng(seed)
    traces = []
    for i in range(13):
        n = (17, 25)[i % 2] if i < 4 else SAMPLES
        traces.append(
            plots.Trace(
                f"r{i}",
                _history(rng, n, 1.0),
                retrograde=True,
                incomplete=n < SAMPLES,
                closest_approach=5.0 + i,
            )
        )
    for i in range(9):
        n = 30 if i < 2 else SAMPLES
        traces.append(plots.Trace(f"o{i}", _history(rng, n, 3.0), retrograde=False, incomplete=n < SAMPLES))
    traces.append(plots.Trace("nominal", _history(rng, SAMPLES, 4.0), nominal=True))
    return traces


def _expected_band(runs: list[plots.Trace], channel: str = "separation_distance") -> np.ndarray:
    """(3, times): the 5th, 50th and 95th percentiles at each sample time over the runs that
    still have a sample there, computed one time at a time with np.percentile."""
    out = np.full((3, SAMPLES), np.nan)
    for k in range(SAMPLES):
        values = [tr.history.channels[channel][k] for tr in runs if len(tr.history.t) > k]
        out[:, k] = np.percentile(values, [5, 50, 95])
    return out


def _band_of(ax, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, low, high) of the band drawn with gid band-<key>, read off its polygons' vertices."""
    band = next(c for c in ax.collections if isinstance(c, PolyCollection) and c.get_gid() == f"band-{key}")
    vertices = np.vstack([p.vertices for p in band.get_paths()])
    t = np.unique(np.round(vertices[:, 0], 9))
    low = np.array([vertices[np.isclose(vertices[:, 0], x), 1].min() for x in t])
    high = np.array([vertices[np.isclose(vertices[:, 0], x), 1].max() for x in t])
    return t, low, high


def _line(ax, gid: str) -> Line2D:
    return next(line for line in ax.lines if line.get_gid() == gid)


def _legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_bands_are_the_percentiles_over_the_runs_still_running():
    traces = _runs()
    fig = plots.trace_figure("separation_distance", traces, style="bands")
    (ax,) = fig.axes
    for key, retrograde in (("retrograde", True), ("other", False)):
        runs = [tr for tr in traces if not tr.nominal and tr.retrograde is retrograde]
        expected = _expected_band(runs)
        t, low, high = _band_of(ax, key)
        assert np.allclose(t, np.arange(SAMPLES) * DT)
        assert low == pytest.approx(expected[0], abs=1e-9)
        assert high == pytest.approx(expected[2], abs=1e-9)
        median = _line(ax, f"median-{key}")
        assert np.allclose(median.get_xdata(), np.arange(SAMPLES) * DT)
        assert np.asarray(median.get_ydata()) == pytest.approx(expected[1], abs=1e-9)
    texts = _legend_texts(ax)
    assert "retrograde slosh runs (13 runs, 4 ended early): median and 5–95 % band" in texts
    assert "other slosh runs (9 runs, 2 ended early): median and 5–95 % band" in texts
    assert "incomplete (ended early) (6)" in texts and "nominal, no slosh (1)" in texts
    # no run's own line is drawn: the nominal baseline is the one line beside the medians
    solid = [
        line for line in ax.lines if line.get_marker() in ("None", None, "") and len(line.get_xdata()) > 1
    ]
    assert sorted(str(line.get_gid()) for line in solid) == ["None", "median-other", "median-retrograde"]


def test_a_band_counts_at_each_time_only_the_runs_with_data_there():
    t = np.arange(5.0)
    series = [(t, np.array([1.0, 2, 3, 4, 5])), (t[:3], np.array([3.0, 4, 5])), (t[:1], np.array([9.0]))]
    band = plots.percentile_band(series)
    assert band.runs.tolist() == [3, 2, 2, 1, 1]
    assert band.median.tolist() == [3.0, 3.0, 4.0, 4.0, 5.0]
    assert band.low[1] == pytest.approx(np.percentile([2.0, 4.0], 5))
    assert band.high[0] == pytest.approx(np.percentile([1.0, 3.0, 9.0], 95))
    # a sample off the common grid (an event's) is not a time of the band; a NaN is no data
    series = [(t, np.array([1.0, np.nan, 3, 4, 5])), (np.array([0.0, 0.5, 1.0]), np.array([3.0, 100.0, 5]))]
    band = plots.percentile_band(series)
    assert band.t.tolist() == t.tolist()
    assert band.runs.tolist() == [2, 1, 1, 1, 1] and band.median[1] == 5.0


def _stops(ax) -> list[tuple[float, float]]:
    return sorted(
        (float(line.get_xdata()[0]), float(line.get_ydata()[0]))
        for line in ax.lines
        if line.get_marker() == "x"
    )


def _last(tr: plots.Trace) -> tuple[float, float]:
    return float(tr.history.t[-1]), float(tr.history.channels["separation_distance"][-1])


@pytest.mark.parametrize("style", plots.STYLES)
def test_runs_that_ended_early_get_an_x_where_they_stopped(style):
    traces = _runs()
    traces[-1].incomplete = True  # the nominal baseline ended early too
    (ax,) = plots.trace_figure("separation_distance", traces, style=style).axes
    ended = [tr for tr in traces if tr.incomplete]
    assert _stops(ax) == sorted(_last(tr) for tr in ended)
    assert "incomplete (ended early) (6)" in _legend_texts(ax)
    assert "nominal, no slosh (1; 1 ended early)" in _legend_texts(ax)
    # a window that ends before any run stopped: nothing stopped inside it, no ×
    (ax,) = plots.trace_figure("separation_distance", traces, style=style, end=5.0).axes
    assert _stops(ax) == []


def test_the_hill_plot_marks_where_runs_stopped_in_every_projection():
    traces = _runs()
    fig = plots.trace_figure("hill", traces, radius=1e4)
    ended = [tr for tr in traces if tr.incomplete]
    for ax, (i, j) in zip(fig.axes, plots.HILL_PAIRS, strict=True):
        expected = sorted(
            (float(tr.history.channels["hill_r"][-1, i]), float(tr.history.channels["hill_r"][-1, j]))
            for tr in ended
        )
        assert np.array(_stops(ax)) == pytest.approx(np.array(expected))
    assert "incomplete (ended early) (6)" in _legend_texts(fig.axes[0])


UNIT = re.compile(r"\[[^\]]+\]|\(labelled levels, no unit\)")


def _labels(fig) -> list[str]:
    return [label for ax in fig.axes for label in (ax.get_xlabel(), ax.get_ylabel()) if label]


def _figures():
    traces = _runs()
    cells = {(i, j): TallyCounts(4, i, 0, 4 - i) for i in range(3) for j in range(2)}
    for name in plots.TRACE_CHANNELS:
        for style in plots.STYLES if name in plots.BAND_PLOTS else ("lines",):
            yield f"{name}-{style}", plots.trace_figure(name, traces, style=style)
    heatmap = plots.heatmap_figure(
        "C_f", [100.0, 300.0, 500.0], "fill", ["1", "2"], cells, x_label="C_f [lbm/s]",
        y_label="fill (labelled levels, no unit)",
    )  # fmt: skip
    yield "heatmap", heatmap
    yield "histogram", plots.histogram_figure([11.0, 12.0, 15.0], "ft", runs=6, threshold=13.0)


@pytest.mark.parametrize(("name", "fig"), list(_figures()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_axis_names_its_unit(name, fig):
    labels = _labels(fig)
    main = fig.axes[0]
    assert main.get_xlabel() and main.get_ylabel(), name
    for label in labels:
        assert UNIT.search(label), (name, label)
    if name.startswith("hill"):
        assert labels == [
            "forward (h1) [ft]", "left (h2) [ft]", "forward (h1) [ft]", "up (h3) [ft]", "left (h2) [ft]",
            "up (h3) [ft]",
        ]  # fmt: skip
    elif name == "heatmap":
        assert labels == ["C_f [lbm/s]", "fill (labelled levels, no unit)", "retrograde runs [count]"]
    elif name == "histogram":
        assert labels[:2] == ["closest approach after retrograde d [ft]", "runs [count]"]
        assert labels[2] == "runs with closest approach ≤ d [fraction of 6]"
    else:
        assert main.get_xlabel() == "time t [s]"
        unit = {"separation_speed": "ft/s", "cos_theta": "1"}.get(name.rsplit("-", 1)[0], "ft")
        assert main.get_ylabel().endswith(f" [{unit}]")


def test_the_hill_window_is_plus_minus_radius_with_the_keep_out_circle():
    fig = plots.trace_figure("hill", _runs(), radius=250.0, keep_out=40.0)
    fig.savefig(__import__("io").BytesIO(), format="png")  # layout and aspect applied
    for ax in fig.axes:
        assert ax.get_xlim() == pytest.approx((-250.0, 250.0))
        assert ax.get_ylim() == pytest.approx((-250.0, 250.0))
        (circle,) = [p for p in ax.patches if isinstance(p, Circle)]
        assert circle.get_radius() == 40.0 and tuple(circle.get_center()) == (0.0, 0.0)
    assert "keep-out sphere, r = 40 ft" in _legend_texts(fig.axes[0])
    assert "window: ±250 ft around the CM (radius=)" in fig.get_suptitle()


def test_a_keep_out_sphere_around_the_whole_window_is_said_not_drawn():
    """Its circle would miss the square (and one 1e12 times the window takes Agg minutes)."""
    fig = plots.trace_figure("hill", _runs(), radius=1.0, keep_out=1e12)
    assert not any(isinstance(p, Circle) for ax in fig.axes for p in ax.patches)
    assert "keep-out sphere, r = 1e+12 ft (the whole window is inside it)" in _legend_texts(fig.axes[0])
    fig = plots.trace_figure("hill", _runs(), radius=10.0, keep_out=14.1)  # it still cuts the corners
    assert all(any(isinstance(p, Circle) for p in ax.patches) for ax in fig.axes)


def _far(traces: list[plots.Trace]) -> list[plots.Trace]:
    """The runs, with a nominal baseline that goes 60,000 ft forward."""
    t = np.arange(SAMPLES) * DT
    path = np.stack([3000.0 * t, 0 * t, 0 * t], axis=1)
    far = StoredHistory(t=t, channels={"hill_r": path}, units=UNITS)
    return [*[tr for tr in traces if not tr.nominal], plots.Trace("nominal", far, nominal=True)]


def test_the_hill_window_by_default_frames_the_closest_approaches():
    traces = _far(_runs())  # retrograde closest approaches 5 .. 17 ft
    assert plots.hill_window(traces) == (34.0, "default: 2 × the largest closest approach, 17 ?")
    fig = plots.trace_figure("hill", traces)
    assert fig.axes[0].get_xlim() == pytest.approx((-34.0, 34.0))
    assert "±34 ft around the CM (default: 2 × the largest closest approach, 17 ft)" in fig.get_suptitle()
    # a keep-out sphere wider than that: the window holds it with room around it
    fig = plots.trace_figure("hill", traces, keep_out=30.0)
    assert fig.axes[2].get_ylim() == pytest.approx((-45.0, 45.0))
    # no run came back and no sphere: the whole paths, nominal included (autoscaled)
    others = [tr for tr in traces if not tr.retrograde]
    assert plots.hill_window(others)[0] is None
    fig = plots.trace_figure("hill", others)
    fig.savefig(__import__("io").BytesIO(), format="png")
    assert fig.axes[0].get_xlim()[1] >= 60_000.0


def test_only_the_channel_plots_draw_bands():
    with pytest.raises(ValueError, match="hill"):
        plots.trace_figure("hill", _runs(), style="bands")
    with pytest.raises(ValueError, match="style"):
        plots.trace_figure("separation_speed", _runs(), style="ribbons")
    assert set(plots.BAND_PLOTS) == set(plots.TRACE_CHANNELS) - {"hill"}
