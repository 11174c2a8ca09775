"""What a worker spends per run outside the engine, on the Apollo study.

Submits the `apollo-sm-jettison` preset (histories at its 1 s) to a temporary store in
this process and works the queue with one in-process worker until it is empty, timing:

- each run's whole cost in the worker (claim, begin, compute, store: CPU seconds of this
  process over the runs),
- `simulate` (the engine: model, driver, summary, histories),
- the compiled step loop inside it (`_fast._integrate`),

and prints the per-run medians' sums as CPU ms per run: outside the engine = whole -
simulate. With `--profile N` it profiles the first N runs (cProfile, computed in this
thread rather than the compute thread) and prints the top functions by own time outside
the compiled loop. Run by hand (about 30 s):

    .venv/bin/python bench/worker_cost.py [--runs 400] [--profile 200] [--root PATH]

`--root` imports slosh from another checkout, to compare two versions in one sitting.
"""

from __future__ import annotations

import argparse
import sys


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=400, help="grid runs to work (the study's first ones)")
    parser.add_argument("--profile", type=int, default=0, help="profile this many runs instead of timing")
    parser.add_argument("--root", help="a checkout to import slosh from")
    parser.add_argument("--sort", default="tottime", help="the profile's order (tottime, cumulative)")
    parser.add_argument("--top", type=int, default=30, help="the profile's rows")
    args = parser.parse_args()
    if args.root:
        sys.path.insert(0, args.root)
    import cProfile
    import pstats
    import tempfile
    import time
    from pathlib import Path

    import slosh.engine as engine
    from slosh.app.services import submission
    from slosh.engine import _fast
    from slosh.execution import compute as computing
    from slosh.settings import Settings
    from slosh.sweeps import SweepRequest
    from slosh.worker import process

    engine.warm_up()
    spent = {"simulate": 0.0, "integrate": 0.0}

    def timed(name, function):
        def wrapper(*a, **kw):
            started = time.process_time()
            try:
                return function(*a, **kw)
            finally:
                spent[name] += time.process_time() - started

        return wrapper

    engine.simulate = timed("simulate", engine.simulate)
    _fast._integrate = timed("integrate", _fast._integrate)
    with tempfile.TemporaryDirectory() as folder:
        settings = Settings(db=str(Path(folder) / "slosh.db"), workers=0)
        worker = process.Worker(settings)
        request = SweepRequest.model_validate({"preset": "apollo-sm-jettison"})
        submission.submit_sweep(worker.store, settings, request, None)
        if args.profile:  # in this thread, so that cProfile sees the computation
            worker.process = lambda claim: computing.charge_budget(
                computing.compute(claim, engine.Interrupt()), settings.run_timeout_seconds
            )
        profiler = cProfile.Profile()
        done, started = 0, time.process_time()
        limit = args.profile or args.runs
        while done < limit:
            claims = worker.store.claim(
                worker.id, batch=settings.claim_batch, lease_seconds=60, max_attempts=3
            )
            if not claims:
                break
            claims = claims[: limit - done]  # the rest stays leased, unworked
            worker._hold(claims)
            if args.profile:
                profiler.enable()
            worker.process_batch(claims)
            if args.profile:
                profiler.disable()
            done += len(claims)
        whole = time.process_time() - started
        worker._pool.shutdown()
    per_run = {name: 1e3 * seconds / done for name, seconds in spent.items()}
    outside = 1e3 * whole / done - per_run["simulate"]
    python = per_run["simulate"] - per_run["integrate"]
    print(f"runs={done} whole={1e3 * whole / done:.2f} ms/run CPU  simulate={per_run['simulate']:.2f}"
          f"  compiled loop={per_run['integrate']:.2f}  engine Python={python:.2f}"
          f"  outside the engine={outside:.2f} ms/run")  # fmt: skip
    if args.profile:
        stats = pstats.Stats(profiler)
        stats.sort_stats(args.sort).print_stats(args.top)


if __name__ == "__main__":
    main()
