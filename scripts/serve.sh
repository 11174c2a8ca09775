#!/usr/bin/env bash
# Sets up everything on a fresh clone (virtual environment, package) and starts the sweep service
# (API on SLOSH_HOST:SLOSH_PORT, default 127.0.0.1:8000, plus SLOSH_WORKERS worker processes).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e .
exec .venv/bin/slosh serve "$@"
