"""Idle cost: the CPU two idle workers use, and how often they write, with nothing to do.

Starts `slosh worker` (SLOSH_WORKERS=2, default poll and heartbeat) on a temporary
database, waits until both workers have registered (compiled or loaded the engine),
then measures each worker's CPU time over `--seconds` and counts the database's
writes (its `PRAGMA data_version` seen from outside changes on every other
connection's commit). Prints % of one core per worker.

Compare two versions of the code in one invocation (the machine's speed drifts):

    PYTHONPATH=/path/to/old/checkout .venv/bin/python bench/idle.py; .venv/bin/python bench/idle.py
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    import slosh

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "idle.db"
        env = {k: v for k, v in os.environ.items() if not k.startswith("SLOSH_")}
        env.update(SLOSH_DB=str(db), SLOSH_WORKERS="2", SLOSH_LOG_LEVEL="warning")
        command = [sys.executable, "-m", "slosh.cli", "worker"]
        proc = subprocess.Popen(command, env=env, start_new_session=True)
        try:
            deadline = time.monotonic() + 600  # a first start compiles the engine
            pids: list[int] = []
            while len(pids) < 2:
                assert time.monotonic() < deadline, "the workers did not register"
                time.sleep(0.5)
                if db.exists():
                    try:
                        with sqlite3.connect(db, timeout=5) as conn:
                            pids = [p for (p,) in conn.execute("SELECT pid FROM workers")]
                    except sqlite3.OperationalError:
                        pids = []
            time.sleep(2.0)
            conn = sqlite3.connect(db, timeout=5)
            writes, version = 0, conn.execute("PRAGMA data_version").fetchone()[0]
            before = {p: cpu_seconds(p) for p in pids}
            start = time.monotonic()
            while time.monotonic() - start < args.seconds:
                time.sleep(0.05)
                now = conn.execute("PRAGMA data_version").fetchone()[0]
                writes += now != version
                version = now
            elapsed = time.monotonic() - start
            used = {p: cpu_seconds(p) - before[p] for p in pids}
            conn.close()
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(60)
    print(f"code: {Path(slosh.__file__).parent}")
    for p, u in used.items():
        print(f"  idle worker pid {p}: {100 * u / elapsed:.2f} % of a core over {elapsed:.0f} s")
    print(f"  database commits seen (50 ms resolution): {writes / elapsed:.1f} per s")


if __name__ == "__main__":
    main()
