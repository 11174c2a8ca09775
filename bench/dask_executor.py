"""The Apollo study on the local executor and on Dask, side by side in one invocation.

1. `slosh serve` with SLOSH_WORKERS local worker processes (default 2) computes the
   `apollo-sm-jettison` preset (1,260 grid runs + 6 nominal baselines, histories at
   the preset's 1 s), timed from the POST to the last run stored.
2. A real `dask scheduler` and as many `dask worker --nworkers 1 --nthreads 1` on
   loopback, and `slosh serve` with SLOSH_EXECUTOR=dask, compute the same study.

For each: runs/s, and the time per run that is not the engine's (the workers' time,
workers x wall, less the summed engine time `wall_time` of the runs, per run): the
difference is the Dask executor's overhead per task. Then what crosses the network per
run (the task's JSON out; the summary's JSON and the compressed history back, and the
pickled result Dask actually sends, from the runs stored) and the runs/s a 1 Gbit/s link
carries at that size; and whether both executors stored the same summaries (but for
`wall_time`) and history blobs.

    .venv/bin/python bench/dask_executor.py [--workers 2] [--runs N]

--runs N takes at most N grid runs spread over the grid (a quick look; default: all of it).
Needs `distributed` (pip install -e '.[dask]').
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import signal
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from study import children, free_port, wait_for_service

from slosh.engine import warm_up
from slosh.executors.remote import TaskResult, expected_versions, task_input
from slosh.presets import get_preset
from slosh.settings import Settings
from slosh.store import Claim
from slosh.store.sweeps import history_spec

ROOT = Path(__file__).resolve().parents[1]
LINK_BYTES_PER_SECOND = 1e9 / 8  # 1 Gbit/s, payload only


def clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("SLOSH_")}


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def dask_command() -> list[str]:
    script = Path(sys.executable).with_name("dask")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dask"]


class DaskCluster:
    """`dask scheduler` plus N single-threaded `dask worker` processes on loopback."""

    def __init__(self, workers: int, logs: Path) -> None:
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = {**clean_env(), "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
        out = open(logs / "dask.log", "w")  # noqa: SIM115 (kept by the processes)
        common = {"env": env, "stdout": out, "stderr": subprocess.STDOUT, "start_new_session": True}
        self.procs = [
            subprocess.Popen(
                [
                    *dask_command(),
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(self.port),
                    "--no-dashboard",
                ],
                **common,
            )
        ]
        time.sleep(1.0)
        for i in range(workers):
            flags = ["--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--name", f"bench-{i}"]
            flags += ["--local-directory", str(logs / "dask-scratch")]
            self.procs.append(subprocess.Popen([*dask_command(), "worker", self.address, *flags], **common))

    def stop(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def study(db: Path, grid: dict, workers: int, env: dict[str, str], scheduler: int | None = None) -> dict:
    """Serve on `db` with `env`, POST the preset with `grid`, wait for the end; the figures,
    with the CPU time of serve's children (the workers, or the Dask executor) and of the
    `scheduler` process over the study."""
    port = free_port()
    env = {**clean_env(), "SLOSH_DB": str(db), "SLOSH_PORT": str(port), "SLOSH_LOG_LEVEL": "warning", **env}
    server = subprocess.Popen([sys.executable, "-m", "slosh.cli", "serve"], env=env, cwd=ROOT)
    try:
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0)
        wait_for_service(client, 1 if env.get("SLOSH_EXECUTOR") == "dask" else workers, timeout=180)
        body = {"name": "bench", "preset": "apollo-sm-jettison", "include_nominal": True, "grid": grid}
        kids = children(server.pid)
        cpu = [sum(cpu_seconds(p) for p in kids), cpu_seconds(scheduler) if scheduler else 0.0]
        started = time.perf_counter()
        response = client.post("/v1/sweeps", json=body)
        response.raise_for_status()
        sweep = response.json()["id"]
        while client.get(f"/v1/sweeps/{sweep}").json()["status"] in ("queued", "running"):
            time.sleep(0.02)
        wall = time.perf_counter() - started
        cpu = [
            sum(cpu_seconds(p) for p in kids) - cpu[0],
            (cpu_seconds(scheduler) - cpu[1]) if scheduler else 0.0,
        ]
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=60)
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    rows = conn.execute(
        "SELECT substr(r.id, length(s.id) + 2), r.status, res.summary, h.blob FROM runs r"
        " JOIN sweeps s ON s.seq = r.sweep_seq LEFT JOIN results res ON res.run_seq = r.seq"
        " LEFT JOIN histories h ON h.run_seq = r.seq WHERE s.id = ?",
        (sweep,),
    ).fetchall()
    conn.close()
    engine = [json.loads(summary)["wall_time"] for _run, _status, summary, _blob in rows if summary]
    return {
        "wall": wall,
        "runs": len(rows),
        "succeeded": sum(status == "succeeded" for _run, status, _s, _b in rows),
        "engine": sum(engine),
        "engine_median_ms": 1e3 * statistics.median(engine),
        "workers": workers,
        "children_cpu": cpu[0],
        "scheduler_cpu": cpu[1],
        "stored": {run: (summary, blob) for run, _status, summary, blob in rows},
    }


def comparable(stored: dict) -> dict:
    out = {}
    for run, (summary, blob) in stored.items():
        data = json.loads(summary)
        data.pop("wall_time")
        out[run] = (json.dumps(data), blob)
    return out


def wire_sizes(db: Path, stored: dict) -> dict:
    """Mean bytes per run: the task's JSON out, the summary and blob back, the pickled result."""
    settings = Settings(db=str(db))
    versions = expected_versions()
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    conn.row_factory = sqlite3.Row
    out = []
    for r in conn.execute(
        "SELECT r.seq, r.id, r.attempt, r.scenario, s.engine, s.store_history, s.history"
        " FROM runs r JOIN sweeps s ON s.seq = r.sweep_seq"
    ):
        history = history_spec(r["store_history"], r["history"])
        claim = Claim(r["seq"], r["id"], r["attempt"], json.loads(r["scenario"]), r["engine"],
                      bool(r["store_history"]), history)  # fmt: skip
        out.append(len(task_input(claim, settings, versions).encode()))
    conn.close()
    summaries = [len(s.encode()) for s, _b in stored.values() if s]
    blobs = [len(b) for _s, b in stored.values() if b]
    pickled = [len(pickle.dumps(TaskResult(summary=s, blob=b, seconds=0.0, worker="tcp://10.0.0.1:40000")))
               for s, b in stored.values() if s]  # fmt: skip
    return {
        "task": statistics.mean(out),
        "summary": statistics.mean(summaries),
        "blob": statistics.mean(blobs) if blobs else 0.0,
        "pickled": statistics.mean(pickled),
    }


def spread(grid: dict, runs: int | None) -> dict:
    """The preset's grid, or at most about `runs` runs of it spread over it: the factor with
    the most levels keeps every other one until the grid is small enough."""
    if runs is None:
        return grid
    factors = [dict(f) for f in grid["factors"]]

    def key(f: dict) -> str:
        return "values" if "values" in f else "levels"

    while math.prod(len(f[key(f)]) for f in factors) > runs:
        widest = max(factors, key=lambda f: len(f[key(f)]))
        if len(widest[key(widest)]) == 1:
            break
        widest[key(widest)] = widest[key(widest)][::2]
    return {"factors": factors}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="local workers, and Dask workers (2)")
    parser.add_argument("--runs", type=int, help="at most this many grid runs, spread over the grid (all)")
    args = parser.parse_args()
    warm_up()  # numba's cache filled before any worker starts
    grid = spread(get_preset("apollo-sm-jettison")["grid"], args.runs)
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        local = study(tmp_path / "local.db", grid, args.workers, {"SLOSH_WORKERS": str(args.workers)})
        cluster = DaskCluster(args.workers, tmp_path)
        try:
            on_dask = study(
                tmp_path / "dask.db",
                grid,
                args.workers,
                {"SLOSH_WORKERS": "1", "SLOSH_EXECUTOR": "dask", "SLOSH_DASK_SCHEDULER": cluster.address},
                scheduler=cluster.procs[0].pid,
            )
        finally:
            cluster.stop()
        sizes = wire_sizes(tmp_path / "dask.db", on_dask["stored"])
    same = comparable(local["stored"]) == comparable(on_dask["stored"])

    print(f"Apollo study: {local['runs']} runs, {args.workers} workers each, on {os.cpu_count()} cores")
    print(f"{'':38s}{'local':>12s}{'dask':>12s}")
    rows = [
        ("succeeded", "{:12d}", "succeeded"),
        ("POST -> last run stored (s)", "{:12.2f}", "wall"),
        ("engine time, median per run (ms)", "{:12.1f}", "engine_median_ms"),
    ]
    for label, fmt, key in rows:
        print(f"  {label:36s}" + fmt.format(local[key]) + fmt.format(on_dask[key]))
    rate = [f["runs"] / f["wall"] for f in (local, on_dask)]
    print(f"  {'throughput (runs/s)':36s}{rate[0]:12.1f}{rate[1]:12.1f}")
    per_run = [1e3 * (f["workers"] * f["wall"] - f["engine"]) / f["runs"] for f in (local, on_dask)]
    print(f"  {'not the engine, per run (ms)':36s}{per_run[0]:12.1f}{per_run[1]:12.1f}")
    print(f"dask / local throughput: {rate[1] / rate[0]:.3f} ({100 * (1 - rate[1] / rate[0]):+.1f} % slower)")
    print(f"Dask executor overhead per task: {per_run[1] - per_run[0]:.1f} ms of a worker's time")
    print(f"same summaries (but wall_time) and history blobs: {same}")
    n = on_dask["runs"]
    print(
        f"CPU per run: the Dask executor process {1e3 * on_dask['children_cpu'] / n:.1f} ms"
        f" (one executor stores up to ~{n / on_dask['children_cpu']:,.0f} runs/s),"
        f" the scheduler {1e3 * on_dask['scheduler_cpu'] / n:.1f} ms"
        f" (~{n / max(on_dask['scheduler_cpu'], 1e-9):,.0f} tasks/s); local workers"
        f" {1e3 * local['children_cpu'] / local['runs']:.1f} ms (engine included)"
    )
    total = sizes["task"] + sizes["pickled"]
    print(
        f"bytes per run: task JSON out {sizes['task']:.0f} B; back: summary {sizes['summary']:.0f} B"
        f" + history {sizes['blob']:.0f} B (pickled result {sizes['pickled']:.0f} B)"
    )
    print(
        f"a 1 Gbit/s link carries {LINK_BYTES_PER_SECOND / total:,.0f} runs/s at {total:,.0f} B a run"
        " (payload; Dask's control messages not counted)"
    )


if __name__ == "__main__":
    main()
