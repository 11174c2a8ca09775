"""History modes: the request field, the channel copy, the interval rule and reduce_history."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from slosh.sweeps import SweepRequest
from slosh.sweeps.history import (
    HISTORY_CHANNELS,
    PARTICLE_CHANNELS,
    interval_error,
    mode_of,
    reduce_history,
    spec_of,
    stored_channels,
)


def test_channels_agree_with_the_engine():
    """The API's copy (it must not import the engine) has the engine's names, order and widths."""
    from slosh.engine import HISTORY_CHANNELS as ENGINE
    from slosh.engine._results import PARTICLE_CHANNELS as ENGINE_PARTICLE

    assert list(HISTORY_CHANNELS) == list(ENGINE)
    assert {name: columns for name, (_, columns) in ENGINE.items()} == HISTORY_CHANNELS
    assert PARTICLE_CHANNELS == ENGINE_PARTICLE


def _history(grid: float = 0.5, duration: float = 3.0, events: tuple[float, ...] = (0.7, 1.25)):
    """The engine's layout: grid samples from 0 to `duration`, plus one sample per event."""
    t = np.sort(np.concatenate([np.arange(round(duration / grid) + 1) * grid, events]))
    channels = {
        "separation_distance": 10.0 + t,
        "separation_speed": np.cos(t),
        "hill_r": np.stack([t, 2 * t, 3 * t], axis=1),
        "particle_s": np.stack([np.sin(t), 0 * t, 0 * t], axis=1),
    }
    units = {
        "t": "s",
        "separation_distance": "ft",
        "separation_speed": "ft/s",
        "hill_r": "ft",
        "particle_s": "ft",
    }
    return t, channels, units, [{"t": e, "kind": "contact"} for e in events]


def test_full_keeps_everything():
    t, channels, units, events = _history()
    out = reduce_history(t, channels, units, events, {})
    assert out[0] is t and out[1] is channels and out[2] is units and out[3] is events


def test_channels_keep_only_those_and_every_sample():
    t, channels, units, events = _history()
    t2, ch2, u2, ev2 = reduce_history(
        t, channels, units, events, {"channels": ["hill_r", "separation_speed"]}
    )
    assert list(ch2) == ["separation_speed", "hill_r"]  # the history's order
    assert u2 == {"t": "s", "separation_speed": "ft/s", "hill_r": "ft"}
    assert np.array_equal(t2, t) and np.array_equal(ch2["hill_r"], channels["hill_r"])  # event samples too
    assert ev2 == events


def test_interval_keeps_its_multiples_and_the_final_sample_not_the_event_samples():
    t, channels, units, events = _history(grid=0.5, duration=3.2, events=(0.7, 1.25))
    # grid 0, 0.5, ..., 3.0 and the final 3.2 (the engine ends on duration); events at 0.7, 1.25
    t = np.append(t, 3.2)
    channels = {k: np.concatenate([v, v[-1:]]) for k, v in channels.items()}
    t2, ch2, _, ev2 = reduce_history(t, channels, units, events, {"interval": 1.0})
    assert t2.tolist() == [0.0, 1.0, 2.0, 3.0, 3.2]
    assert ch2["separation_distance"].tolist() == [
        10.0,
        11.0,
        12.0,
        13.0,
        channels["separation_distance"][-1],
    ]
    assert ch2["hill_r"].shape == (5, 3)
    assert ev2 == events  # the event list is kept whole


def test_interval_on_a_float_grid():
    """k * 0.001 in floating point: the multiples of 0.1 are found, and only they."""
    t = np.arange(3001) * 0.001
    t2, ch2, _, _ = reduce_history(t, {"x": t.copy()}, {}, [], {"interval": 0.1, "channels": ["x"]})
    assert len(t2) == 31 and np.allclose(t2, np.arange(31) * 0.1, rtol=0, atol=1e-12)
    assert np.array_equal(ch2["x"], t2)


def test_channels_and_interval_together_on_a_nominal_run():
    """A nominal run has no particle channels: the spec keeps what it has of them."""
    t, channels, units, events = _history()
    del channels["particle_s"], units["particle_s"]
    t2, ch2, u2, _ = reduce_history(
        t, channels, units, events, {"channels": ["particle_s", "hill_r"], "interval": 1.5}
    )
    assert list(ch2) == ["hill_r"] and set(u2) == {"t", "hill_r"}
    assert t2.tolist() == [0.0, 1.5, 3.0]


def test_interval_rule():
    runs = [{"output": {"interval": 0.5}}, {"output": {"interval": 0.25}}]
    assert interval_error({"interval": 1.5}, runs) is None
    assert interval_error({"interval": 0.5}, runs) is None
    assert interval_error({}, runs) is None and interval_error(None, runs) is None
    why = interval_error({"interval": 0.75}, runs)
    assert "history.interval 0.75" in why and "run 0 has output.interval 0.5" in why
    assert "run 1" in interval_error(
        {"interval": 0.3}, [{"output": {"interval": 0.1}}, {"output": {"interval": 0.2}}]
    )
    assert interval_error({"interval": 0.25}, runs[:1]) is not None  # finer than the run's own grid
    assert interval_error({"interval": 0.3}, [{"output": {"interval": 0.1}}]) is None  # 3 x 0.1 in floats
    # an interval whose ratio to the run's grid overflows is on no grid (it was a 500)
    assert "history.interval 1e+308" in interval_error({"interval": 1e308}, [{"output": {"interval": 0.5}}])


def test_modes_and_specs():
    assert spec_of("full") == {} and spec_of("summary") is None and spec_of("none") is None
    assert (
        mode_of({}) == "full"
        and mode_of(None) == "summary"
        and mode_of({"interval": 2.0}) == {"interval": 2.0}
    )
    assert stored_channels(None, has_particle=True) == []
    assert stored_channels({}, has_particle=False) == [
        c for c in HISTORY_CHANNELS if c not in PARTICLE_CHANNELS
    ]
    assert stored_channels({"channels": ["contact", "omega"]}, has_particle=True) == ["omega", "contact"]


def _request(history) -> SweepRequest:
    return SweepRequest(preset="apollo-sm-jettison", history=history)


def test_request_history_field():
    assert _request("none").history == "summary"  # the old name
    assert _request("summary").history == "summary" and _request("full").history == "full"
    assert _request({}).history == "full"
    spec = _request({"channels": ["hill_r", "hill_r", "separation_speed"], "interval": 2}).history
    assert spec.channels == ["hill_r", "separation_speed"] and spec.interval == 2.0
    assert spec_of(spec) == {"channels": ["hill_r", "separation_speed"], "interval": 2.0}
    assert spec_of(_request({"interval": 5}).history) == {"interval": 5.0}


@pytest.mark.parametrize(
    ("history", "loc"),
    [
        ("partial", ("history",)),
        (3, ("history",)),
        ({"channels": ["hill_r", "sloshiness"]}, ("history", "channels", 1)),
        ({"channels": []}, ("history", "channels")),
        ({"interval": 0}, ("history", "interval")),
        ({"interval": float("inf")}, ("history", "interval")),
        ({"interval": "often"}, ("history", "interval")),
        ({"every": 2}, ("history", "every")),
    ],
)
def test_request_history_errors_name_the_field(history, loc):
    with pytest.raises(ValidationError) as info:
        _request(history)
    assert [e["loc"] for e in info.value.errors()] == [loc]
