"""Helpers for the service tests: real `slosh serve` / `slosh worker` subprocesses on temp DBs."""

from __future__ import annotations

import copy
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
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


class InProcess:
    """Requests to an app in this process through httpx's ASGI transport, one event loop per
    request; an unexpected error comes back as the app's 500 answer, not as an exception."""

    def __init__(self, app, db: Path | None = None) -> None:
        self.app, self.db = app, db

    def request(self, method: str, url: str, **kwargs) -> httpx.Response:
        import asyncio

        async def call() -> httpx.Response:
            transport = httpx.ASGITransport(app=self.app, raise_app_exceptions=False)
            async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
                return await client.request(method, url, **kwargs)

        return asyncio.run(call())

    def get(self, url: str, **kwargs) -> httpx.Response:
        return self.request("GET", url, **kwargs)

    def post(self, url: str, **kwargs) -> httpx.Response:
        return self.request("POST", url, **kwargs)

    def stored(self) -> tuple[int, int]:
        """(sweeps, runs) rows in the database."""
        assert self.db is not None
        return (
            db_rows(self.db, "SELECT count(*) FROM sweeps")[0][0],
            db_rows(self.db, "SELECT count(*) FROM runs")[0][0],
        )


def sse_events(lines):
    """Whole server-sent events ({"id", "event", "data"}) from a line iterator, until it ends;
    comments and `retry:` lines are skipped."""
    event: dict = {}
    for line in lines:
        if not line:
            if "event" in event:
                yield event
            event = {}
        elif not line.startswith(":"):
            key, _, value = line.partition(":")
            event[key] = value.strip()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _clean_env() -> dict[str, str]:
    """This environment without any SLOSH_* setting of the developer's."""
    return {k: v for k, v in os.environ.items() if not k.startswith("SLOSH_")}


def _slosh() -> list[str]:
    return [sys.executable, "-m", "slosh.cli"]


def sitecustomize_path(tmp_path: Path, source: str) -> str:
    """A PYTHONPATH that puts a `sitecustomize` module of this source before the rest, for
    the subprocesses a test starts: a stand-in installed in every worker as it starts."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(source)
    return os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)


def warm_engine_cache() -> None:
    """Compile the fast engine once, here, before any worker process starts.

    On a fresh checkout numba's on-disk cache is empty and every worker would compile
    the engine itself (52-55 s on two cores, and they would wait for one another on the
    cache's compile lock); compiled here first, the workers load it from the cache in
    a fraction of a second.
    """
    from slosh.engine import warm_up

    warm_up()


def synchronous_worker(settings):
    """A worker of `settings`' store that computes each claim in the calling thread (a profile
    or a trace sees it), with the worker's own validation, summary, encoding and fenced writes."""
    from slosh.engine import Interrupt
    from slosh.execution import compute as computing
    from slosh.worker import process

    worker = process.Worker(settings)
    worker.process = lambda claim: computing.charge_budget(
        computing.compute(claim, Interrupt()), settings.run_timeout_seconds
    )
    return worker


def claimed(worker, batch: int) -> list:
    """Up to `batch` queued runs claimed and held by `worker`, as its loop takes them."""
    claims = worker.store.claim(worker.id, batch=batch, lease_seconds=60, max_attempts=3)
    worker._hold(claims)
    return claims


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
        """Start it and wait until the API answers and every worker takes work (past warming:
        a service stopped while its workers still load the engine waits on their exits)."""
        workers = int(self.env["SLOSH_WORKERS"])
        if workers:
            warm_engine_cache()
        self.proc = subprocess.Popen([*_slosh(), "serve"], env=self.env, cwd=ROOT, start_new_session=True)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"slosh serve exited with {self.proc.returncode}")
            try:
                health = httpx.get(f"{self.url}/v1/health", timeout=1)
                if health.status_code == 200:
                    states = health.json().get("worker_states", [])
                    if sum(w["state"] != "warming" for w in states) >= workers:
                        return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("slosh serve did not come up with its workers")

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


class ThreadedApi:
    """The API alone, without workers, served by uvicorn in a thread of the test process.

    For the tests whose workers are their own `slosh worker` processes: a `slosh serve`
    subprocess with no workers would cost an interpreter start and 2 s of imports, and
    is no more the service under test than this (the workers are).
    """

    def __init__(self, db: Path, **settings) -> None:
        from slosh.settings import Settings

        self.db = db
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.settings = Settings(db=str(db), workers=0, **settings)
        self._server = None
        self._thread: threading.Thread | None = None

    def start(self) -> ThreadedApi:
        import uvicorn

        from slosh.app.factory import create_app

        app = create_app(self.settings)
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, name="api", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 30
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the in-process API did not start")
            time.sleep(0.02)
        return self

    def client(self, **headers: str) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, headers=headers)

    def stop(self) -> int:
        if self._server is not None and self._thread is not None:
            self._server.should_exit = True
            self._thread.join(30)
        return 0


class Workers:
    """A `slosh worker` subprocess (a supervisor of N worker processes)."""

    def __init__(self, db: Path, workers: int, **env: str) -> None:
        warm_engine_cache()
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


# ----- a sweep whose runs ended in every way (stored through the store's API) --------------

# (C_f level, fill level) -> how the run ended and whether it came back. The last two lack
# fields the way summaries stored before `incomplete` existed do: run 4 says event_limit but
# not incomplete (derived: incomplete), run 5 says neither (derived: duration, complete).
ENDINGS = {
    (0, 0): {"terminated_by": "duration", "incomplete": False, "retrograde": False},
    (0, 1): {"terminated_by": "stop_radius", "incomplete": False, "retrograde": True},
    (1, 0): {"terminated_by": "event_limit", "incomplete": True, "retrograde": True},
    (1, 1): {"terminated_by": "event_limit", "incomplete": True, "retrograde": False},
    (2, 0): {"terminated_by": "event_limit", "retrograde": False},
    (2, 1): {"retrograde": True},
}
ENDED_FACTORS = [
    {"name": "C_f", "kind": "values", "levels": [100.0, 300.0, 500.0]},
    {"name": "fill", "kind": "levels", "levels": ["1", "2"]},
]


def _ended_history(duration: float, retrograde: bool, nominal: bool = False):
    """A plausible little history: separation opening, or closing again when retrograde."""
    import numpy as np

    from slosh.store.blobs import encode

    t = np.linspace(0.0, duration, int(duration / 0.25) + 1)
    speed = 1.0 - (0.5 * t if retrograde else 0.05 * t)
    distance = np.cumsum(speed) * 0.25
    hill = np.stack([distance, 0.1 * t, 0.02 * t * t], axis=1)
    channels = {
        "separation_distance": distance,
        "separation_speed": speed,
        "cos_theta": np.cos(0.1 * t),
        "hill_r": hill,
    }
    units = {"t": "s", "separation_distance": "ft", "separation_speed": "ft/s", "hill_r": "ft"}
    if not nominal:
        channels["particle_s"] = np.stack([0.1 * np.sin(t), 0 * t, 0 * t], axis=1)
        units["particle_s"] = "ft"
    return encode(t, channels, units, [])


def store_ended_early_sweep(db: Path, sweep_id: str = "ended") -> None:
    """A finished 3 x 2 sweep (C_f x fill) plus two nominal runs, written with the store's API.

    Grid runs as in ENDINGS (index = 2 * C_f level + fill level); the incomplete ones stop
    at t = 2 of 5. The nominal run of fill 2 ended early with an ending this code does not
    know yet ("some_future_limit", incomplete said explicitly). Runs no worker, so it must be the only
    sweep with queued runs in `db`.
    """
    from slosh.store import NewRun, Store

    store = Store(str(db))
    runs = [
        NewRun(2 * i + j, False, {"C_f": ENDED_FACTORS[0]["levels"][i], "fill": str(j + 1)}, [i, j], {})
        for i, j in ENDINGS
    ]
    runs += [NewRun(j, True, {"fill": str(j + 1)}, [-1, j], {}) for j in range(2)]
    store.create_sweep(
        sweep_id=sweep_id,
        name="ended early",
        request={},
        factors=ENDED_FACTORS,
        store_history=True,
        engine="fast",
        runs=runs,
    )
    claims = store.claim("test-writer", batch=len(runs), lease_seconds=60.0, max_attempts=3)
    assert len(claims) == len(runs), "another sweep in this database has queued runs"
    results = []
    for claim in claims:
        nominal = "-n" in claim.run_id
        index = int(claim.run_id.rsplit("-", 1)[1].lstrip("n"))
        if nominal:
            ending = {"retrograde": False, "terminated_by": "duration", "incomplete": False}
            if index == 1:
                ending = {"retrograde": False, "terminated_by": "some_future_limit", "incomplete": True}
        else:
            ending = ENDINGS[(index // 2, index % 2)]
        early = ending.get("terminated_by") in ("event_limit", "some_future_limit")
        summary = {
            **ending,
            "closest_approach": 10.0 + index if ending["retrograde"] else None,
            "min_separation_speed": -1.0 - index if ending["retrograde"] else 0.5 + index,
            "retrograde_time": 1.0 + index if ending["retrograde"] else None,
            "t_end": 2.0 if early else 5.0,
            "units": {"closest_approach": "ft", "min_separation_speed": "ft/s", "retrograde_time": "s"},
        }
        results.append((claim, summary, _ended_history(summary["t_end"], ending["retrograde"], nominal)))
    assert all(store.complete_many(results, "test-writer"))
    store.close()
