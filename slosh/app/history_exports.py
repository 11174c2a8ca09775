"""A sweep's time histories in one file: NetCDF (dims run x time) or long-format Parquet.

Histories are stored on each run's uniform output grid, plus one sample at each event
instant; only the grid's samples are exported, so this is a stack, not a resample: every
run's grid must be the start of one common grid (runs that ended earlier are padded
with NaN). A run's events and their samples are in its own history (`/v1/runs/{id}/history`).
Vector channels get a `component` dimension (1..3) in
NetCDF and `name_1..3` columns in Parquet. Channel units are attributes (NetCDF) or
field metadata (Parquet). Coordinates along `run` (NetCDF): `run_id`, `index`, `nominal`,
every grid factor and every drawn value, named as the columns of the runs table
(exports.py); the long Parquet table has `run_id` and `index` to join that table on.
The size is estimated first and refused above `SLOSH_MAX_EXPORT_VALUES`
(a 413 giving the estimate).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from slosh.store import Store
from slosh.store.blobs import StoredHistory, decode
from slosh.sweeps.history import on_grid

from .exports import BASE, Drain, input_columns, pages, summary_columns, summary_units
from .problems import ApiError

NETCDF_MEDIA_TYPE = "application/x-netcdf"


@dataclass
class Window:
    channels: list[str] | None
    start: float | None
    end: float | None
    every: int


def _select(h: StoredHistory, window: Window, interval: float) -> StoredHistory:
    """The run's samples on its uniform grid (its events' samples and an off-grid last one
    left out), in the window, with the wanted channels it has (a nominal has no particle)."""
    keep = on_grid(h.t, interval, keep_last=False)  # an off-grid last sample would not stack
    h = StoredHistory(
        t=h.t[keep], channels={c: a[keep] for c, a in h.channels.items()}, units=h.units, events=[]
    )
    wanted = [c for c in (window.channels or list(h.channels)) if c in h.channels]
    lo = 0 if window.start is None else int(np.searchsorted(h.t, window.start, side="left"))
    hi = len(h.t) if window.end is None else int(np.searchsorted(h.t, window.end, side="right"))
    take = slice(lo, max(lo, hi), window.every)
    return StoredHistory(
        t=h.t[take], channels={c: h.channels[c][take] for c in wanted}, units=h.units, events=[]
    )


def _runs_with_history(store: Store, row: dict, filters: dict) -> list[dict]:
    return [r for page in pages(store, row, filters) for r in page if r["status"] == "succeeded"]


def _load(
    store: Store, row: dict, runs: list[dict], window: Window, limit: int
) -> list[tuple[dict, StoredHistory]]:
    """The runs' histories on their grids (the sweep's history interval, if it stores one,
    else each run's output interval), one decoded at a time; a 413 as soon as they hold
    more than `limit` values, so that no more than that is ever in memory; a 422 when the
    window holds no sample of any run."""
    stored = (row.get("history") or {}).get("interval")
    intervals = {} if stored else store.output_intervals(row["seq"])
    out, values = [], 0
    for run in runs:
        blob = store.get_history_blob(run["id"])
        if blob is None:
            continue
        h = _select(decode(blob), window, stored or intervals[run["id"]])
        values += _values(h)
        check_size(values, limit)
        out.append((run, h))
    if out and all(len(h.t) == 0 for _, h in out):
        msg = "no run has a sample in this window (start=, end=)"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", "start"], "msg": msg}])
    return out


def _values(h: StoredHistory) -> int:
    return len(h.t) * (1 + sum(int(np.prod(a.shape[1:])) for a in h.channels.values()))


def _channels(histories: list[tuple[dict, StoredHistory]], window: Window) -> dict[str, tuple]:
    """Every channel wanted, with its trailing shape and unit, in first-seen order; a run
    without one has NaN there. A wanted channel no run has is a 422."""
    out: dict[str, tuple] = {}
    for _, h in histories:
        for name, a in h.channels.items():
            out.setdefault(name, (a.shape[1:], h.units.get(name, "")))
    missing = [c for c in window.channels or [] if c not in out]
    if missing and histories:
        msg = f"no run of this sweep has channel(s) {missing}; its channels: {list(out)}"
        raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query", "channels"], "msg": msg}])
    return out


def _common_time(histories: list[tuple[dict, StoredHistory]]) -> np.ndarray:
    longest = max((h.t for _, h in histories), key=len)
    for run, h in histories:
        if not np.array_equal(h.t, longest[: len(h.t)]):
            msg = (
                f"run {run['id']} is not on the other runs' output grid; export fewer runs, or one at a time"
            )
            raise ApiError(422, msg, slug="validation", errors=[{"loc": ["query"], "msg": msg}])
    return longest


def check_size(values: int, limit: int) -> None:
    if values > limit:
        raise ApiError(
            413,
            f"this export would hold about {values} values; the limit is {limit} (SLOSH_MAX_EXPORT_VALUES):"
            " narrow it with channels=, start=, end=, every= or the run filters",
            slug="too-large",
        )


def netcdf(store: Store, row: dict, filters: dict, window: Window, limit: int) -> bytes:
    """The histories as one NetCDF-3 file (xarray, SciPy's writer), dims run x time."""
    import xarray as xr

    histories = _load(store, row, _runs_with_history(store, row, filters), window, limit)
    if not histories:
        return xr.Dataset(attrs={"sweep_id": row["id"], "runs": 0}).to_netcdf(engine="scipy")
    t = _common_time(histories)
    data = {}
    for name, (shape, unit) in _channels(histories, window).items():
        stacked = np.full((len(histories), len(t), *shape), np.nan)
        for i, (_, h) in enumerate(histories):
            if name in h.channels:
                stacked[i, : len(h.t)] = h.channels[name]
        dims = ("run", "time", *(f"component_{k}" if k else "component" for k in range(len(shape))))
        data[name] = xr.Variable(dims, stacked, attrs={"units": unit})
    runs = [r for r, _ in histories]
    coords = {
        "run": [r["id"] for r in runs],
        "time": xr.Variable("time", t, attrs={"units": histories[0][1].units.get("t", "s")}),
        "index": ("run", [r["index"] for r in runs]),
        "nominal": ("run", np.array([r["nominal"] for r in runs], dtype=np.int8)),
    }
    # Every input along `run`: a nominal run lacks the factors its baseline spans and every
    # drawn value, written as NaN (a number) or "" (text).
    table = {c.name for c in (*BASE, *summary_columns(summary_units(store, row)))}  # named as there
    for column in input_columns(row, {"run", "time", *data, *table}):
        values = [column.value(r) for r in runs]
        attrs = {"units": column.unit} if column.unit else {}
        if column.kind in ("int", "float") or all(v is None for v in values):
            array = np.array([np.nan if v is None else v for v in values], dtype=float)
        else:
            text = ["" if v is None else v if isinstance(v, str) else json.dumps(v) for v in values]
            array = np.array(text)
        coords[column.name] = xr.Variable("run", array, attrs=attrs)
    return xr.Dataset(data, coords=coords, attrs={"sweep_id": row["id"]}).to_netcdf(engine="scipy")


def parquet(store: Store, row: dict, filters: dict, window: Window, limit: int) -> Iterator[bytes]:
    """The histories in long format, one row per (run, time), one row group per run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    runs = _runs_with_history(store, row, filters)
    histories = _load(store, row, runs, window, limit)
    columns: list[tuple[str, str, int | None]] = []  # (column, channel, component)
    channels = _channels(histories, window)
    for name, (shape, _unit) in channels.items():
        width = int(np.prod(shape))
        columns += [(name, name, None)] if not shape else [(f"{name}_{k + 1}", name, k) for k in range(width)]
    units = {name: unit for name, (_shape, unit) in channels.items()}
    units["t"] = histories[0][1].units.get("t", "s") if histories else "s"
    fields = [pa.field("run_id", pa.string()), pa.field("index", pa.int64()), pa.field("nominal", pa.bool_())]
    fields.append(pa.field("t", pa.float64(), metadata={"unit": units.get("t", "s")}))
    fields += [
        pa.field(col, pa.float64(), metadata={"unit": units[ch]} if units.get(ch) else None)
        for col, ch, _ in columns
    ]
    schema = pa.schema(fields)

    def chunks() -> Iterator[bytes]:
        sink = Drain()
        with pq.ParquetWriter(sink, schema) as writer:
            for run, h in histories:
                n = len(h.t)
                if n == 0:  # nothing of this run in the window
                    continue
                table = {
                    "run_id": [run["id"]] * n,
                    "index": [run["index"]] * n,
                    "nominal": [run["nominal"]] * n,
                }
                table["t"] = h.t.astype(float)
                for col, ch, k in columns:
                    if ch not in h.channels:  # a nominal run has no particle
                        table[col] = np.full(n, np.nan)
                        continue
                    a = h.channels[ch].reshape(n, -1)
                    table[col] = a[:, 0 if k is None else k].astype(float)
                writer.write_table(pa.table(table, schema=schema))
                yield sink.take()
            if not histories:
                writer.write_table(schema.empty_table())
        yield sink.take()

    return chunks()
