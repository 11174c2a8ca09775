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


def _slh1(t, channels, units, events) -> bytes:
    """A blob as the SLH1 layout wrote it (before byte shuffling): stores hold such blobs."""
    import json
    import struct
    import zlib

    arrays = [np.ascontiguousarray(t, dtype="<f8"), *(np.ascontiguousarray(a) for a in channels.values())]
    meta = [
        {"name": k, "shape": list(a.shape), "dtype": a.dtype.str}
        for k, a in zip(channels, arrays[1:], strict=True)
    ]
    header = json.dumps({"n": len(t), "channels": meta, "units": units, "events": events}).encode()
    payload = zlib.compress(b"".join(a.tobytes() for a in arrays), 6)
    return b"SLH1" + struct.pack("<I", len(header)) + header + payload


def _mixed(n: int = 1001):
    t, channels, units, events = _history(n)
    channels["event_count"] = np.arange(n, dtype="<i8")  # integers and flags travel too
    channels["on_wall"] = np.arange(n) % 3 == 0
    channels["tank_rho"] = np.random.default_rng(5).standard_normal((n, 2, 3)).astype("<f4")
    return t, channels, {**units, "event_count": "", "on_wall": "", "tank_rho": "ft"}, events


@pytest.mark.parametrize("writer", [encode, _slh1])
def test_both_layouts_decode_bit_for_bit(writer):
    t, channels, units, events = _mixed()
    blob = writer(t, channels, units, events)
    for h in (decode(blob), decode_from(io.BytesIO(blob))):
        assert h.t.tobytes() == t.tobytes()
        for name, values in channels.items():
            assert h.channels[name].dtype == values.dtype and h.channels[name].shape == values.shape
            assert h.channels[name].tobytes() == values.tobytes(), name
    assert decode(blob).events == events


def test_the_written_layout_is_shuffled_and_no_larger_than_zlib_at_level_6():
    """Shuffled float histories pack at least as small as the unshuffled level-6 layout did,
    with zlib's cheapest strategy (the worker's CPU per run: bench/worker_cost.py)."""
    n = 2000
    t = np.arange(n) * 1.0
    smooth = {f"c{i}": np.sin(t / (50.0 + i)) * 10.0**i for i in range(6)}
    blob = encode(t, smooth, {}, [])
    assert blob[:4] == b"SLH2"
    assert len(blob) <= len(_slh1(t, smooth, {}, []))
