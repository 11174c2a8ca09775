"""Real services for the contract tests: `slosh serve` subprocesses on temp SQLite files."""

from __future__ import annotations

import shutil

import pytest

from tests.engine.test_relative_motion import _there_and_back
from tests.service_helpers import Service, wait_for

API_KEY = "test-key"
MAX_RUNS = 50
MAX_POINTS = 100
# The there-and-back sweep (fixture there_and_back): F_back x bus mass.
F_BACK = [-1000.0, -500.0, -100.0, 0.0]  # N; the first two bring the bus back before 60 s
MASSES = [1000.0, 2000.0]  # kg
RETROGRADE_BACK = {-1000.0, -500.0}
ONSET = {-1000.0: 20.0, -500.0: 30.0}  # s: 10 s + 10 s * (1000 N / -F_back), either mass


# The two services live for the whole test process, not the package: a process that takes
# whole files (pytest-xdist --dist loadfile) goes in and out of tests/app, and a package
# fixture was stopped and started again (4 s, three processes) at each return.
@pytest.fixture(scope="session")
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


@pytest.fixture(scope="session")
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


@pytest.fixture(scope="session")
def there_and_back(service):
    """A sweep where some runs do come back, which ones known in closed form: a rigid bus
    (no particle, no gravity) pushed out for 10 s, then braked by F_back until 60 s, comes
    back iff F_back < -200 N (tests/app/test_retrograde_paths.py)."""
    scenario = _there_and_back()
    scenario["thrusters"][2]["force"] = [0.0, 0.0, 0.0]  # no side push: motion along x only
    body = {
        "name": "there and back",
        "scenario": scenario,
        "grid": {
            "factors": [
                {"name": "F_back", "path": "thrusters.1.force.0", "values": F_BACK},
                {"name": "mass", "path": "spacecraft.mass", "values": MASSES},
            ]
        },
        "include_nominal": False,
    }
    with service.client(Authorization=f"Bearer {API_KEY}") as c:
        r = c.post("/v1/sweeps", json=body)
        assert r.status_code == 202, r.text
        sweep = wait_for(c, r.json()["id"])
    assert sweep["status"] == "succeeded", sweep
    return sweep


LAUNCH_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium for the dashboard tests (skipped where it cannot start)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as error:
        pytest.skip(f"the Python playwright package is not installed ({error}); pip install -e '.[test]'")
    executable = shutil.which("chromium")
    if executable is None:
        pytest.skip("no `chromium` on PATH (Debian: apt-get install chromium); the browser test cannot run")
    with sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=executable, args=LAUNCH_ARGS, timeout=60_000)
        except Exception as error:
            pytest.skip(f"chromium at {executable} could not be launched: {error}")
        yield b
        b.close()
