#!/usr/bin/env bash
# Sets up everything on a fresh clone (virtual environment, package, test tools, the Dask
# executor's `distributed` for tests/executors) and runs the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test,dask]'
.venv/bin/ruff check .
exec .venv/bin/python -m pytest "$@"
