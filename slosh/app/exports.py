"""A sweep's runs as one table: CSV or Parquet, streamed page by page.

One row per run: the grid runs in index order, then the nominal baselines (`nominal`
true). Columns, the same for every row of a sweep:

- `run_id`, `index`, `nominal`, `status`, `terminated_by`, `settled` (the run's
  `verification.settled`: null without a finished verify re-run);
- every grid factor (its level's label, or its value for a `path` factor, with the unit of
  the field it sets: slosh.scenario.fields);
- every dispersed variable (a number or a choice's value, with the unit of its field, none
  for a `scale`; a rotation as `NAME_angle_deg` and `NAME_axis_1..3`, a ball point as
  `NAME_x`, `NAME_y`, `NAME_z`);
- every scalar summary field, in the order the engine writes them (the same columns
  before any run has finished as after).

Units are in the CSV header (`closest_approach [ft]`) and in each Parquet field's metadata
(`unit`). A value that is a list or an object is written as its JSON text. Rows are read
and written a page at a time, so a 20,000-run sweep is never in memory whole.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from slosh.engine import SUMMARY_FIELDS
from slosh.scenario import unit_name
from slosh.store import Store

from . import negotiation
from .summary_model import column_type

PAGE = 500  # runs read and written at a time
CSV_MEDIA_TYPE = "text/csv"
PARQUET_MEDIA_TYPE = "application/vnd.apache.parquet"
BASE_COLUMNS = ("run_id", "index", "nominal", "status", "terminated_by", "settled")


def negotiated(accept: str, offered: tuple[str, ...] = (CSV_MEDIA_TYPE, PARQUET_MEDIA_TYPE)) -> str | None:
    """The table format `Accept` asks for, of those `offered` beside JSON (`GET .../runs`:
    CSV or Parquet), or None for JSON (slosh.app.negotiation)."""
    return negotiation.negotiated(accept, "application/json", offered)


@dataclass(frozen=True)
class Column:
    name: str
    unit: str | None
    kind: str  # "int", "float", "bool" or "str" (Parquet's type; CSV writes text)
    value: Callable[[dict], Any]

    @property
    def header(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit else self.name


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    return "str"


def _scalar(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


BASE = (
    Column("run_id", None, "str", lambda r: r["id"]),
    Column("index", None, "int", lambda r: r["index"]),
    Column("nominal", None, "bool", lambda r: r["nominal"]),
    Column("status", None, "str", lambda r: r["status"]),
    Column("terminated_by", None, "str", lambda r: r["terminated_by"]),
    # the run against its verify re-run (request `verify`): null without a finished one
    Column("settled", None, "bool", lambda r: (r.get("verification") or {}).get("settled")),
)


def columns(row: dict, units: dict[str, str]) -> list[Column]:
    """The columns of a sweep's table: the same for every sweep of its unit system, whether
    or not a run has finished (`units`: each summary field's unit, from `summary_units`)."""
    summary = summary_columns(units)
    return [*BASE, *input_columns(row, {c.name for c in (*BASE, *summary)}), *summary]


_KINDS = {bool: "bool", int: "int", float: "float", str: "str"}


def summary_columns(units: dict[str, str]) -> list[Column]:
    """A column per scalar summary field, in the engine's order (SUMMARY_FIELDS), typed as the
    API documents it (summary_model) and with its unit; `terminated_by` is a base column."""
    return [
        Column(
            name, units.get(name), _KINDS[column_type(name)], lambda r, k=name: (r["summary"] or {}).get(k)
        )
        for name in SUMMARY_FIELDS
        if name != "terminated_by"
    ]


def summary_units(store: Store, row: dict) -> dict[str, str]:
    """Each dimensional summary field's unit in the sweep's unit system (one per sweep: a
    factor or variable may not set `units`), read from its first run's scenario."""
    first = store.get_run(f"{row['id']}-0")
    system = first["scenario"].get("units", "english") if first else "english"
    return {name: unit_name(kind, system) for name, kind in SUMMARY_FIELDS.items() if kind is not None}


def input_columns(row: dict, taken: set[str]) -> list[Column]:
    """The columns of a sweep's inputs: every grid factor (its label, or its value), then every
    dispersed variable (a rotation as NAME_angle_deg and NAME_axis_1..3, a ball point as
    NAME_x, NAME_y, NAME_z). An input named like a column of `taken` (a factor `rtol`, a
    variable `index`) is prefixed with what it is ("factor.rtol"), so no two share a name."""
    inputs: list[tuple[str, Column]] = []  # ("factor" or "sample", column)
    for factor in row["factors"]:
        kinds = {_kind(v) for v in factor["levels"]}
        kind = "float" if kinds <= {"int", "float"} else kinds.pop() if len(kinds) == 1 else "str"
        name, unit = factor["name"], factor.get("unit")  # a sweep stored before units: none
        inputs.append(("factor", Column(name, unit, kind, lambda r, n=name: _scalar(r["factors"].get(n)))))
    for variable in row["variables"]:
        name, kind = variable["name"], variable["kind"]
        drawn: list[Column] = []
        if kind == "rotation":
            drawn.append(
                Column(f"{name}_angle_deg", "deg", "float", lambda r, n=name: _part(r, n, "angle_deg"))
            )
            for k in range(3):
                drawn.append(
                    Column(f"{name}_axis_{k + 1}", None, "float", lambda r, n=name, k=k: _axis(r, n, k))
                )
        elif kind == "ball":
            for k, axis in enumerate("xyz"):
                drawn.append(Column(f"{name}_{axis}", None, "float", lambda r, n=name, k=k: _item(r, n, k)))
        else:
            col_kind = "str" if kind == "choice" else "float"
            unit = variable.get("unit")
            drawn.append(Column(name, unit, col_kind, lambda r, n=name, c=col_kind: _sample(r, n, c)))
        inputs += [("sample", c) for c in drawn]
    out = []
    taken = set(taken)
    for source, column in inputs:
        name = column.name if column.name not in taken else f"{source}.{column.name}"
        taken.add(name)
        out.append(Column(name, column.unit, column.kind, column.value))
    return out


def _sample(r: dict, name: str, kind: str) -> Any:
    value = (r["sample"] or {}).get(name)
    return json.dumps(value) if kind == "str" and not isinstance(value, str) and value is not None else value


def _part(r: dict, name: str, key: str) -> Any:
    value = (r["sample"] or {}).get(name)
    return value.get(key) if isinstance(value, dict) else None


def _axis(r: dict, name: str, k: int) -> Any:
    axis = _part(r, name, "axis")
    return axis[k] if isinstance(axis, list) else None


def _item(r: dict, name: str, k: int) -> Any:
    value = (r["sample"] or {}).get(name)
    return value[k] if isinstance(value, list) else None


def pages(store: Store, row: dict, filters: dict) -> Iterator[list[dict]]:
    """The grid runs, then the nominal baselines, a page at a time, with `filters` (as for
    `GET .../runs`; the nominal runs take those that apply to them)."""
    for nominal in (False, True):
        after = -1
        while True:
            runs = store.list_runs(row["seq"], nominal=nominal, after_index=after, limit=PAGE, **filters)
            if not runs:
                break
            yield runs
            after = runs[-1]["index"]


def csv_stream(cols: list[Column], runs: Iterator[list[dict]]) -> Iterator[bytes]:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([c.header for c in cols])
    for page in runs:
        for run in page:
            writer.writerow(["" if (v := c.value(run)) is None else (repr(v) if isinstance(v, float) else v)
                             for c in cols])  # fmt: skip
        yield buffer.getvalue().encode()
        buffer.seek(0)
        buffer.truncate()
    if buffer.tell():
        yield buffer.getvalue().encode()


def parquet_stream(cols: list[Column], runs: Iterator[list[dict]]) -> Iterator[bytes]:
    """One row group per page, each written out as soon as it is made."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    schema = pa.schema(
        [pa.field(c.name, types[c.kind], metadata={"unit": c.unit} if c.unit else None) for c in cols]
    )
    sink = Drain()
    with pq.ParquetWriter(sink, schema) as writer:
        empty = True
        for page in runs:
            empty = False
            data = {c.name: [_cast(c.kind, c.value(run)) for run in page] for c in cols}
            writer.write_table(pa.table(data, schema=schema))
            yield sink.take()
        if empty:
            writer.write_table(schema.empty_table())
    yield sink.take()


def _cast(kind: str, value: Any) -> Any:
    if value is None:
        return None
    if kind == "float":
        return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None
    if kind == "str":
        return value if isinstance(value, str) else json.dumps(value)
    return value


class Drain(io.RawIOBase):
    """A write-only file whose bytes are taken out as they come (ParquetWriter's sink)."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._written = 0

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        self._chunks.append(bytes(data))
        self._written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._written

    def take(self) -> bytes:
        out, self._chunks = b"".join(self._chunks), []
        return out
