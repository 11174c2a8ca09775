"""How many bytes a sweep will store, estimated at POST before anything is written.

Why an estimate and not a measurement: a sweep is refused or accepted whole before any of
its runs is computed, so the size must follow from the scenarios and the history spec.

Per run: the resolved scenario's JSON (stored in the run's row), a fixed allowance for
the run's row, its result row and summary (measured on the Apollo study: 2.76 kB beyond
the scenario), the summary's `provenance` (its JSON as this process would write it: the
versions and CPU model of the machine that computes it differ by a few bytes at most),
and, unless the history mode is "summary", the history's samples x the values stored per
sample (`t` plus every column of the kept channels) x 8 bytes:

- samples: duration / interval + 2 (the grid from t = 0 and the run's final sample),
  with the spec's interval if it has one, else the run's `output.interval`;
- plus, without a spec interval, `EVENT_SAMPLES` samples for the states the engine
  records at event instants (an allowance: the 1,260 Apollo runs have 6.5 events per
  run on average, 23 at the 99th percentile and 651 at most; the engine's event limit
  allows far more);
- plus, in every mode that stores a history, `EVENT_JSON_BYTES` for each of those
  `EVENT_SAMPLES` events' entries in the blob's event list (kept whole in every mode).

The history is counted uncompressed. zlib never grows float64 data by more than a few
bytes per block, so for the samples this is an upper bound; on Apollo histories the
stored blob is 0.76 (0.001 s grid) to 0.86 (1 s grid) of it. With a spec interval the
sample count is a bound too (event samples are not stored); without one, a run with
more events than the allowance stores more than estimated.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable

from slosh.provenance import run_provenance

from .history import HISTORY_CHANNELS, PARTICLE_CHANNELS, stored_channels

RUN_ROW_BYTES = 3 * 1024  # run row + result row + summary JSON + index entries (2.76 kB measured)
HISTORY_ROW_BYTES = 4 * 1024  # the blob's row, its header and its last, partly filled page
EVENT_SAMPLES = 50
EVENT_JSON_BYTES = 160  # a contact event with its impulse, speed and energy loss
VALUE_BYTES = 8


def history_values(spec: dict | None, *, has_particle: bool, tanks: int = 1) -> int:
    """Values per stored sample: `t` plus every column of the stored channels (0: no history);
    a particle channel is stored once per tank (`particle_s`, `particle_s[1]`, ...)."""
    channels = stored_channels(spec, has_particle=has_particle)
    per_tank = max(tanks, 1)
    widths = (HISTORY_CHANNELS[c] * (per_tank if c in PARTICLE_CHANNELS else 1) for c in channels)
    return 1 + sum(widths) if channels else 0


def history_samples(scenario: dict, spec: dict | None) -> int:
    """Upper bound of the grid samples a run stores, plus the event allowance without an interval."""
    interval = (spec or {}).get("interval")
    grid = float(interval if interval is not None else scenario["output"]["interval"])
    samples = math.floor(float(scenario["duration"]) / grid + 1e-9) + 2
    return samples if interval is not None else samples + EVENT_SAMPLES * _event_tanks(scenario)


def _event_tanks(scenario: dict) -> int:
    """The event allowance's multiple: each tank has its own events (at least one allowance)."""
    return max(len(scenario.get("tanks") or []), 1)


def provenance_bytes() -> int:
    """The bytes of one summary's `provenance` (slosh.provenance.run_provenance)."""
    return len(json.dumps(run_provenance("reference", 1e-10, 0.1)))


def run_bytes(scenario: dict, spec: dict | None) -> int:
    """Estimated bytes one run stores: its rows, its summary and its history under `spec`."""
    total = len(json.dumps(scenario)) + RUN_ROW_BYTES + provenance_bytes()
    tanks = len(scenario.get("tanks") or [])
    values = history_values(spec, has_particle=tanks > 0, tanks=tanks)
    if values:
        total += HISTORY_ROW_BYTES + history_samples(scenario, spec) * values * VALUE_BYTES
        total += EVENT_SAMPLES * _event_tanks(scenario) * EVENT_JSON_BYTES  # kept in every mode
    return total


def sweep_bytes(scenarios: Iterable[dict], spec: dict | None) -> int:
    """Estimated bytes of a whole sweep (every grid and nominal run)."""
    return sum(run_bytes(s, spec) for s in scenarios)


def human(n: float) -> str:
    """Bytes in decimal units, e.g. '1.44 TB'."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000
    return f"{n} B"
