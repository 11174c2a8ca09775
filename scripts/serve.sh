#!/usr/bin/env bash
# Sets up everything on a fresh clone (virtual environment, package) and starts the sweep service
# (API on SLOSH_HOST:SLOSH_PORT, default 127.0.0.1:8000, plus SLOSH_WORKERS worker processes).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
# pip only when the package's requirements changed since the last install (or it is not there):
# a restart is not an install.
stamp=.venv/.slosh-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] || ! .venv/bin/python -c "import slosh" 2>/dev/null; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -e .
  echo "$want" > "$stamp"
fi
# One compile of the fast engine, in the foreground and said on stderr, before any worker starts:
# the workers then load it from numba's cache instead of each compiling it at once.
if [ "${SLOSH_WORKERS:-1}" != "0" ]; then
  .venv/bin/slosh warm-up
fi
exec .venv/bin/slosh serve "$@"
