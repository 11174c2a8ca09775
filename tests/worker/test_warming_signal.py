"""A stop signal that lands while a worker readies the engine stops it before it claims.

numba loads its cache through llvmlite, which calls back into Python from C (ctypes). A
signal handler that runs inside such a callback cannot leave by raising: ctypes prints
"Exception ignored" and the load goes on. The worker used to lose the signal there and
then wait for work until its supervisor's SIGKILL, a grace period later (seen as
"worker pid ... did not stop; killing it" when a service was stopped just after start).
"""

from __future__ import annotations

import ctypes
import signal
import sys
import threading

import pytest

import slosh.engine
from slosh.app.factory import create_app
from slosh.settings import Settings
from slosh.worker.process import Worker
from tests.service_helpers import InProcess, db_rows, short_scenario

CALLBACK = ctypes.CFUNCTYPE(None)


def test_a_signal_inside_a_ctypes_callback_while_warming_stops_the_worker(tmp_path, monkeypatch):
    db = tmp_path / "slosh.db"
    settings = Settings(db=str(db), workers=0, poll_seconds=0.01)
    posted = InProcess(create_app(settings), db).post("/v1/sweeps", json={"scenario": short_scenario()})
    assert posted.status_code == 202, posted.text
    worker = Worker(settings)

    def warm_up_hit_by_a_signal() -> float:
        assert worker._warming
        CALLBACK(lambda: worker._on_term(signal.SIGTERM, None))()  # its SystemExit is swallowed
        return 0.0

    monkeypatch.setattr(slosh.engine, "warm_up", warm_up_hit_by_a_signal)
    swallowed: list = []
    monkeypatch.setattr(sys, "unraisablehook", swallowed.append)
    answer: list[int] = []
    loop = threading.Thread(target=lambda: answer.append(worker.run()), daemon=True)
    loop.start()
    try:
        loop.join(10)
        assert not loop.is_alive(), "the worker lost the signal and waits for work"
    finally:
        worker._stop_now()  # a worker that lost it must not go on computing in the test process
        loop.join(30)
    assert answer == [0]
    assert [s.exc_type for s in swallowed] == [SystemExit]  # the circumstance: its exit was lost
    assert db_rows(db, "SELECT id FROM workers") == []  # unregistered on the way out
    assert db_rows(db, "SELECT status, tries FROM runs") == [("queued", 0)] * 2  # nothing claimed


def test_a_signal_right_after_the_warming_registration_unregisters_the_worker(tmp_path, monkeypatch):
    """The signal lands as the worker has just said it is warming (before the engine load):
    it exits at once, and /v1/health does not go on listing a worker that is gone."""
    db = tmp_path / "slosh.db"
    worker = Worker(Settings(db=str(db), workers=0))
    register = worker.store.register_worker

    def register_then_signal(*args, **kwargs) -> None:
        register(*args, **kwargs)
        worker._on_term(signal.SIGTERM, None)  # raises SystemExit: the worker is warming

    monkeypatch.setattr(worker.store, "register_worker", register_then_signal)
    with pytest.raises(SystemExit):
        worker.run()
    assert db_rows(db, "SELECT id FROM workers") == []
