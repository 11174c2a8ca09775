"""The engine tests run against every engine: the reference (solve_ivp) and the fast one."""

from __future__ import annotations

import pytest

ENGINE_NAMES = ("reference", "fast")


@pytest.fixture(scope="module", params=ENGINE_NAMES)
def engine(request) -> str:
    """The engine a physics test runs on; module-scoped so module fixtures can use it."""
    if request.param == "fast":
        from slosh.engine import warm_up

        warm_up()  # compile (or load) outside any timing
    return request.param
