"""The storage estimate at POST: what fits under the default limit, and that it bounds a real blob."""

from __future__ import annotations

import copy
import functools
import json

import numpy as np

from slosh.presets import get_preset
from slosh.settings import Settings
from slosh.store.blobs import encode
from slosh.sweeps import storage
from slosh.sweeps.grid import expand
from slosh.sweeps.history import HISTORY_CHANNELS, reduce_history
from slosh.sweeps.models import Grid

LIMIT = Settings.model_fields["max_sweep_bytes"].default
SPEC = {"channels": ["separation_distance", "separation_speed", "hill_r"], "interval": 1.0}


@functools.cache
def _apollo() -> list[dict]:
    preset = get_preset("apollo-sm-jettison")
    expansion = expand(
        preset["scenario"], Grid.model_validate(preset["grid"]), include_nominal=True, max_runs=2000
    )
    return [r.scenario for r in expansion.runs + expansion.nominal]


def _base(interval: float) -> dict:
    scenario = copy.deepcopy(_apollo()[0])
    scenario["output"]["interval"] = interval
    return scenario


def test_the_apollo_preset_fits_under_the_default_limit():
    runs = _apollo()
    assert len(runs) == 1266
    full = storage.sweep_bytes(runs, {})
    assert 80e6 < full < 200e6 < LIMIT  # ~72 kB of samples per run at 1 s, 600 s
    assert storage.sweep_bytes(runs, None) < full / 10  # summaries only


def test_20000_runs_fit_at_one_second_but_not_at_one_millisecond():
    assert storage.sweep_bytes([_base(1.0)] * 20_000, {}) < LIMIT
    at_1ms = storage.sweep_bytes([_base(0.001)] * 20_000, {})
    assert at_1ms > 1e12 > LIMIT  # 600,002 samples x 15 values x 8 bytes per run
    # the same sweep with three channels at 1 s fits again
    assert storage.sweep_bytes([_base(0.001)] * 20_000, SPEC) < LIMIT


def test_values_per_sample_follow_the_channels_and_the_particle():
    assert storage.history_values({}, has_particle=True) == 1 + sum(HISTORY_CHANNELS.values()) == 15
    assert storage.history_values({}, has_particle=False) == 11  # no particle_s, no contact
    assert storage.history_values(SPEC, has_particle=True) == 6
    assert storage.history_values(None, has_particle=True) == 0
    nominal = _base(1.0)
    nominal["tanks"] = []  # a nominal run: its rows, 602 + 50 samples of 11 values, 50 events
    rows = (
        len(json.dumps(nominal))
        + storage.RUN_ROW_BYTES
        + storage.provenance_bytes()
        + storage.HISTORY_ROW_BYTES
    )
    assert storage.run_bytes(nominal, {}) == rows + (602 + 50) * 11 * 8 + 50 * storage.EVENT_JSON_BYTES


def test_samples_follow_the_interval():
    scenario = _base(0.5)
    scenario["duration"] = 10.0
    assert storage.history_samples(scenario, {}) == 22 + storage.EVENT_SAMPLES
    assert storage.history_samples(scenario, {"interval": 2.0}) == 7  # no event samples stored


def test_the_estimate_bounds_an_encoded_history():
    """Incompressible samples on the run's grid plus as many events as the allowance: the
    encoded blob is smaller than the history part of the estimate, in every mode."""
    scenario = _base(0.01)
    scenario["duration"] = 60.0
    rng = np.random.default_rng(1)
    instants = rng.uniform(0, 60, storage.EVENT_SAMPLES)
    t = np.sort(np.concatenate([np.arange(6001) * 0.01, instants]))
    channels = {
        name: rng.standard_normal((len(t), width)) if width > 1 else rng.standard_normal(len(t))
        for name, width in HISTORY_CHANNELS.items()
    }
    units = {name: "ft" for name in channels}
    event = {"kind": "contact", "impulse": 20.61932068118581, "normal_speed": 0.648414112816551}
    events = [{"t": float(x), **event, "energy_loss": float(x) / 7, "bounce": False} for x in instants]
    rows = len(json.dumps(scenario)) + storage.RUN_ROW_BYTES + storage.provenance_bytes()
    for spec in ({}, {"interval": 0.01}, {"interval": 0.5}, SPEC, {"channels": ["omega"]}):
        blob = encode(*reduce_history(t, channels, units, events, spec))
        assert len(blob) < storage.run_bytes(scenario, spec) - rows
