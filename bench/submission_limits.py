"""Time and peak memory of the API process for the submissions of issue 21, before and after.

Each case posts one body to an app in a fresh process (slosh.app.factory.create_app over
httpx's ASGI transport, no workers) and reports the answer, the POST's wall time, the
process's RSS before it (the body built, the app made) and its peak RSS (MB); a case still
running after --timeout seconds, or past --rss-cap MB, is killed and reported as such.
Cases:

- pulses: a 20,000-firing schedule times a 2,000-run grid (C_f), history "summary" (1.1 MB);
- padded: a one-run sweep padded with whitespace to 100 MB;
- accepted: a 2,000-firing schedule times a 400-run grid, which both versions accept.

    python bench/submission_limits.py                      # this tree only
    git archive HEAD~3 slosh | tar -x -C /tmp/before        # an older slosh package ...
    python bench/submission_limits.py --before /tmp/before  # ... beside this tree's
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("pulses", "padded", "accepted")


def body(case: str) -> bytes:
    from tests.service_helpers import short_scenario

    def with_pulses(n: int, runs: int) -> dict:
        scenario = short_scenario(200.0)
        scenario["schedule"] = [
            {"thruster": "roll", "on": round(0.01 * i, 2), "off": round(0.01 * i + 0.005, 3)}
            for i in range(n)
        ]
        values = [100.0 + 0.25 * i for i in range(runs)]
        grid = {"factors": [{"name": "C_f", "path": "tanks.0.friction_coefficient", "values": values}]}
        return {"scenario": scenario, "grid": grid, "history": "summary"}

    if case == "pulses":
        return json.dumps(with_pulses(20_000, 2_000)).encode()
    if case == "accepted":
        return json.dumps(with_pulses(2_000, 400)).encode()
    small = json.dumps({"scenario": short_scenario(), "history": "summary"}).encode()
    return small[:-1] + b" " * (100_000_000 - len(small)) + b"}"


def child(case: str) -> None:
    """One POST in this process; prints one JSON line."""
    import resource

    from slosh.app.factory import create_app
    from slosh.settings import Settings
    from tests.service_helpers import InProcess

    data = body(case)
    with tempfile.TemporaryDirectory() as tmp:
        api = InProcess(create_app(Settings(db=str(Path(tmp) / "slosh.db"), workers=0)))
        api.get("/v1/presets")  # imports and first request out of the timing
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        start = time.perf_counter()
        r = api.post("/v1/sweeps", content=data, headers={"Content-Type": "application/json"})
        elapsed = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    detail = r.json().get("detail", "") if r.status_code >= 400 else f"{r.json()['runs']['total']} runs"
    print(
        json.dumps(
            {
                "status": r.status_code,
                "seconds": elapsed,
                "peak_mb": peak,
                "before_mb": before,
                "bytes": len(data),
                "detail": detail[:150],
            }
        )
    )


def run(case: str, source: Path, timeout: float, rss_cap_mb: float) -> dict:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(dict.fromkeys([str(source), str(ROOT)])),
        "SLOSH_LOG_LEVEL": "warning",
    }
    env = {k: v for k, v in env.items() if not k.startswith("SLOSH_") or k == "SLOSH_LOG_LEVEL"}
    proc = subprocess.Popen(
        [sys.executable, __file__, "--child", case],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    start, peak, killed = time.monotonic(), 0.0, None
    while proc.poll() is None:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
            line = next(x for x in status.splitlines() if x.startswith("VmRSS"))
            rss = int(line.split()[1]) / 1024
            peak = max(peak, rss)
        except (OSError, StopIteration):
            pass
        if time.monotonic() - start > timeout or peak > rss_cap_mb:
            killed = "timeout" if time.monotonic() - start > timeout else "rss cap"
            proc.kill()
            break
        time.sleep(0.1)
    out, _ = proc.communicate()
    if killed:
        return {
            "status": f"killed ({killed})",
            "seconds": time.monotonic() - start,
            "peak_mb": peak,
            "before_mb": float("nan"),
            "detail": "still expanding",
        }
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", choices=CASES)
    parser.add_argument("--before", type=Path, help="a directory holding an older slosh package")
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=CASES)
    parser.add_argument("--timeout", type=float, default=90.0)
    parser.add_argument("--rss-cap", type=float, default=4000.0, help="MB")
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return
    versions = ([("before", args.before)] if args.before else []) + [("after", ROOT)]
    print(f"{'case':9} {'version':7} {'answer':18} {'POST s':>8} {'RSS before':>10} {'peak RSS':>9}  detail")
    for case in args.cases:
        for name, source in versions:
            r = run(case, source, args.timeout, args.rss_cap)
            row = f"{case:9} {name:7} {r['status']!s:18} {r['seconds']:8.2f}"
            print(f"{row} {r['before_mb']:10.0f} {r['peak_mb']:9.0f}  {r['detail']}", flush=True)


if __name__ == "__main__":
    main()
