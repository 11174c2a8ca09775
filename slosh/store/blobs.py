"""Time histories packed as one compressed blob per run (no Python loop over samples).

Layout: b"SLH1", a 4-byte little-endian header length, a JSON header (sample count,
channel names, shapes and dtypes, units, events), then zlib of the raw little-endian
arrays, `t` first, concatenated in header order.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"SLH1"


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
