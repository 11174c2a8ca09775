"""Helpers for the service tests: real `slosh serve` / `slosh worker` subprocesses on temp DBs."""

from __future__ import annotations

import copy
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx

from slosh.presets import get_preset

ROOT = Path(__file__).resolve().parents[1]
FAST = {
    "SLOSH_LEASE_SECONDS": "1.5",
    "SLOSH_HEARTBEAT_SECONDS": "0.3",
    "SLOSH_POLL_SECONDS": "0.05",
    "SLOSH_SHUTDOWN_GRACE_SECONDS": "5",
    "SLOSH_LOG_LEVEL": "warning",
}


def short_scenario(duration: float = 3.0) -> dict:
    """The Apollo base scenario cut to a few simulated seconds (fast under the reference engine)."""
    scenario = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    scenario["duration"] = duration
    scenario["output"] = {"interval": 0.5}
    return scenario


def apollo_factors() -> list[dict]:
    return get_preset("apollo-sm-jettison")["grid"]["factors"]


def small_grid(cf: list[float] | None = None, fills: int = 2) -> dict:
    """C_f values x the first `fills` Apollo fill levels."""
    fill = copy.deepcopy(apollo_factors()[1])
    fill["levels"] = fill["levels"][:fills]
    return {
        "factors": [
            {"name": "C_f", "path": "tanks.0.friction_coefficient", "values": cf or [100.0, 300.0]},
            fill,
        ]
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _clean_env() -> dict[str, str]:
    """This environment without any SLOSH_* setting of the developer's."""
    return {k: v for k, v in os.environ.items() if not k.startswith("SLOSH_")}


def _slosh() -> list[str]:
    return [sys.executable, "-m", "slosh.cli"]


class Service:
    """A `slosh serve` subprocess on its own port and database file."""

    def __init__(self, db: Path, workers: int, **env: str) -> None:
        self.db = db
        self.port = free_port()
        self.env = {
            **_clean_env(),
            **FAST,
            "SLOSH_DB": str(db),
            "SLOSH_PORT": str(self.port),
            "SLOSH_WORKERS": str(workers),
            **env,
        }
        self.proc: subprocess.Popen | None = None
        self.url = f"http://127.0.0.1:{self.port}"

    def start(self) -> Service:
        self.proc = subprocess.Popen([*_slosh(), "serve"], env=self.env, cwd=ROOT, start_new_session=True)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"slosh serve exited with {self.proc.returncode}")
            try:
                if httpx.get(f"{self.url}/v1/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("slosh serve did not come up")

    def client(self, **headers: str) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, headers=headers)

    def kill(self) -> None:
        """SIGKILL the server process (its workers notice and stop on their own)."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> int:
        if self.proc is None:
            return 0
        return terminate(self.proc)


class Workers:
    """A `slosh worker` subprocess (a supervisor of N worker processes)."""

    def __init__(self, db: Path, workers: int, **env: str) -> None:
        self.env = {**_clean_env(), **FAST, "SLOSH_DB": str(db), "SLOSH_WORKERS": str(workers), **env}
        self.proc = subprocess.Popen([*_slosh(), "worker"], env=self.env, cwd=ROOT, start_new_session=True)

    def stop(self) -> int:
        return terminate(self.proc)


def terminate(proc: subprocess.Popen) -> int:
    """SIGTERM (graceful shutdown), SIGKILL to the whole group after 30 s; the exit status."""
    if proc.poll() is not None:
        return proc.returncode
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(10)


def finished_sweep(service: Service, name: str, api_key: str) -> dict:
    """Submit a short 4-run sweep with nominal baselines and wait until it is done."""
    with service.client(Authorization=f"Bearer {api_key}") as c:
        body = {"name": name, "scenario": short_scenario(), "grid": small_grid(), "include_nominal": True}
        r = c.post("/v1/sweeps", json=body)
        assert r.status_code == 202, r.text
        return wait_for(c, r.json()["id"])


def wait_for(
    client: httpx.Client,
    sweep_id: str,
    states: tuple[str, ...] = ("succeeded", "failed", "cancelled"),
    timeout: float = 90.0,
) -> dict:
    """Poll a sweep until its status is one of `states`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sweep = client.get(f"/v1/sweeps/{sweep_id}").json()
        if sweep["status"] in states:
            return sweep
        time.sleep(0.1)
    raise AssertionError(f"sweep {sweep_id} still {sweep['status']} after {timeout} s: {sweep}")


def db_rows(db: Path, sql: str, params: tuple = ()) -> list[tuple]:
    """Read-only look into the database (what the tests check the store against)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        return conn.execute(sql, params).fetchall()
    finally:
        conn.close()


def all_runs(client: httpx.Client, sweep_id: str, path: str = "runs", **params: object) -> list[dict]:
    """Every run of a sweep, following page tokens."""
    out, token = [], None
    while True:
        query = {"page_size": 3, **params, **({"page_token": token} if token else {})}
        page = client.get(f"/v1/sweeps/{sweep_id}/{path}", params=query).json()
        out += page["runs"]
        token = page["next_page_token"]
        if token is None:
            return out


def comparable(summary: dict) -> dict:
    """A summary without the one field that differs run to run."""
    return {k: v for k, v in summary.items() if k != "wall_time"}
