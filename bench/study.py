"""Study benchmark: the whole Apollo study through a real `slosh serve`, then the reference.

Starts `slosh serve` on a temporary database, POSTs the `apollo-sm-jettison` preset
over HTTP (histories stored at the preset's 1 s), waits for the final tally, and
prints: wall time from POST to tally, runs/s, per-run engine time median and p95,
worker peak RSS, stored bytes per run. In the same invocation it runs `--reference-runs`
runs of the grid (evenly spread) with the SciPy reference engine in this process,
and the preset's base case with both engines, and prints the speed-up ratios.

    .venv/bin/python bench/study.py [--engine fast] [--workers 2] [--reference-runs 20]
        [--verify FRACTION]

`--verify 1` asks the sweep to re-run every grid run tightened (docs/model.md, "Settled
runs"); the tally then counts the unsettled runs apart.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from slosh.engine import simulate
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.sweeps.grid import expand
from slosh.sweeps.models import Grid


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_service(client: httpx.Client, workers: int, *, timeout: float) -> None:
    """Until the API answers and `workers` workers take work (past "warming": the engine
    compiled or loaded from numba's cache); RuntimeError after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            states = client.get("/v1/health").json().get("worker_states", [])
            if sum(w.get("state") != "warming" for w in states) >= workers:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("slosh serve did not come up")
        time.sleep(0.2)


def children(pid: int) -> list[int]:
    """Process ids whose parent is `pid` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def peak_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def all_runs(client: httpx.Client, sweep: str) -> list[dict]:
    runs, token = [], None
    while True:
        params = {"page_size": 1000, **({"page_token": token} if token else {})}
        page = client.get(f"/v1/sweeps/{sweep}/runs", params=params).json()
        runs += page["runs"]
        token = page["next_page_token"]
        if not token:
            return runs


def study(engine: str, workers: int, grid: dict, verify: float | None = None) -> tuple[list[dict], dict]:
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "study.db"
        env = {**os.environ, "SLOSH_DB": str(db), "SLOSH_PORT": str(port), "SLOSH_WORKERS": str(workers)}
        env["SLOSH_LOG_LEVEL"] = "warning"
        server = subprocess.Popen([sys.executable, "-m", "slosh.cli", "serve"], env=env)
        try:
            client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
            wait_for_service(client, workers, timeout=120)
            body = {
                "name": "bench",
                "preset": "apollo-sm-jettison",
                "include_nominal": True,
                "engine": engine,
                "grid": grid,
            }
            if verify is not None:
                body["verify"] = {"fraction": verify, "seed": 1}  # (a grid without dispersions needs one)
            started = time.perf_counter()
            response = client.post("/v1/sweeps", json=body)
            submitted = time.perf_counter() - started
            if response.is_error:
                raise SystemExit(f"POST /v1/sweeps: {response.status_code} {response.text}")
            sweep = response.json()["id"]
            while client.get(f"/v1/sweeps/{sweep}").json()["status"] in ("queued", "running"):
                time.sleep(0.05)
            tally = client.get(f"/v1/sweeps/{sweep}/tally", params={"by": ["sequence", "fill"]}).json()
            wall = time.perf_counter() - started
            rss = [peak_rss_mib(pid) for pid in children(server.pid)]
            runs = all_runs(client, sweep)
            nominal = client.get(f"/v1/sweeps/{sweep}/nominal").json()["runs"]
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(timeout=60)
        stored = sum(p.stat().st_size for p in Path(tmp).glob("study.db*"))
    times = [r["summary"]["wall_time"] for r in runs + nominal if r["summary"]]
    figures = {
        "submit_s": submitted,
        "wall_s": wall,
        "runs": len(runs) + len(nominal),
        "succeeded": sum(r["status"] == "succeeded" for r in runs + nominal),
        "median_ms": 1e3 * statistics.median(times),
        "p95_ms": 1e3 * percentile(times, 0.95),
        "worker_peak_rss_mib": max(rss) if rss else float("nan"),
        "stored_bytes_per_run": stored / (len(runs) + len(nominal)),
        "tally": tally,
    }
    return runs, figures


BASE_CASE_REPEATS = 15


def timed(scenario: Scenario, engine: str) -> float:
    started = time.perf_counter()
    simulate(scenario, history=True, engine=engine)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", default="fast", help="engine the study runs on")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--reference-runs", type=int, default=20)
    parser.add_argument(
        "--rtol", type=float, help="solver.rtol for the study's runs (default: the scenario's)"
    )
    parser.add_argument("--verify", type=float, help="the sweep's verify fraction (default: none)")
    args = parser.parse_args()
    if args.reference_runs < 0:
        parser.error("--reference-runs: must be 0 or more")

    preset = get_preset("apollo-sm-jettison")
    grid = preset["grid"]
    if args.rtol is not None:  # the preset's grid with the tolerance set on every run
        grid["factors"].append({"name": "rtol", "path": "solver.rtol", "values": [args.rtol]})
        preset["scenario"]["solver"] = {"rtol": args.rtol}
    runs, f = study(args.engine, args.workers, grid, args.verify)
    print(
        f"study: engine={args.engine} rtol={args.rtol or 'default'} workers={args.workers} runs={f['runs']}"
    )
    print(f"  succeeded                     {f['succeeded']:8d}")
    print(f"  submit (POST -> 202)          {f['submit_s']:8.3f} s")
    print(f"  POST -> final tally           {f['wall_s']:8.2f} s")
    print(f"  throughput                    {f['runs'] / f['wall_s']:8.1f} runs/s")
    print(f"  per-run engine time median    {f['median_ms']:8.1f} ms   p95 {f['p95_ms']:.1f} ms")
    print(f"  worker peak RSS               {f['worker_peak_rss_mib']:8.1f} MiB")
    print(f"  stored bytes per run          {f['stored_bytes_per_run']:8.0f} B")
    print("  tally:", json.dumps({k: f["tally"].get(k) for k in ("runs", "retrograde", "unsettled", "by")}))

    # The reference engine on runs spread over the grid, side by side with the study's times.
    step = max(1, len(runs) // max(1, args.reference_runs))
    sample = sorted(runs, key=lambda r: r["index"])[::step][: args.reference_runs]
    ratios = []
    print(
        f"reference engine on {len(sample)} runs of the grid (index, reference s, {args.engine} ms, ratio):"
    )
    expansion = expand(
        preset["scenario"], Grid.model_validate(grid), include_nominal=False, max_runs=len(runs)
    )
    scenarios = {run.index: run.scenario for run in expansion.runs}
    for run in sample:
        reference = timed(Scenario.model_validate(scenarios[run["index"]]), "reference")
        fast = run["summary"]["wall_time"]
        ratios.append(reference / fast)
        print(f"  {run['index']:5d} {reference:8.2f} {1e3 * fast:8.1f} {reference / fast:8.0f}x", flush=True)
    if ratios:
        print(f"  median ratio {statistics.median(ratios):.0f}x, min {min(ratios):.0f}x")

    base = Scenario.model_validate(preset["scenario"])
    timed(base, args.engine)  # compile / warm caches outside the timing
    fast_times = [timed(base, args.engine) for _ in range(BASE_CASE_REPEATS)]
    reference_time = timed(base, "reference")
    median = statistics.median(fast_times)
    print(
        f"base case: {args.engine} median of {BASE_CASE_REPEATS} {1e3 * median:.1f} ms "
        f"(min {1e3 * min(fast_times):.1f}, max {1e3 * max(fast_times):.1f}), "
        f"reference {reference_time:.2f} s, ratio {reference_time / median:.0f}x"
    )


if __name__ == "__main__":
    main()
