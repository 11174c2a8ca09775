"""What a status poll costs the API: server CPU per `GET /v1/sweeps/{id}` on the Apollo study.

Starts `slosh serve` with no workers on a temporary database, POSTs the
`apollo-sm-jettison` preset (1,266 queued runs), polls the sweep 500 times over HTTP and
prints the server's CPU (user + system, from /proc) per poll. Linux only. Run by hand:

    .venv/bin/python bench/status_poll.py [--polls 500] [--root PATH]

`--root` serves another checkout's slosh, to compare two versions in one sitting.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU of the process and its children (the worker-less serve is one)."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    total = 0
    for p in [pid, *map(int, children)]:
        fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--polls", type=int, default=500)
    parser.add_argument("--root", help="a checkout to serve slosh from instead of this one")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        port = _free_port()
        env = {**os.environ, "SLOSH_DB": f"{folder}/s.db", "SLOSH_PORT": str(port), "SLOSH_WORKERS": "0"}
        env["SLOSH_LOG_LEVEL"] = "warning"
        if args.root:
            env["PYTHONPATH"] = args.root + os.pathsep + env.get("PYTHONPATH", "")
        server = subprocess.Popen([sys.executable, "-m", "slosh.cli", "serve"], env=env)
        try:
            client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
            for _ in range(300):
                try:
                    client.get("/v1/health")
                    break
                except httpx.HTTPError:
                    time.sleep(0.1)
            sweep = client.post("/v1/sweeps", json={"preset": "apollo-sm-jettison"}).json()["id"]
            for _ in range(50):  # connections open, caches warm
                client.get(f"/v1/sweeps/{sweep}")
            before = _cpu_seconds(server.pid)
            for _ in range(args.polls):
                client.get(f"/v1/sweeps/{sweep}")
            per_poll = (_cpu_seconds(server.pid) - before) / args.polls
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(timeout=60)
    who = args.root or "this checkout"
    print(f"{who}: server CPU per status poll {1e3 * per_poll:.2f} ms ({args.polls} polls)")


if __name__ == "__main__":
    main()
