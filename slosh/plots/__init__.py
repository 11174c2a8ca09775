"""Plots of sweeps and runs: data in, figures out (matplotlib, Agg backend; no HTTP here).

Every plot has a function that takes plain data (decoded histories, summaries, tally
cells) and returns the matplotlib Figure (`trace_figure`, `heatmap_figure`,
`histogram_figure`: what the tests inspect), and one that returns it encoded (`fmt` "png"
or "svg": `render_traces`, `retrograde_heatmap`, `closest_approach_histogram`). The
service's plot router selects the data; `render_traces(name, ...)` dispatches the
time-history plots by name.

Every axis names its unit (`time t [s]`, `separation distance [ft]`); where the data does
not say it, the label says `?` or that there is none, never a guessed one.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")


import numpy as np
from matplotlib.figure import Figure

from slosh.stored_history import StoredHistory

FORMATS = {"png": "image/png", "svg": "image/svg+xml"}
SIZE = (9.0, 5.0)  # inches; at DPI 100 a PNG is 900 x 500
DPI = 100
RETRO = "#d62728"
PROGRADE = "#1f77b4"
NOMINAL = "black"
KEEP_OUT = "#2ca02c"
INCOMPLETE = "#555555"  # the legend's colour for "ended early"; the line keeps its retrograde colour
INCOMPLETE_LS = ":"  # a run that ended early: dotted, with an × where it stopped
# style=bands: per group of runs, the median and this envelope across runs at each time
STYLES = ("lines", "bands")
BAND_PERCENTILES = (5.0, 50.0, 95.0)
# The Hill plot's default window (no radius=): this many times the largest closest
# approach of the retrograde runs drawn, and at least this many keep-out radii.
HILL_ZOOM = 2.0
KEEP_OUT_MARGIN = 1.5

matplotlib.rcParams.update(
    {
        "font.size": 11,
        "axes.titlesize": 12,
        "axes.labelsize": 11,
        "legend.fontsize": 9,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "svg.fonttype": "none",
    }
)


@dataclass
class Trace:
    """One run's history for an overlay plot."""

    label: str
    history: StoredHistory
    retrograde: bool | None = None
    nominal: bool = False
    incomplete: bool = False  # ended early (event limit, ...): its line stops short of the duration
    closest_approach: float | None = None  # the summary's, of a retrograde run (the Hill plot's zoom)


def _figure(size: tuple[float, float] = SIZE) -> Figure:
    return Figure(figsize=size, dpi=DPI, layout="constrained")


def _encode(fig: Figure, fmt: str) -> bytes:
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; known: {list(FORMATS)}")
    out = io.BytesIO()
    fig.savefig(out, format=fmt, dpi=DPI)
    return out.getvalue()


def _unit(traces: Sequence[Trace], channel: str) -> str:
    for tr in traces:
        if channel in tr.history.units:
            return tr.history.units[channel]
    return "?"


def _t_unit(traces: Sequence[Trace]) -> str:
    for tr in traces:
        return tr.history.units.get("t", "s")
    return "s"


def _style(tr: Trace, many: bool) -> dict:
    if tr.nominal:
        return {"color": NOMINAL, "lw": 1.6, "ls": "--", "alpha": 0.9, "zorder": 3}
    color = RETRO if tr.retrograde else PROGRADE
    style = {"color": color, "lw": 0.8 if many else 1.4, "alpha": 0.35 if many else 0.9, "zorder": 2}
    if tr.incomplete:  # drawn on top, dotted and opaque enough to be seen among many
        style.update(ls=INCOMPLETE_LS, lw=1.6, alpha=0.95, zorder=2.5)
    return style


def _mark_stop(ax, tr: Trace, x, y, color: str) -> None:
    """An × at the last drawn point of a run that ended early (every overlay, lines or bands)."""
    if not tr.incomplete:
        return
    finite = np.flatnonzero(np.isfinite(np.asarray(x, dtype=float)) & np.isfinite(np.asarray(y, dtype=float)))
    if finite.size:
        i = finite[-1]
        ax.plot([x[i]], [y[i]], "x", ms=8, mew=2, color=color, zorder=4, label="_ended early")


def _sort_key(tr: Trace) -> tuple[bool, bool, bool]:
    """Nominal last (on top), retrograde over the others, incomplete over complete ones."""
    return (tr.nominal, bool(tr.retrograde), tr.incomplete)


def _nominal_handle(traces: Sequence[Trace]):
    from matplotlib.lines import Line2D

    nominal = [t for t in traces if t.nominal]
    if not nominal:
        return None
    ended = sum(1 for t in nominal if t.incomplete)
    note = f"; {ended} ended early" if ended else ""
    return Line2D([], [], color=NOMINAL, lw=1.6, ls="--", label=f"nominal, no slosh ({len(nominal)}{note})")


def _incomplete_handle(n: int):
    from matplotlib.lines import Line2D

    return Line2D(
        [],
        [],
        color=INCOMPLETE,
        lw=1.6,
        ls=INCOMPLETE_LS,
        marker="x",
        label=f"incomplete (ended early) ({n})",
    )


def _legend(ax, traces: Sequence[Trace], extra: Sequence = ()) -> None:
    """Counts by kind; a run that ended early is counted as incomplete (and as retrograde if
    it was), never among the "other" runs, whose answer it does not have."""
    from matplotlib.lines import Line2D

    handles = []
    runs = [t for t in traces if not t.nominal]
    incomplete = {"ls": INCOMPLETE_LS, "marker": "x"}
    if len(runs) == 1 and len(traces) <= 2 and runs[0].label:  # one run (over its baseline)
        run = runs[0]
        label = run.label + (" — incomplete (ended early)" if run.incomplete else "")
        style = incomplete if run.incomplete else {}
        handles.append(
            Line2D([], [], color=RETRO if run.retrograde else PROGRADE, lw=1.5, label=label, **style)
        )
    else:
        if any(t.retrograde for t in runs):
            n = sum(1 for t in runs if t.retrograde)
            handles.append(Line2D([], [], color=RETRO, lw=1.5, label=f"retrograde slosh runs ({n})"))
        if any(not t.retrograde and not t.incomplete for t in runs):
            n = sum(1 for t in runs if not t.retrograde and not t.incomplete)
            handles.append(Line2D([], [], color=PROGRADE, lw=1.5, label=f"other slosh runs ({n})"))
        if any(t.incomplete for t in runs):
            handles.append(_incomplete_handle(sum(1 for t in runs if t.incomplete)))
    nominal = _nominal_handle(traces)
    if nominal is not None:
        handles.append(nominal)
    handles += list(extra)
    if handles:
        ax.legend(handles=handles, loc="best")


def _empty(ax, text: str = "no runs match this selection") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=13, color="grey")


def _window(h: StoredHistory, end: float | None) -> slice:
    if end is None:
        return slice(None)
    return slice(0, int(np.searchsorted(h.t, end, side="right")))


def _stopped_inside(h: StoredHistory, end: float | None) -> bool:
    """Whether the run's last sample is inside the plotted window (else it went on past it)."""
    return end is None or (len(h.t) > 0 and h.t[-1] <= end)


def _series(
    tr: Trace, channel: str, component: int | None, end: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """The run's (t, values) of `channel` (or one column of it) inside the window."""
    h = tr.history
    w = _window(h, end)
    y = np.asarray(h.channels[channel], dtype=float)[w]
    if component is not None:
        y = y[:, component]
    return np.asarray(h.t, dtype=float)[w], y


# ----- percentile bands ------------------------------------------------------------------


@dataclass
class Band:
    """A group's envelope across runs at each time of `t`: the 5th, 50th and 95th percentiles
    (BAND_PERCENTILES) over the runs with data there, and how many runs that is."""

    t: np.ndarray
    low: np.ndarray
    median: np.ndarray
    high: np.ndarray
    runs: np.ndarray  # runs with a finite value at each time


def _align(grid: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """`y` placed at the times of `grid` it was sampled at (to 1e-6 of a grid step); NaN at
    the grid times it has no sample for (the run had ended, or it lies off this grid)."""
    out = np.full(len(grid), np.nan)
    if not len(t) or not len(grid):
        return out
    if len(grid) == 1:
        pick = np.zeros(len(t), dtype=int)
        tol = 1e-9 * max(1.0, abs(float(grid[0])))
    else:
        j = np.clip(np.searchsorted(grid, t), 1, len(grid) - 1)
        pick = np.where(np.abs(t - grid[j - 1]) <= np.abs(grid[j] - t), j - 1, j)
        tol = 1e-6 * float(np.median(np.diff(grid)))
    hit = np.abs(grid[pick] - t) <= tol
    out[pick[hit]] = y[hit]
    out[~np.isfinite(out)] = np.nan
    return out


def percentile_band(series: Sequence[tuple[np.ndarray, np.ndarray]]) -> Band:
    """The band of a group of runs, each given as (t, values) on a common output grid.

    The times are those of the run with the most samples (the runs of a sweep share one
    output grid; slosh.plots.downsample.on_grid keeps the same times of each); at each of
    them the percentiles are over the runs that have a value there, so a run that ended
    early counts up to where it stopped and not after (`runs` says how many remain).
    """
    if not series:
        empty = np.zeros(0)
        return Band(empty, empty, empty, empty, np.zeros(0, dtype=int))
    grid = np.asarray(max(series, key=lambda s: len(s[0]))[0], dtype=float)
    values = np.vstack([_align(grid, np.asarray(t, float), np.asarray(y, float)) for t, y in series])
    count = np.isfinite(values).sum(axis=0)
    low, median, high = (np.full(len(grid), np.nan) for _ in range(3))
    have = count > 0
    if have.any():  # a time no run reaches stays NaN (nanpercentile would warn of an empty slice)
        low[have], median[have], high[have] = np.nanpercentile(values[:, have], BAND_PERCENTILES, axis=0)
    return Band(grid, low, median, high, count)


def _percent(p: float) -> str:
    return f"{p:g}"


def _draw_bands(ax, runs: Sequence[Trace], channel: str, component: int | None, end: float | None) -> list:
    """Per group (retrograde, other), the median line over a 5–95 % envelope; an × where each
    run that ended early stopped. Returns the legend's (handle, label) pairs."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    low, high = _percent(BAND_PERCENTILES[0]), _percent(BAND_PERCENTILES[2])
    entries = []
    for key, flag, color, name in (
        ("retrograde", True, RETRO, "retrograde slosh runs"),
        ("other", False, PROGRADE, "other slosh runs"),
    ):
        members = [t for t in runs if bool(t.retrograde) == flag]
        if not members:
            continue
        series = [_series(t, channel, component, end) for t in members]
        band = percentile_band(series)
        ax.fill_between(
            band.t, band.low, band.high, color=color, alpha=0.25, lw=0, zorder=1.5, gid=f"band-{key}"
        )
        ax.plot(band.t, band.median, color=color, lw=1.8, zorder=2, gid=f"median-{key}")
        for tr, (t, y) in zip(members, series, strict=True):
            if _stopped_inside(tr.history, end):
                _mark_stop(ax, tr, t, y, color)
        ended = sum(1 for t in members if t.incomplete)
        note = f", {ended} ended early" if ended else ""
        handle = (Patch(facecolor=color, alpha=0.25, lw=0), Line2D([], [], color=color, lw=1.8))
        entries.append((handle, f"{name} ({len(members)} runs{note}): median and {low}–{high} % band"))
    ended = sum(1 for t in runs if t.incomplete)
    if ended:
        handle = _incomplete_handle(ended)
        entries.append((handle, handle.get_label()))
    return entries


# ----- time histories --------------------------------------------------------------------


def channel_figure(
    traces: Sequence[Trace],
    channel: str,
    *,
    component: int | None = None,
    ylabel: str,
    title: str,
    end: float | None = None,
    zero_line: bool = False,
    style: str = "lines",
) -> Figure:
    """One channel (or one component of a vector channel) against time, every trace overlaid
    (`style="lines"`), or each group of runs as its median and 5–95 % envelope
    (`style="bands"`: 200 lines merge into one red smear, a band can be read); nominal
    baselines are lines either way."""
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; known: {list(STYLES)}")
    fig = _figure()
    ax = fig.add_subplot()
    traces = [t for t in traces if channel in t.history.channels]  # nominal runs have no particle
    many = sum(1 for t in traces if not t.nominal) > 8
    drawn = 0
    band_handles = []
    if style == "bands":
        runs = [t for t in traces if not t.nominal]
        if runs:
            band_handles = _draw_bands(ax, runs, channel, component, end)
        drawn = len(runs)
    for tr in sorted(traces, key=_sort_key):
        if style == "bands" and not tr.nominal:
            continue
        t, y = _series(tr, channel, component, end)
        line_style = _style(tr, many)
        ax.plot(t, y, **line_style)
        if _stopped_inside(tr.history, end):
            _mark_stop(ax, tr, t, y, line_style["color"])
        drawn += 1
    if zero_line:
        ax.axhline(0.0, color="grey", lw=1.0, zorder=1)
    if not drawn:
        _empty(ax)
    elif style == "bands":
        handles = [h for h, _ in band_handles]
        labels = [label for _, label in band_handles]
        nominal = _nominal_handle(traces)
        if nominal is not None:
            handles.append(nominal)
            labels.append(nominal.get_label())
        ax.legend(handles=handles, labels=labels, loc="best")
    else:
        _legend(ax, traces)
    if end is not None:
        ax.set_xlim(left=0.0, right=end)
    ax.set_xlabel(f"time t [{_t_unit(traces)}]")
    ax.set_ylabel(f"{ylabel} [{_unit(traces, channel)}]")
    ax.set_title(title)
    return fig


def channel_vs_time(traces: Sequence[Trace], channel: str, *, fmt: str = "png", **options) -> bytes:
    """channel_figure, encoded."""
    return _encode(channel_figure(traces, channel, **options), fmt)


# The channels each time-history plot draws (the service loads only those), and the plots
# that stop at a time of their own unless `end=` says otherwise.
TRACE_CHANNELS = {
    "separation_distance": ("separation_distance",),
    "separation_speed": ("separation_speed",),
    "cos_theta": ("cos_theta",),
    "particle_x": ("particle_s",),
    "hill": ("hill_r",),
}
DEFAULT_END = {"cos_theta": 60.0}
# The plots that draw one tank's channel (`tank=`: tank i's `particle_s[i]`, tank 0's
# `particle_s`); the engine names tank i's particle channels so (slosh.engine._results).
TANK_PLOTS = ("particle_x",)
TANK_CHANNELS = ("particle_s", "contact")


def tank_channel(channel: str, tank: int) -> str:
    """The history channel of tank `tank` for one of TANK_CHANNELS: `particle_s` for tank 0,
    `particle_s[1]` for tank 1, ...; other channels are the vehicle's, the same for every tank."""
    if tank < 0:
        raise ValueError(f"tank {tank}: tanks are numbered from 0")
    return f"{channel}[{tank}]" if tank and channel in TANK_CHANNELS else channel


def plot_channels(name: str, tank: int = 0) -> tuple[str, ...]:
    """The channels plot `name` draws for tank `tank` (what the service loads); a ValueError
    for a tank other than 0 on a plot not of TANK_PLOTS."""
    if name not in TRACE_CHANNELS:
        raise ValueError(f"unknown plot {name!r}; known: {list(TRACE_CHANNELS)}")
    if tank and name not in TANK_PLOTS:
        raise ValueError(f"plot {name!r} draws no tank's channel; tank= is for {list(TANK_PLOTS)}")
    return tuple(tank_channel(c, tank) for c in TRACE_CHANNELS[name])


# What each plot of one channel against time draws (channel_figure's arguments).
CHANNEL_PLOTS = {
    "separation_distance": {
        "channel": "separation_distance",
        "ylabel": "separation distance",
        "title": "Separation distance, SM to CM",
    },
    "separation_speed": {
        "channel": "separation_speed",
        "ylabel": "separation speed",
        "title": "Separation speed (negative: retrograde, closing)",
        "zero_line": True,
    },
    "cos_theta": {
        "channel": "cos_theta",
        "ylabel": "cos θ (SM x axis now vs. at t = 0)",
        "title": "cos θ over the first {end:g} s",
        "zero_line": True,
    },
    "particle_x": {
        "channel": "particle_s",
        "component": 0,
        "ylabel": "particle x along the tank axis",
        "title": "Slosh: particle position along the tank axis",
    },
}
# The plots that draw style=bands (the Hill plot draws 2-D paths: a band across runs at one
# time is no path, so it takes lines only).
BAND_PLOTS = tuple(CHANNEL_PLOTS)


# ----- the Hill frame --------------------------------------------------------------------

HILL_AXES = ("forward (h1)", "left (h2)", "up (h3)")
HILL_PAIRS = ((0, 1), (0, 2), (1, 2))


def hill_window(
    traces: Sequence[Trace], radius: float | None = None, keep_out: float | None = None, unit: str = "?"
) -> tuple[float | None, str]:
    """The half-width of the Hill plot's window around the CM, and why (for the title).

    `radius` if given; else HILL_ZOOM times the largest closest approach of the retrograde
    runs drawn (their summaries'), so that every approach is inside with room around it,
    and at least KEEP_OUT_MARGIN keep-out radii; None (the whole paths, autoscaled) when no
    run drawn came back and there is no keep-out sphere to frame.
    """
    if radius is not None:
        return float(radius), "radius="
    approaches = [
        float(t.closest_approach)
        for t in traces
        if not t.nominal
        and t.retrograde
        and t.closest_approach is not None
        and np.isfinite(t.closest_approach)
    ]
    candidates = []
    if approaches and max(approaches) > 0:
        largest = max(approaches)
        candidates.append(
            (HILL_ZOOM * largest, f"{HILL_ZOOM:g} × the largest closest approach, {largest:.4g} {unit}")
        )
    if keep_out is not None:
        candidates.append((KEEP_OUT_MARGIN * float(keep_out), f"{KEEP_OUT_MARGIN:g} × the keep-out radius"))
    candidates = [c for c in candidates if np.isfinite(c[0])]
    if not candidates:
        return None, "no run drawn came back, no keep_out="
    best = max(candidates)
    return best[0], f"default: {best[1]}"


def hill_figure(
    traces: Sequence[Trace],
    *,
    title: str = "",
    end: float | None = None,
    radius: float | None = None,
    keep_out: float | None = None,
) -> Figure:
    """SM position relative to the CM in the Hill frame: forward-left, forward-up, left-up.

    The axes span ±radius around the CM (the origin; hill_window says what radius is by
    default), paths leaving that square are clipped; `keep_out` draws the keep-out sphere,
    a circle of that radius in each projection.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    fig = _figure((13.0, 4.8))
    axes = fig.subplots(1, 3)
    unit = _unit(traces, "hill_r")
    many = sum(1 for t in traces if not t.nominal) > 8
    drawn = 0
    for tr in sorted(traces, key=_sort_key):
        if "hill_r" not in tr.history.channels:
            continue
        r = np.asarray(tr.history.channels["hill_r"], dtype=float)[_window(tr.history, end)]
        style = _style(tr, many)
        for ax, (i, j) in zip(axes, HILL_PAIRS, strict=True):
            ax.plot(r[:, i], r[:, j], **style)
            if tr.incomplete and _stopped_inside(tr.history, end):
                _mark_stop(ax, tr, r[:, i], r[:, j], style["color"])
            else:
                ax.plot(r[-1:, i], r[-1:, j], "o", ms=3, color=style["color"])
        drawn += 1
    half, why = hill_window(traces, radius, keep_out, unit)
    # A sphere whose circle misses the square (the window's corners are √2·half out) is not
    # drawn: the window lies inside it, and a circle vastly wider than the axes would take
    # the renderer minutes to cut into segments.
    circle = keep_out is not None and (half is None or keep_out <= np.sqrt(2.0) * half)
    for ax, (i, j) in zip(axes, HILL_PAIRS, strict=True):
        ax.plot([0], [0], marker="*", ms=12, color="goldenrod", ls="none", zorder=4, label="CM")
        if circle:
            ax.add_patch(
                Circle(
                    (0.0, 0.0),
                    keep_out,
                    fill=False,
                    ec=KEEP_OUT,
                    ls="--",
                    lw=1.4,
                    zorder=3.5,
                    gid=f"keep-out-h{i + 1}h{j + 1}",
                )
            )
        ax.set_xlabel(f"{HILL_AXES[i]} [{unit}]")
        ax.set_ylabel(f"{HILL_AXES[j]} [{unit}]")
        if half is None:
            ax.set_aspect("equal", adjustable="datalim")
        else:  # the limits stay ±half: the box, not the data range, gives way to equal aspect
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_aspect("equal", adjustable="box")
    extra = []
    if keep_out is not None:
        label = f"keep-out sphere, r = {keep_out:g} {unit}" + (
            "" if circle else " (the whole window is inside it)"
        )
        extra.append(Line2D([], [], color=KEEP_OUT, ls="--", lw=1.4, label=label))
    if not drawn:
        _empty(axes[1])
        if extra:
            axes[0].legend(handles=extra, loc="best")
    else:
        _legend(axes[0], traces, extra)
    head = title or "SM trajectory relative to the CM, Hill frame projections (● end, × ended early)"
    window = "whole paths" if half is None else f"±{half:.4g} {unit} around the CM"
    fig.suptitle(f"{head}\nwindow: {window} ({why})")
    return fig


def hill_projections(traces: Sequence[Trace], *, fmt: str = "png", **options) -> bytes:
    """hill_figure, encoded."""
    return _encode(hill_figure(traces, **options), fmt)


def _quote(retro: int, not_retro: int, unknown: int) -> tuple[float | None, object]:
    """A cell's retrograde fraction (over the runs whose answer is known) and its Wilson 95 %
    interval, widened over the `unknown` runs (slosh.sweeps.intervals; None without runs)."""
    from slosh.sweeps.intervals import fraction, retrograde_interval

    return fraction(retro, not_retro), retrograde_interval(retro, not_retro, unknown)


def _fraction_text(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _heatmap_text(c: Sequence[int], cell_pt: tuple[float, float]) -> tuple[str, float] | None:
    """The full text of one cell (`retrograde/runs`, `+k inc.`, `fraction [low,high]`) and the
    font size that fits it into a cell of `cell_pt` (width, height) points; None if even a
    6-pt font would not fit (the map then shows fractions only)."""
    runs, retro, inc, not_retro = c[0], c[1], c[2], c[3]
    failed = c[4] if len(c) > 4 else 0
    head = [f"{retro}/{runs}"] + ([f"+{inc} inc."] if inc else []) + ([f"+{failed} failed"] if failed else [])
    frac, interval = _quote(retro, not_retro, runs - retro - not_retro + failed)
    tail = [] if interval is None else [_fraction_text(frac), f"[{interval.low:.2f},{interval.high:.2f}]"]
    best = None
    # the fraction and its interval on one line, or (narrow cells) on two
    for lines in ([*head, " ".join(tail)] if tail else head, [*head, *tail]):
        size = min(10.0, cell_pt[0] / (0.62 * max(len(t) for t in lines)), cell_pt[1] / (1.3 * len(lines)))
        if best is None or size > best[1] + 0.5:
            best = ("\n".join(lines), size)
    return best if best[1] >= 6.0 else None


def heatmap_figure(
    x_name: str,
    x_levels: Sequence,
    y_name: str,
    y_levels: Sequence,
    cells: dict[tuple[int, int], Sequence[int]],
    *,
    x_label: str | None = None,
    y_label: str | None = None,
    title: str = "",
) -> Figure:
    """Retrograde runs per cell of two factors; each cell prints `retrograde/runs` and the
    retrograde fraction with its Wilson 95 % interval (`0.34 [0.21,0.51]`).

    `cells[(i, j)] = (runs, retrograde, incomplete, not_retrograde[, failed])` for x level i
    and y level j (a store TallyCounts). The fraction is over the runs whose answer is known
    and the interval covers every way the unknown runs (incomplete unflagged, and failed)
    could have gone, as in the tally (slosh.sweeps.intervals); a cell with failed runs says
    `+n failed` (an asterisk on a crowded map). A cell with runs that ended early says so (`+2 inc.`)
    and gets a hatched border. A crowded map (more than 120 cells, or cells too small for
    the whole text) prints the fraction alone, with an asterisk for incomplete runs.

    `x_label`, `y_label`: the axis titles, each factor's name with its unit (`C_f [lbm/s]`)
    or a word that it has none (the caller knows the factors; default the bare name).
    """
    from matplotlib.patches import Rectangle

    from slosh.sweeps.intervals import fraction as known_fraction

    nx, ny = len(x_levels), len(y_levels)
    counts = np.zeros((ny, nx))
    for (i, j), c in cells.items():
        counts[j, i] = c[1]
    small = nx * ny > 120
    if small:
        width = min(18.0, max(7.0, 0.45 * nx + 3.0))
        height = min(14.0, max(4.5, 0.35 * ny + 2.0))
    else:  # room for three or four lines per cell
        width = min(18.0, max(7.0, 1.0 * nx + 3.0))
        height = min(14.0, max(4.5, 0.7 * ny + 2.5))
    # about what is left for the cells: tick labels, axis labels and colour bar take ~2.4 in
    # across, the title (two or three lines) and the x axis ~1.9 in down
    cell_pt = ((width - 2.4) * 72.0 / max(nx, 1), (height - 1.9) * 72.0 / max(ny, 1))
    texts = {} if small else {key: _heatmap_text(c, cell_pt) for key, c in cells.items()}
    small = small or any(t is None for t in texts.values())
    fig = _figure((width, height))
    ax = fig.add_subplot()
    vmax = max(1.0, float(counts.max()))
    image = ax.imshow(counts, origin="lower", cmap="Reds", vmin=0, vmax=vmax, aspect="auto")
    for (i, j), c in cells.items():
        retro, inc, not_retro = c[1], c[2], c[3]
        if small:
            failed = c[4] if len(c) > 4 else 0
            text = _fraction_text(known_fraction(retro, not_retro)) + ("*" if inc or failed else "")
            size = 7.0
        else:
            text, size = texts[(i, j)]
        color = "white" if retro > 0.6 * vmax else "black"
        ax.text(i, j, text, ha="center", va="center", fontsize=size, color=color)
        if inc:
            ax.add_patch(
                Rectangle(
                    (i - 0.5, j - 0.5), 1, 1, fill=False, hatch="//", edgecolor=INCOMPLETE, lw=0.0, alpha=0.5
                )
            )
    ax.set_xticks(range(nx), [_fmt_level(v) for v in x_levels], rotation=60 if nx > 8 else 0)
    ax.set_yticks(range(ny), [_fmt_level(v) for v in y_levels])
    ax.set_xlabel(x_label or x_name)
    ax.set_ylabel(y_label or y_name)
    ax.grid(False)
    from matplotlib.ticker import MaxNLocator

    bar = fig.colorbar(image, ax=ax, label="retrograde runs [count]")
    bar.ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: whole ticks
    total = sum(c[0] for c in cells.values())
    retro_total = sum(c[1] for c in cells.values())
    inc_total = sum(c[2] for c in cells.values())
    legend = (
        "cell: retrograde/runs, retrograde fraction [Wilson 95 % interval]"
        if not small
        else "cell: retrograde fraction of the runs whose answer is known (colour: retrograde runs)"
    )
    text = f"Retrograde runs by {y_name} × {x_name} ({retro_total} of {total})\n{legend}"
    if inc_total:  # on a line of its own: the title would not fit the figure
        mark = "*" if small else "+n inc."
        text += f"\n{mark}, hatched: incomplete (ended early), {inc_total} in all"
    ax.set_title(title or text)
    return fig


def retrograde_heatmap(*args, fmt: str = "png", **options) -> bytes:
    """heatmap_figure, encoded."""
    return _encode(heatmap_figure(*args, **options), fmt)


def _fmt_level(v) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def threshold_fraction(
    values: Sequence[float | None],
    incomplete_values: Sequence[float | None],
    *,
    runs: int,
    incomplete: int,
    threshold: float,
):
    """(below, not_below, unknown) runs for closest approach below `threshold`, and their
    fraction and Wilson 95 % interval, the way the tally counts retrograde runs.

    A retrograde run below it is below for good, even if it ended early (more time can only
    bring it closer); a complete run not below it is known not to be; a run that ended
    early and is not below it is unknown (it might have come back, or closer, later).
    `values` are the closest approaches of the retrograde runs, `incomplete_values` those of
    the retrograde runs among them that ended early, `incomplete` all runs that did.
    """
    from slosh.sweeps.intervals import fraction, retrograde_interval

    def below(vs):
        return sum(1 for v in vs if v is not None and np.isfinite(v) and v < threshold)

    k = below(values)
    unknown = incomplete - below(incomplete_values)
    not_below = runs - k - unknown
    return (k, not_below, unknown), fraction(k, not_below), retrograde_interval(k, not_below, unknown)


def histogram_figure(
    values: Sequence[float],
    unit: str,
    *,
    runs: int,
    incomplete: int = 0,
    incomplete_values: Sequence[float | None] = (),
    bins: int = 30,
    threshold: float | None = None,
    title: str = "",
) -> Figure:
    """Histogram of closest approach over the retrograde runs (where it occurs), with its
    empirical CDF over all `runs` (a step line on a second axis: the fraction of all runs
    that came within d), and, given `threshold` (in `unit`), a vertical line there whose
    legend entry gives the fraction of runs below it with its Wilson 95 % interval
    (threshold_fraction).

    `incomplete`: how many of the `runs` ended early; the title says so (a run that ended
    early and did not come back may yet have come back, so "of N" is then a lower bound).
    `incomplete_values`: the closest approaches of the retrograde runs that ended early.
    """
    fig = _figure()
    ax = fig.add_subplot()
    data = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    handles = []
    if data.size:
        ax.hist(data, bins=min(bins, max(5, data.size)), color=RETRO, edgecolor="white", label="runs per bin")
        handles.append(
            ax.axvline(
                float(np.median(data)),
                color="black",
                ls="--",
                lw=1.2,
                label=f"median {np.median(data):.4g} {unit}",
            )
        )
    else:
        _empty(ax, f"no run came back (0 of {runs} retrograde): no closest approach")
    if threshold is not None:
        (k, not_below, unknown), frac, interval = threshold_fraction(
            values, incomplete_values, runs=runs, incomplete=incomplete, threshold=threshold
        )
        quoted = "no runs" if interval is None else f"[{interval.low:.3f}, {interval.high:.3f}]"
        share = "—" if frac is None else f"{frac:.3f}"
        known = f"{k} of {k + not_below}" + (f" known, {unknown} unknown" if unknown else "")
        label = f"below {threshold:g} {unit}: {share} of runs {quoted} ({known}; Wilson 95 %)"
        line = ax.axvline(
            threshold, color="#2ca02c", ls="-.", lw=1.6, label=label, gid="closest-approach-threshold"
        )
        handles.append(line)
        if not data.size:
            ax.set_xlim(0.0, 2.0 * threshold if threshold > 0 else 1.0)
    if data.size:
        # the empirical CDF over all runs: at d, the fraction of the runs that came within d
        xs = np.sort(data)
        ys = np.arange(1, xs.size + 1) / max(runs, 1)
        right = max(ax.get_xlim()[1], float(xs[-1]))
        cdf = ax.twinx()
        cdf.grid(False)
        (line,) = cdf.step(
            np.r_[xs[0], xs, right],
            np.r_[0.0, ys, ys[-1]],
            where="post",
            color="#333333",
            lw=1.4,
            label=f"empirical CDF: fraction of all {runs} runs within d",
            gid="closest-approach-cdf",
        )
        cdf.set_ylim(0.0, min(1.05, 1.1 * float(ys[-1])))
        cdf.set_ylabel(f"runs with closest approach ≤ d [fraction of {runs}]")
        cdf.yaxis.set_gid("closest-approach-cdf-axis")
        ax.set_xlim(right=right)
        handles.insert(0, line)
    if handles:  # under the axes, where it hides no bar and no step
        fig.legend(handles=handles, loc="outside lower center", ncols=2 if len(handles) < 3 else 1)
    ax.set_xlabel(f"closest approach after retrograde d [{unit}]")
    ax.set_ylabel("runs [count]")
    note = f"; {incomplete} incomplete (ended early)" if incomplete else ""
    ax.set_title(title or f"Closest approach ({data.size} of {runs} runs retrograde{note})")
    return fig


def closest_approach_histogram(values: Sequence[float], unit: str, *, fmt: str = "png", **options) -> bytes:
    """histogram_figure, encoded."""
    return _encode(histogram_figure(values, unit, **options), fmt)


# ----- the names the service exposes -------------------------------------------------------


def trace_figure(
    name: str,
    traces: Sequence[Trace],
    *,
    title: str = "",
    end: float | None = None,
    style: str = "lines",
    radius: float | None = None,
    keep_out: float | None = None,
    tank: int = 0,
) -> Figure:
    """One of TRACE_PLOTS over the given traces: `style` for the plots of BAND_PLOTS (a
    ValueError for bands of another), `radius` and `keep_out` for the Hill plot (others
    ignore them), `tank` for the plots of TANK_PLOTS (tank i's channel, `particle_s[i]`; the
    y label and the default title name the tank when it is not tank 0; a ValueError for a
    tank other than 0 on another plot)."""
    plot_channels(name, tank)  # an unknown plot, or a tank it does not draw: ValueError
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; known: {list(STYLES)}")
    if end is None:
        end = DEFAULT_END.get(name)
    if name == "hill":
        if style != "lines":
            raise ValueError(f"plot {name!r} draws lines only; bands: {list(BAND_PLOTS)}")
        return hill_figure(traces, title=title, end=end, radius=radius, keep_out=keep_out)
    spec = dict(CHANNEL_PLOTS[name])
    default = spec.pop("title").format(end=end or 0.0)
    if tank:
        spec["channel"] = tank_channel(spec["channel"], tank)
        spec["ylabel"] = f"tank {tank}: {spec['ylabel']}"
        default += f" (tank {tank})"
    return channel_figure(traces, **spec, title=title or default, end=end, style=style)


def render_traces(name: str, traces: Sequence[Trace], *, fmt: str = "png", **options) -> bytes:
    """trace_figure, encoded."""
    return _encode(trace_figure(name, traces, **options), fmt)


def _named(name: str):
    def plot(traces: Sequence[Trace], *, fmt: str = "png", **options) -> bytes:
        return render_traces(name, traces, fmt=fmt, **options)

    plot.__name__ = plot.__qualname__ = name
    plot.__doc__ = f"The {name} plot, encoded (render_traces)."
    return plot


TRACE_PLOTS = {name: _named(name) for name in TRACE_CHANNELS}
separation_distance = TRACE_PLOTS["separation_distance"]
separation_speed = TRACE_PLOTS["separation_speed"]
cos_theta = TRACE_PLOTS["cos_theta"]
particle_x = TRACE_PLOTS["particle_x"]
SWEEP_PLOTS = (*TRACE_PLOTS, "retrograde_heatmap", "closest_approach")
RUN_PLOTS = tuple(TRACE_PLOTS)
DESCRIPTIONS = {
    "separation_distance": "separation distance vs time, slosh runs over the nominal baselines",
    "separation_speed": "separation speed vs time (below zero: retrograde)",
    "cos_theta": "cos θ over the first 60 s (end= to change)",
    "particle_x": "particle x along the tank axis vs time (the slosh); tank= picks the tank (default 0)",
    "hill": "SM trajectory relative to the CM, Hill frame forward/left/up projections; radius= zooms"
    " on the CM, keep_out= draws the keep-out sphere",
    "retrograde_heatmap": "retrograde counts for two factors (x=, y=), counts, fractions and Wilson"
    " intervals printed in the cells",
    "closest_approach": "histogram of closest approach over the retrograde runs, with its empirical CDF"
    " over all runs; threshold= draws a line there and gives the fraction of runs below it",
}
