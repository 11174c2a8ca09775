"""What compiling the fast engine costs, function by function, and what loading it costs.

Compiles the fast engine in a fresh process with numba's cache pointed at an empty
folder, and prints the wall and CPU time of the whole `warm_up()`, then each compiled
function's own compile time (its time minus that of the compilations nested in it), the
largest first. A second fresh process then loads the same cache: the figure a worker pays
on every later start. Run by hand (about two minutes on two cores):

    .venv/bin/python bench/compile.py [--top 25] [--root PATH]

`--root` puts another checkout first on the import path, to compare two versions of the
code in one sitting.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap

_CHILD = textwrap.dedent(
    """
    import json, sys, time
    from collections import defaultdict
    from numba.core import event

    own = defaultdict(float)
    stack = []

    class Timer(event.Listener):
        def on_start(self, ev):
            stack.append([ev.data["dispatcher"].py_func.__qualname__, time.perf_counter(), 0.0])

        def on_end(self, ev):
            name, started, nested = stack.pop()
            spent = time.perf_counter() - started
            own[name] += spent - nested
            if stack:
                stack[-1][2] += spent

    with event.install_listener("numba:compile", Timer()):
        wall, cpu = time.perf_counter(), time.process_time()
        import slosh.engine as engine
        engine.warm_up()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    json.dump({"wall": wall, "cpu": cpu, "compilations": engine.fast_engine_compilations(),
               "own": own}, sys.stdout)
    """
)


def _fresh_process(root: str | None, cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    if root:
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def _folder_bytes(path: str) -> tuple[int, int]:
    files = [os.path.join(d, f) for d, _, names in os.walk(path) for f in names]
    return len(files), sum(os.path.getsize(f) for f in files)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--top", type=int, default=25, help="how many functions to list")
    parser.add_argument("--root", help="a checkout to import slosh from instead of this one")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="slosh-numba-") as cache_dir:
        cold = _fresh_process(args.root, cache_dir)
        files, size = _folder_bytes(cache_dir)
        warm = _fresh_process(args.root, cache_dir)
    print(f"compile: {cold['wall']:.1f} s wall, {cold['cpu']:.1f} CPU-s, {cold['compilations']} compilations")
    print(f"cache:   {files} files, {size / 1e6:.1f} MB")
    print(f"load:    {warm['wall']:.2f} s wall, {warm['cpu']:.2f} CPU-s, {warm['compilations']} compilations")
    print("own compile time (wall s), largest first:")
    for name, seconds in sorted(cold["own"].items(), key=lambda item: -item[1])[: args.top]:
        print(f"  {seconds:7.2f}  {name}")


if __name__ == "__main__":
    main()
