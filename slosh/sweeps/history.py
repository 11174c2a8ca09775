"""What a sweep stores of each run's time history: "full", "summary" or a channel/interval spec.

Why this is here and not in the engine or the store:
- The API validates a spec at POST and estimates what it will store, but the API process
  must not import slosh.engine (it loads numba). So the engine's channel names and widths
  are copied here (`HISTORY_CHANNELS`); tests/sweeps checks that the copy agrees with
  slosh.engine.HISTORY_CHANNELS.
- The worker applies a spec to the engine's history before it encodes the blob
  (`reduce_history`), so the reduction is a pure function of arrays, testable without a run.

A spec is a dict: `{}` keeps everything (mode "full"); `{"channels": [...]}` keeps only
those channels (and `t`); `{"interval": s}` keeps only the samples on whole multiples of
`s` (t = 0, s, 2s, ...) plus the run's final sample. The engine's histories also hold one
sample at each event instant (contact, release, separation: the state just after it);
those lie off the grid and are dropped by an interval spec (the `events` list, which says
when each event happened and what it was, is kept whole). Without an interval every
sample is kept, event samples included. `None` (mode "summary") stores no history at all.
"""

from __future__ import annotations

import math

import numpy as np

# The engine's history channels and their number of columns (slosh.engine._results
# HISTORY_CHANNELS, without the quantity kinds), in the engine's order.
HISTORY_CHANNELS: dict[str, int] = {
    "separation_distance": 1,
    "separation_speed": 1,
    "cos_theta": 1,
    "hill_r": 3,
    "omega": 3,
    "particle_s": 3,
    "contact": 1,
    "energy": 1,
}
# Channels a run has only when its scenario has a tank with a particle (nominal runs have none).
PARTICLE_CHANNELS = ("particle_s", "contact")
CHANNEL_NAMES = tuple(HISTORY_CHANNELS)
# Two times closer than this (relative to the larger of the interval and the time) are the
# same instant: the engine's grid is k * output.interval in floating point.
ON_GRID_RTOL = 1e-9


def spec_of(history: object) -> dict | None:
    """The spec of a request's `history` value: None for "summary" (or "none"), {} for "full".

    Accepts the validated request value (a string or an object with `channels` and
    `interval` attributes) or a stored spec dict; the keys not given stay out.
    """
    if history in ("summary", "none"):
        return None
    if history == "full" or history is None:
        return {}
    if isinstance(history, dict):
        return {k: v for k, v in history.items() if k in ("channels", "interval") and v is not None}
    spec = {}
    for key in ("channels", "interval"):
        value = getattr(history, key, None)
        if value is not None:
            spec[key] = list(value) if key == "channels" else float(value)
    return spec


def mode_of(spec: dict | None) -> str | dict:
    """What the sweep resource shows: "summary", "full" or the spec object."""
    if spec is None:
        return "summary"
    return spec if spec else "full"


def whole_multiple(interval: float, base: float) -> bool:
    """Is `interval` k * `base` for a whole k >= 1 (to ON_GRID_RTOL)?"""
    ratio = interval / base
    if not math.isfinite(ratio):  # an interval so large the ratio overflows: on no grid
        return False
    k = round(ratio)
    return k >= 1 and abs(ratio - k) <= ON_GRID_RTOL * ratio


def interval_error(spec: dict | None, scenarios, start: int = 0) -> str | None:
    """Why `spec`'s interval does not suit every run's `output.interval`, or None.

    `scenarios` are the runs' resolved scenario documents (defaults filled in). The stored
    grid must be a subset of each run's own output grid, so the interval must be a whole
    multiple of every run's `output.interval`. The runs are numbered from `start`.
    """
    interval = (spec or {}).get("interval")
    if interval is None:
        return None
    for index, scenario in enumerate(scenarios, start):
        base = float(scenario["output"]["interval"])
        if not whole_multiple(interval, base):
            return (
                f"history.interval {interval:g} must be a whole multiple of every run's output.interval;"
                f" run {index} has output.interval {base:g}"
            )
    return None


def stored_channels(spec: dict | None, *, has_particle: bool) -> list[str]:
    """The channels a run stores under `spec` (none under "summary")."""
    if spec is None:
        return []
    present = [c for c in CHANNEL_NAMES if has_particle or c not in PARTICLE_CHANNELS]
    wanted = spec.get("channels")
    return present if wanted is None else [c for c in present if c in wanted]


def on_grid(t: np.ndarray, interval: float, *, keep_last: bool = True) -> np.ndarray:
    """Mask of the samples at whole multiples of `interval`, one per multiple, plus (with
    `keep_last`) the last sample wherever it lies.

    `t` is in time order. An event at a grid time (a separation when the thrust ends at
    2.0 s) leaves two samples there, the state the run reached and the state after the
    event's jump (its contact flag changed); the first is the grid's, so that every run's
    grid holds each time once and the runs stack (the event's sample stays in the run's
    own history, beside its event).
    """
    t = np.asarray(t, dtype=float)
    points = np.rint(t / interval)
    keep = np.abs(t - points * interval) <= ON_GRID_RTOL * np.maximum(interval, np.abs(t))
    kept = np.flatnonzero(keep)
    repeated = kept[1:][points[kept[1:]] == points[kept[:-1]]]  # a multiple already kept
    keep[repeated] = False
    last_on_grid = kept.size > 0 and kept[-1] == keep.size - 1  # kept already, or a repeat
    if keep.size and keep_last and not last_on_grid:
        keep[-1] = True
    return keep


def reduce_history(
    t: np.ndarray, channels: dict[str, np.ndarray], units: dict[str, str], events: list[dict], spec: dict
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, str], list[dict]]:
    """Apply a spec to one run's history before it is encoded: (t, channels, units, events).

    `{}` returns the inputs unchanged. `channels` keeps the named channels present in this
    run (in the history's order; a nominal run has no particle channels); `units` keeps
    `t` and the kept channels (tank i's `particle_s[i]` and `contact[i]` with `particle_s` and
    `contact`); `interval` keeps the samples on its multiples and the final
    sample. Events are returned whole.
    """
    wanted = spec.get("channels")
    if wanted is not None:  # a particle channel named keeps every tank's (particle_s[1] ...)
        channels = {name: values for name, values in channels.items() if name.split("[")[0] in wanted}
        units = {name: unit for name, unit in units.items() if name == "t" or name in channels}
    interval = spec.get("interval")
    if interval is not None:
        keep = on_grid(t, float(interval))
        t = np.asarray(t)[keep]
        channels = {name: np.asarray(values)[keep] for name, values in channels.items()}
    return t, channels, units, events
