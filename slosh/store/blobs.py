"""Time histories packed as one compressed blob per run (no Python loop over samples).

Layout: b"SLH2", a 4-byte little-endian header length, a JSON header (sample count,
channel names, shapes and dtypes, units, events), then zlib (run-length strategy) of the
little-endian arrays, `t` first, concatenated in header order, each byte-shuffled: its
values' first bytes, then their second bytes, and so on. Shuffled, the slowly varying
sign-and-exponent bytes of a float channel sit together, so that zlib's cheapest
strategy packs the Apollo base case's history to 58.4 kB in 0.28 ms, where plain zlib at
level 6 (the SLH1 layout, still read) took 1.33 ms for 60.9 kB (bench/worker_cost.py).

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
from typing import Protocol

import numpy as np

from slosh.stored_history import StoredHistory

MAGIC = b"SLH2"  # written; SLH1 (the same without shuffling, zlib level 6) is still read
MAGIC_UNSHUFFLED = b"SLH1"
MAGICS = (MAGIC, MAGIC_UNSHUFFLED)
READ_BYTES = 1 << 20  # compressed bytes read at a time by decode_from
INFLATE_BYTES = 4 << 20  # most raw bytes inflated at a time (zeros inflate ~1000-fold)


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
    packer = zlib.compressobj(1, zlib.DEFLATED, zlib.MAX_WBITS, 9, zlib.Z_RLE)
    payload = packer.compress(b"".join(_shuffled(a) for a in arrays)) + packer.flush()
    return MAGIC + struct.pack("<I", len(header)) + header + payload


def _shuffled(a: np.ndarray) -> bytes:
    """The array's bytes, byte-shuffled: every value's byte 0, then every value's byte 1, ..."""
    return np.frombuffer(a.tobytes(), dtype=np.uint8).reshape(-1, a.dtype.itemsize).T.tobytes()


def _unshuffled(raw: bytes | bytearray, dtype: np.dtype, shape: list[int], shuffled: bool) -> np.ndarray:
    """The array whose bytes `raw` holds, shuffled by `_shuffled` or (SLH1) not."""
    if not shuffled:
        return np.frombuffer(raw, dtype=dtype).reshape(shape)
    planes = np.frombuffer(raw, dtype=np.uint8).reshape(dtype.itemsize, -1)
    return planes.T.copy().view(dtype).reshape(shape)


def decode(blob: bytes) -> StoredHistory:
    """Unpack a blob written by `encode`."""
    if blob[:4] not in MAGICS:
        raise ValueError("not a slosh history blob")
    shuffled = blob[:4] == MAGIC
    (length,) = struct.unpack("<I", blob[4:8])
    header = json.loads(blob[8 : 8 + length])
    payload = memoryview(zlib.decompress(blob[8 + length :]))
    n = header["n"]
    t = _unshuffled(payload[: 8 * n], np.dtype("<f8"), [n], shuffled)
    offset = t.nbytes
    channels = {}
    for meta in header["channels"]:
        dtype = np.dtype(meta["dtype"])
        size = dtype.itemsize * int(np.prod(meta["shape"]))
        channels[meta["name"]] = _unshuffled(payload[offset : offset + size], dtype, meta["shape"], shuffled)
        offset += size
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
    magic = _exactly(source, 4)
    if magic not in MAGICS:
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
        name: _unshuffled(buffer, dtype, shape, magic == MAGIC)
        for (name, _, dtype, shape), buffer in zip(spans, buffers, strict=True)
    }
    t = arrays.pop("t")
    units = {k: v for k, v in header["units"].items() if k == "t" or k in arrays}
    return StoredHistory(t=t, channels=arrays, units=units, events=[])
