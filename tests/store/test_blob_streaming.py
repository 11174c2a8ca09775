"""Reading part of a history blob in pieces (decode_from over Store.open_history)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from slosh.store import NewRun, Store, blobs
from slosh.store.blobs import decode, decode_from, encode


def _history(n: int = 50_000):
    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.01
    channels = {
        "separation_distance": rng.standard_normal(n),
        "hill_r": rng.standard_normal((n, 3)),
        "contact": np.zeros(n),  # inflates about a thousandfold
        "energy": rng.standard_normal(n),
    }
    units = {"t": "s", "separation_distance": "ft", "hill_r": "ft", "contact": "", "energy": "J"}
    return t, channels, units, [{"t": 1.0, "kind": "contact"}]


@pytest.mark.parametrize("small", [False, True])
def test_decode_from_keeps_t_and_the_channels_asked_for(monkeypatch, small):
    if small:  # many pieces: every copy straddles piece boundaries
        monkeypatch.setattr(blobs, "READ_BYTES", 997)
        monkeypatch.setattr(blobs, "INFLATE_BYTES", 4093)
    t, channels, units, events = _history()
    blob = encode(t, channels, units, events)
    for wanted in (["hill_r"], ["energy", "separation_distance"], ["contact"], []):
        h = decode_from(io.BytesIO(blob), wanted)
        assert np.array_equal(h.t, t)
        assert list(h.channels) == [c for c in channels if c in wanted]
        for name in wanted:
            assert np.array_equal(h.channels[name], channels[name])
        assert set(h.units) == {"t", *wanted} and h.events == []
    whole = decode_from(io.BytesIO(blob))
    assert all(np.array_equal(whole.channels[c], decode(blob).channels[c]) for c in channels)


def test_decode_from_stops_after_the_last_channel_it_needs(monkeypatch):
    monkeypatch.setattr(blobs, "READ_BYTES", 65_536)
    t, channels, units, events = _history()
    source = io.BytesIO(encode(t, channels, units, events))
    decode_from(source, ["separation_distance"])  # the first channel, right after t
    assert source.tell() < len(source.getvalue()) / 2


def test_truncated_or_foreign_blobs_are_errors():
    blob = encode(*_history(1000))
    with pytest.raises(ValueError, match="truncated"):
        decode_from(io.BytesIO(blob[: len(blob) // 2]), ["energy"])
    with pytest.raises(ValueError, match="not a slosh history blob"):
        decode_from(io.BytesIO(b"PNG!" + blob[4:]))


def test_open_history_streams_a_stored_blob(tmp_path):
    store = Store(str(tmp_path / "s.db"))
    store.create_sweep(
        sweep_id="s",
        name=None,
        request={},
        factors=[],
        store_history=True,
        engine="fast",
        runs=[NewRun(i, False, {}, [], {}) for i in range(2)],
    )
    claims = store.claim("W", batch=2, lease_seconds=30, max_attempts=3)
    t, channels, units, events = _history()
    assert store.complete(claims[0], "W", {"retrograde": False}, encode(t, channels, units, events))
    assert store.complete(claims[1], "W", {"retrograde": False}, None)
    with store.open_history("s-0") as handle:
        h = decode_from(handle, ["hill_r"])
    assert np.array_equal(h.channels["hill_r"], channels["hill_r"])
    with store.open_history("s-1") as handle:  # no history stored
        assert handle is None
    with store.open_history("nope") as handle:
        assert handle is None
