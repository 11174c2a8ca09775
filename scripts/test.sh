#!/usr/bin/env bash
# Sets up everything on a fresh clone (virtual environment, package, test tools, the Dask
# executor's `distributed` for tests/executors) and runs the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test,dask]'
.venv/bin/ruff check .
# One compile of the fast engine into numba's cache (or its load from it), said on stderr,
# before the tests, as serve.sh does: the test processes then load it (a fresh clone's
# compile is about 50 s of CPU that is set-up, not a test).
.venv/bin/slosh warm-up
# Two test processes, each taking whole files (module and package fixtures stay together):
# most of the suite's time is spent waiting on the services and workers it starts, so two
# halve it even on two cores. SLOSH_TEST_PROCESSES=0 runs it in this process.
exec .venv/bin/python -m pytest -n "${SLOSH_TEST_PROCESSES:-2}" --dist loadfile "$@"
