"""How long a large POST keeps the workers from writing: a heartbeat every 0.2 s beside it.

A sweep of RUNS runs, each with a schedule of FIRINGS firings and its nominal baseline
(history "summary"), POSTed to the app in process while another thread renews a worker's
heartbeat (a write) in a loop; prints the POST's wall time and the longest heartbeat wait.
Give --root to measure another checkout's code (e.g. a `git worktree` of an older commit)
beside this one, in the same session:

    .venv/bin/python bench/post_lock.py [--root PATH] [FIRINGS=1500] [RUNS=1050]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", default=str(Path(__file__).resolve().parents[1]))
    parser.add_argument("firings", nargs="?", type=int, default=1500)
    parser.add_argument("runs", nargs="?", type=int, default=1050)
    args = parser.parse_args()
    sys.path.insert(0, args.root)
    from fastapi.testclient import TestClient

    from slosh.app import create_app
    from slosh.settings import Settings
    from slosh.store import Store
    from tests.service_helpers import short_scenario

    scenario = short_scenario(200.0)
    scenario["schedule"] = [
        {"thruster": "roll", "on": round(0.01 * i, 2), "off": round(0.01 * i + 0.005, 3)}
        for i in range(args.firings)
    ]
    values = [100.0 + 0.25 * i for i in range(args.runs)]
    grid = {"factors": [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": values}]}
    body = json.dumps({"scenario": scenario, "grid": grid, "history": "summary", "include_nominal": True})
    with tempfile.TemporaryDirectory() as tmp:
        db = str(Path(tmp) / "s.db")
        client = TestClient(create_app(Settings(db=db, workers=0)))
        Store(db).register_worker("w1", 1, "h")
        waits: list[float] = []
        stop = threading.Event()

        def beat() -> None:
            store = Store(db)
            while not stop.is_set():
                started = time.monotonic()
                store.heartbeat("w1", [], lease_seconds=30)
                waits.append(time.monotonic() - started)
                time.sleep(0.2)

        thread = threading.Thread(target=beat)
        thread.start()
        started = time.perf_counter()
        response = client.post("/v1/sweeps", content=body, headers={"Content-Type": "application/json"})
        elapsed = time.perf_counter() - started
        stop.set()
        thread.join()
    print(
        f"{args.root}: {response.status_code}, POST {elapsed:.1f} s,"
        f" longest heartbeat wait {max(waits):.2f} s"
        f" ({len(waits)} heartbeats; {args.runs} runs x {args.firings} firings, {len(body) / 1e6:.2f} MB)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
