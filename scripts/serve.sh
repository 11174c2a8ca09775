#!/usr/bin/env bash
# Sets up everything on a fresh clone (virtual environment, package) and starts the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e .
exec .venv/bin/slosh run --preset apollo-sm-jettison "$@"
