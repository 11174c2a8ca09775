"""What every figure shares: the Agg backend and house style, colours and sizes, the traced
run (`Trace`), encoding, units, legends and the time window."""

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
