"""Real services for the contract tests: `slosh serve` subprocesses on temp SQLite files."""

from __future__ import annotations

import pytest

from tests.service_helpers import Service

API_KEY = "test-key"
MAX_RUNS = 50
MAX_POINTS = 100


@pytest.fixture(scope="package")
def service(tmp_path_factory):
    """API key set, two embedded workers, small limits (so that 413 is cheap to reach)."""
    db = tmp_path_factory.mktemp("api") / "slosh.db"
    svc = Service(
        db,
        workers=2,
        SLOSH_API_KEY=API_KEY,
        SLOSH_MAX_RUNS_PER_SWEEP=str(MAX_RUNS),
        SLOSH_MAX_HISTORY_POINTS=str(MAX_POINTS),
    ).start()
    yield svc
    svc.stop()


@pytest.fixture(scope="package")
def idle(tmp_path_factory):
    """No workers, no API key: queued runs stay queued (for the state-conflict tests)."""
    db = tmp_path_factory.mktemp("idle") / "slosh.db"
    svc = Service(db, workers=0).start()
    yield svc
    svc.stop()


@pytest.fixture
def client(service):
    with service.client(Authorization=f"Bearer {API_KEY}") as c:
        yield c


@pytest.fixture
def anon(service):
    with service.client() as c:
        yield c


@pytest.fixture
def idle_client(idle):
    with idle.client() as c:
        yield c
