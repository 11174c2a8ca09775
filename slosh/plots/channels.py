"""Channels against time: one line per run, or the median and a percentile band per group
(`style=bands`); which channels each plot draws."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from ._common import (
    BAND_PERCENTILES,
    PROGRADE,
    RETRO,
    STYLES,
    Trace,
    _empty,
    _encode,
    _figure,
    _incomplete_handle,
    _legend,
    _mark_stop,
    _nominal_handle,
    _series,
    _sort_key,
    _stopped_inside,
    _style,
    _t_unit,
    _unit,
)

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
