"""Time histories packed as one compressed blob per run (no Python loop over samples).

Layout: b"SLH1", a 4-byte little-endian header length, a JSON header (sample count,
channel names, shapes and dtypes, units, events), then zlib of the raw little-endian
arrays, `t` first, concatenated in header order.

`decode` unpacks a whole blob; `decode_from` reads one in pieces from a file-like
handle (the store's incremental blob I/O) and keeps only `t` and the channels asked for,
so that a plot of one channel of a 54 MB history holds a few MB, not the blob and its
72 MB of raw arrays.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

MAGIC = b"SLH1"
READ_BYTES = 1 << 20  # compressed bytes read at a time by decode_from
INFLATE_BYTES = 4 << 20  # most raw bytes inflated at a time (zeros inflate ~1000-fold)


@dataclass
class StoredHistory:
    """A decoded history: sample times, named channels, units and events."""

    t: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)


def _jsonable(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def encode(
    t: np.ndarray, channels: dict[str, np.ndarray], units: dict[str, str], events: list[dict]
) -> bytes:
    """Pack one run's history into a compressed blob."""
    t = np.ascontiguousarray(t, dtype="<f8")
    arrays = [t]
    meta = []
    for name, values in channels.items():
        a = np.asarray(values)
        a = a.astype(a.dtype.newbyteorder("<")) if a.dtype.byteorder == ">" else a
        if a.dtype == object:
            a = a.astype("<f8")
        a = np.ascontiguousarray(a)
        arrays.append(a)
        meta.append({"name": name, "shape": list(a.shape), "dtype": a.dtype.str})
    header = json.dumps(
        {
            "n": int(t.shape[0]),
            "channels": meta,
            "units": _jsonable(dict(units)),
            "events": _jsonable(list(events)),
        }
    ).encode()
    payload = b"".join(a.tobytes() for a in arrays)
    return MAGIC + struct.pack("<I", len(header)) + header + zlib.compress(payload, 6)


def decode(blob: bytes) -> StoredHistory:
    """Unpack a blob written by `encode`."""
    if blob[:4] != MAGIC:
        raise ValueError("not a slosh history blob")
    (length,) = struct.unpack("<I", blob[4:8])
    header = json.loads(blob[8 : 8 + length])
    payload = zlib.decompress(blob[8 + length :])
    n = header["n"]
    t = np.frombuffer(payload, dtype="<f8", count=n)
    offset = t.nbytes
    channels = {}
    for meta in header["channels"]:
        dtype = np.dtype(meta["dtype"])
        count = int(np.prod(meta["shape"]))
        a = np.frombuffer(payload, dtype=dtype, count=count, offset=offset).reshape(meta["shape"])
        offset += a.nbytes
        channels[meta["name"]] = a
    return StoredHistory(t=t, channels=channels, units=header["units"], events=header["events"])


class Readable(Protocol):
    def read(self, size: int = -1, /) -> bytes: ...


def _exactly(source: Readable, size: int) -> bytes:
    data = source.read(size)
    if len(data) != size:
        raise ValueError("truncated slosh history blob")
    return data


def decode_from(source: Readable, channels: Iterable[str] | None = None) -> StoredHistory:
    """Unpack `t` and the named channels (all if None) of a blob read in pieces from `source`.

    The other channels are inflated and dropped as they stream past; reading stops after
    the last wanted one. The events are left out (an empty list): a reader of a few
    channels has no use for up to 200,000 of them.
    """
    if _exactly(source, 4) != MAGIC:
        raise ValueError("not a slosh history blob")
    (length,) = struct.unpack("<I", _exactly(source, 4))
    header = json.loads(_exactly(source, length))
    n = header["n"]
    wanted = None if channels is None else set(channels)
    spans = [("t", 0, np.dtype("<f8"), [n])]  # (name, offset in the payload, dtype, shape)
    offset = 8 * n
    for meta in header["channels"]:
        dtype = np.dtype(meta["dtype"])
        if wanted is None or meta["name"] in wanted:
            spans.append((meta["name"], offset, dtype, meta["shape"]))
        offset += dtype.itemsize * int(np.prod(meta["shape"]))
    sizes = [dtype.itemsize * int(np.prod(shape)) for _, _, dtype, shape in spans]
    buffers = [bytearray(size) for size in sizes]
    stop = max(start + size for (_, start, _, _), size in zip(spans, sizes, strict=True))
    inflate = zlib.decompressobj()
    position, pending = 0, b""
    while position < stop:
        if not pending:
            pending = source.read(READ_BYTES)
            if not pending:
                raise ValueError("truncated slosh history blob")
        raw = inflate.decompress(pending, INFLATE_BYTES)
        pending = inflate.unconsumed_tail
        for (_, start, _, _), size, buffer in zip(spans, sizes, buffers, strict=True):
            lo, hi = max(start, position), min(start + size, position + len(raw))
            if lo < hi:
                buffer[lo - start : hi - start] = raw[lo - position : hi - position]
        position += len(raw)
    arrays = {
        name: np.frombuffer(buffer, dtype=dtype).reshape(shape)
        for (name, _, dtype, shape), buffer in zip(spans, buffers, strict=True)
    }
    t = arrays.pop("t")
    units = {k: v for k, v in header["units"].items() if k == "t" or k in arrays}
    return StoredHistory(t=t, channels=arrays, units=units, events=[])
