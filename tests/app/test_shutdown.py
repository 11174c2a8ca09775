"""Shutdown of `slosh serve` with event streams and stuck requests open (real processes).

SIGTERM ends every event stream (`event: shutdown`), stops the workers at once and exits
within the grace period plus 5 s; a request that never completes is cut off at the grace
period (uvicorn's timeout_graceful_shutdown); a second SIGTERM exits at once.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from tests.service_helpers import Service, short_scenario, small_grid, sse_events

MARGIN = 5.0  # what "exits within grace + 5 s" allows beyond the grace period


_events = sse_events


def _group_alive(pgid: int) -> list[int]:
    """Processes of a process group that are still running (zombies excluded); Linux /proc."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(entry.name))
    return alive


def _stuck_request(port: int) -> socket.socket:
    """A POST whose body never comes: its request stays open until the server gives up on it.

    A full request on another connection answered afterwards shows that the server has read
    this one's headers (both sockets were readable by then) and is waiting for its body.
    """
    sock = socket.create_connection(("127.0.0.1", port))
    sock.sendall(
        b"POST /v1/sweeps HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Content-Length: 100000\r\n\r\n{"
    )
    assert httpx.get(f"http://127.0.0.1:{port}/v1/health", timeout=10).status_code == 200
    return sock


def _still_open(sock: socket.socket) -> bool:
    """The server has neither answered nor closed this connection (yet)."""
    try:
        sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)  # an answer, or b"" when closed
    except BlockingIOError:
        return True  # nothing to read yet: still open
    except OSError:
        return False
    return False


def _exits_within(proc: subprocess.Popen, seconds: float) -> int:
    try:
        return proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        pytest.fail(f"slosh serve still running {seconds:.0f} s after the signal")


def _started(sweep: dict) -> bool:
    return any(sweep[k][s] for k in ("runs", "nominal") for s in ("running", "succeeded", "failed"))


def _queued_sweep(client: httpx.Client, **body) -> str:
    r = client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid(), **body})
    assert r.status_code == 202, r.text
    return r.json()["id"]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("workers", [0, 1], ids=["no-workers", "one-worker"])
def test_sigterm_with_an_open_event_stream_exits_within_grace(tmp_path, workers):
    grace = 5.0
    svc = Service(tmp_path / "slosh.db", workers=workers, SLOSH_SHUTDOWN_GRACE_SECONDS=str(grace)).start()
    try:
        with svc.client() as c:
            # no workers: the sweep stays queued; one worker: runs of a few seconds each
            body = {} if workers == 0 else {"engine": "reference", "scenario": short_scenario(200.0)}
            sweep = _queued_sweep(c, **body)
            with c.stream("GET", f"/v1/sweeps/{sweep}/events", timeout=120) as stream:
                events = _events(stream.iter_lines())
                first = next(events)
                while workers and first["event"] == "progress" and not _started(json.loads(first["data"])):
                    first = next(events)  # with a worker: wait until it is running a run
                assert first["event"] == "progress", first
                svc.proc.send_signal(signal.SIGTERM)
                signalled = time.monotonic()
                rest = list(events)  # the server ends the stream
        assert rest and rest[-1]["event"] == "shutdown", rest
        assert all(e["event"] == "progress" for e in rest[:-1]), rest
        assert _exits_within(svc.proc, grace + MARGIN) == 0
        assert time.monotonic() - signalled <= grace + MARGIN
        assert _group_alive(svc.proc.pid) == []  # no worker left behind
    finally:
        svc.stop()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_workers_stop_at_the_first_signal_not_after_the_requests(tmp_path):
    """The workers are stopped as the signal arrives, while a stuck request still holds uvicorn.

    A run takes about 2 s and the grace period is 10 s: the worker finishes its run and exits
    long before the server lets go of the stuck request (at the grace period), which it
    would not do if the workers were stopped only once uvicorn had finished.
    """
    grace = 10.0
    svc = Service(tmp_path / "slosh.db", workers=1, SLOSH_SHUTDOWN_GRACE_SECONDS=str(grace)).start()
    try:
        with svc.client() as c:
            sweep = _queued_sweep(c, engine="reference", scenario=short_scenario(120.0))
            with c.stream("GET", f"/v1/sweeps/{sweep}/events", timeout=120) as stream:
                for event in _events(stream.iter_lines()):
                    if _started(json.loads(event["data"])):
                        break
        workers = [pid for pid in _group_alive(svc.proc.pid) if pid != svc.proc.pid]
        assert workers, "no worker process found"
        sock = _stuck_request(svc.port)
        svc.proc.send_signal(signal.SIGTERM)
        while any(pid in workers for pid in _group_alive(svc.proc.pid)) and _still_open(sock):
            time.sleep(0.05)
        assert _still_open(sock), "the workers ran until the server let go of its requests"
        assert _exits_within(svc.proc, grace + MARGIN) == 0
        sock.close()
    finally:
        svc.stop()


def test_a_request_that_never_completes_is_cut_off_at_the_grace_period(tmp_path):
    grace = 2.0
    svc = Service(tmp_path / "slosh.db", workers=0, SLOSH_SHUTDOWN_GRACE_SECONDS=str(grace)).start()
    sock = _stuck_request(svc.port)
    try:
        svc.proc.send_signal(signal.SIGTERM)
        assert _exits_within(svc.proc, grace + MARGIN) == 0
    finally:
        sock.close()
        svc.stop()


def test_a_second_sigterm_exits_at_once(tmp_path):
    grace = 120.0  # far beyond the wait below: only the second signal can end it in time
    svc = Service(tmp_path / "slosh.db", workers=0, SLOSH_SHUTDOWN_GRACE_SECONDS=str(grace)).start()
    sock = _stuck_request(svc.port)
    try:
        with svc.client() as c:
            sweep = _queued_sweep(c)
            with c.stream("GET", f"/v1/sweeps/{sweep}/events", timeout=60) as stream:
                events = _events(stream.iter_lines())
                assert next(events)["event"] == "progress"
                svc.proc.send_signal(signal.SIGTERM)
                assert [e["event"] for e in events] == ["shutdown"]  # the first signal is handled
        assert svc.proc.poll() is None  # held up by the stuck request, as it may be for `grace`
        svc.proc.send_signal(signal.SIGTERM)
        assert _exits_within(svc.proc, 2 * MARGIN) == 1  # forced: status 1
    finally:
        sock.close()
        svc.stop()
        if svc.proc is not None and svc.proc.poll() is None:
            os.killpg(svc.proc.pid, signal.SIGKILL)
