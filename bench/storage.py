"""Storage benchmark: what a run stores under each history mode, and what DELETE gives back.

1. Per run: the Apollo base case at `output.interval` 0.001 (600,001 samples) through the
   fast engine, its history encoded as the worker stores it, in full and under a few
   history specs (slosh.sweeps.history.reduce_history); each stored as one run in a
   fresh database, whose growth is printed beside the POST-time estimate.
2. Delete: the whole Apollo study (1,266 runs, histories at the preset's 1 s) computed
   once and stored as three sweeps; two of them deleted through the Store API. Prints the
   file, free pages and WAL before and after, and the estimate against what was stored.

    .venv/bin/python bench/storage.py [--skip-per-run] [--skip-delete]

Runs against whichever `slosh` is first on the path, so the delete part can be compared
with an older checkout (PYTHONPATH=/path/to/old/checkout); its per-run part needs this one.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import tempfile
import time
from pathlib import Path

from slosh.engine import simulate
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.store import NewRun, Store
from slosh.store.blobs import encode
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid

SPECS = [
    {},
    {"channels": ["separation_distance", "separation_speed"]},
    {"interval": 0.1},
    {"channels": ["separation_distance", "separation_speed", "hill_r"], "interval": 0.1},
    {"interval": 1.0},
]


def files(path: str) -> tuple[int, int]:
    wal = Path(path + "-wal")
    return os.path.getsize(path), wal.stat().st_size if wal.exists() else 0


def pages(store: Store) -> tuple[int, int]:
    conn = store._conn()
    size = conn.execute("PRAGMA page_size").fetchone()[0]
    return conn.execute("PRAGMA page_count").fetchone()[0] * size, conn.execute(
        "PRAGMA freelist_count"
    ).fetchone()[0] * size


def store_runs(store: Store, sweep_id: str, scenarios: list[dict], summaries: list[dict], blobs) -> None:
    runs = [NewRun(i, False, {"i": i}, [i], s) for i, s in enumerate(scenarios)]
    store.create_sweep(
        sweep_id=sweep_id, name=sweep_id, request={}, factors=[], store_history=True, engine="fast", runs=runs
    )
    claims = store.claim("bench", batch=len(runs), lease_seconds=600, max_attempts=3)
    results = [(c, summaries[i], blobs[i]) for i, c in enumerate(claims)]
    assert all(store.complete_many(results, "bench"))


def per_run() -> None:
    from slosh.sweeps import storage
    from slosh.sweeps.history import reduce_history

    scenario = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    scenario["output"]["interval"] = 0.001
    scenario = Scenario.model_validate(scenario).model_dump(mode="json")
    started = time.perf_counter()
    result = simulate(Scenario.model_validate(scenario), engine="fast")
    h = result.history
    print(f"Apollo base case at 0.001 s: {len(h.t)} samples, {time.perf_counter() - started:.1f} s")
    for spec in SPECS:
        t, channels, units, events = reduce_history(h.t, h.channels, h.units, h.events, spec)
        blob = encode(t, channels, units, events)
        raw = t.nbytes + sum(a.nbytes for a in channels.values())
        with tempfile.TemporaryDirectory() as tmp:
            store = Store(str(Path(tmp) / "s.db"))
            empty = pages(store)[0]
            store_runs(store, "one", [scenario], [result.summary], [blob])
            stored = pages(store)[0] - empty
            store.close()
        estimate = storage.run_bytes(scenario, spec)
        print(
            f"  history {json.dumps(spec or 'full')}: {len(t)} samples, blob {len(blob):,} B"
            f" ({len(blob) / raw:.3f} of {raw:,} raw), stored {stored:,} B, estimated {estimate:,} B"
        )


def delete() -> None:
    preset = get_preset("apollo-sm-jettison")
    expansion = expand(
        preset["scenario"], Grid.model_validate(preset["grid"]), include_nominal=True, max_runs=2000
    )
    scenarios = [r.scenario for r in expansion.runs + expansion.nominal]
    started = time.perf_counter()
    summaries, blobs = [], []
    for s in scenarios:
        result = simulate(Scenario.model_validate(s), engine="fast")
        h = result.history
        summaries.append(result.summary)
        blobs.append(encode(h.t, h.channels, h.units, h.events))
    print(f"Apollo study: {len(scenarios)} runs computed in {time.perf_counter() - started:.0f} s")
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "s.db")
        store = Store(path)
        empty = pages(store)[0]
        for name in ("a", "b", "c"):
            store_runs(store, name, scenarios, summaries, blobs)
        size, wal = files(path)
        used, free = pages(store)
        per_sweep = (used - empty) / 3
        print(f"3 sweeps: file {size / 1e6:.0f} MB, free pages {free / 1e6:.0f} MB, WAL {wal / 1e6:.0f} MB")
        try:
            from slosh.sweeps import storage

            estimate = storage.sweep_bytes(scenarios, {})
            print(
                f"  one sweep stores {per_sweep / 1e6:.1f} MB; POST estimate {estimate / 1e6:.1f} MB"
                f" ({estimate / per_sweep:.2f} x); blobs {sum(map(len, blobs)) / 1e6:.1f} MB"
            )
        except ImportError:
            print(f"  one sweep stores {per_sweep / 1e6:.1f} MB")
        started = time.perf_counter()
        for name in ("a", "b"):
            store.delete_sweep(name)
        elapsed = time.perf_counter() - started
        size, wal = files(path)
        used, free = pages(store)
        print(
            f"after deleting 2 of 3 ({elapsed:.1f} s): file {size / 1e6:.0f} MB,"
            f" free pages {free / 1e6:.0f} MB, WAL {wal / 1e6:.0f} MB"
        )
        store.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-per-run", action="store_true")
    parser.add_argument("--skip-delete", action="store_true")
    args = parser.parse_args()
    if not args.skip_per_run:
        per_run()
    if not args.skip_delete:
        delete()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
