"""`slosh submit | tally | history` as subprocesses against a real `slosh serve`."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import time

import pytest

from tests.app.conftest import API_KEY
from tests.service_helpers import ROOT, _clean_env, short_scenario, small_grid


def slosh(*args: str, url: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "slosh.cli", *args],
        cwd=ROOT,
        env={**_clean_env(), "SLOSH_URL": url, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def request_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "sweep.json"
    path.write_text(json.dumps({"name": "cli", "scenario": short_scenario(), "grid": small_grid()}))
    return path


@pytest.fixture(scope="module")
def submitted(service, request_file):
    """`slosh submit FILE --wait`: the key from --api-key, the URL from SLOSH_URL."""
    start = time.monotonic()
    done = slosh("submit", str(request_file), "--wait", "--api-key", API_KEY, url=service.url)
    return done, time.monotonic() - start


def test_submit_wait_ends_when_the_sweep_ends(service, submitted, anon):
    done, _ = submitted
    assert done.returncode == 0, done.stderr
    sweep = json.loads(done.stdout)
    assert sweep["status"] == "succeeded"
    assert sweep["runs"]["succeeded"] == 4 and sweep["nominal"]["succeeded"] == 2
    # the server agrees it was over when the command returned
    assert anon.get(f"/v1/sweeps/{sweep['id']}").json()["status"] == "succeeded"
    assert "submitted sweep" in done.stderr
    assert "6/6" in done.stderr  # the progress bar reached the end


def test_submit_without_wait_returns_at_once(service, request_file):
    done = slosh("submit", str(request_file), "--quiet", url=service.url, SLOSH_API_KEY=API_KEY)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] in ("queued", "running", "succeeded")


def test_submit_errors_are_one_line(service, request_file):
    done = slosh("submit", str(request_file), url=service.url)
    assert done.returncode == 1 and "HTTP 401" in done.stderr
    done = slosh("submit", "--preset", "apollo-sm-jettison", "--api-key", API_KEY, url=service.url)
    assert done.returncode == 1 and "HTTP 413" in done.stderr  # this server takes 50 runs at most
    done = slosh("tally", "x", url="http://127.0.0.1:9")
    assert done.returncode == 1 and "cannot reach" in done.stderr


def test_tally(service, submitted):
    sweep = json.loads(submitted[0].stdout)
    done = slosh("tally", sweep["id"], "--by", "fill", "C_f", url=service.url)
    assert done.returncode == 0, done.stderr
    assert "retrograde: 0 of 4 succeeded runs" in done.stdout
    assert "fill \\ C_f (retrograde/runs)" in done.stdout
    assert done.stdout.count("0/1") == 4
    raw = json.loads(slosh("tally", sweep["id"], "--json", url=service.url).stdout)
    assert raw["runs"] == 4 and set(raw["by"]) == {"C_f", "fill"}
    assert "HTTP 422" in slosh("tally", sweep["id"], "--by", "nope", url=service.url).stderr


def test_history_csv(service, submitted, anon):
    sweep = json.loads(submitted[0].stdout)
    run = anon.get(f"/v1/sweeps/{sweep['id']}/runs", params={"page_size": 1}).json()["runs"][0]["id"]
    done = slosh("history", run, "--channels", "separation_distance,hill_r", "--end", "2", url=service.url)
    assert done.returncode == 0, done.stderr
    rows = list(csv.reader(io.StringIO(done.stdout)))
    assert rows[0] == [
        "t [s]",
        "separation_distance [ft]",
        "hill_r_1 [ft]",
        "hill_r_2 [ft]",
        "hill_r_3 [ft]",
    ]
    assert [float(r[0]) for r in rows[1:]] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert "HTTP 422" in slosh("history", run, "--channels", "nope", url=service.url).stderr
