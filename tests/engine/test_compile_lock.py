"""One compile of the fast engine per machine: a process that would compile into numba's
cache waits while another holds the cache folder's lock, then loads what it cached."""

from __future__ import annotations

import threading
import time

import slosh.engine as engine
from slosh.engine import _fast


def test_a_second_compile_waits_for_the_first(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "fast_engine_state", lambda: "cold")
    monkeypatch.setattr(_fast, "_CACHE", True)
    monkeypatch.setattr(_fast._integrate._cache, "_cache_path", str(tmp_path))
    first_in, first_may_leave, second_in = threading.Event(), threading.Event(), threading.Event()
    order = []

    def first() -> None:
        with engine._one_compile_per_machine():
            first_in.set()
            first_may_leave.wait(30)
            order.append("first leaves")

    def second() -> None:
        first_in.wait(30)
        with engine._one_compile_per_machine():  # a second open file: flock excludes it
            order.append("second enters")
            second_in.set()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for thread in threads:
        thread.start()
    assert first_in.wait(30)
    time.sleep(0.3)  # time for the second to reach the lock; slower only makes the test weaker
    assert not second_in.is_set(), "the second compile did not wait for the first"
    first_may_leave.set()
    for thread in threads:
        thread.join(30)
    assert order == ["first leaves", "second enters"]
    assert (tmp_path / engine.COMPILE_LOCK_NAME).exists()


def test_a_warm_cache_takes_no_lock(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "fast_engine_state", lambda: "cached")
    monkeypatch.setattr(_fast, "_CACHE", True)
    monkeypatch.setattr(_fast._integrate._cache, "_cache_path", str(tmp_path))
    with engine._one_compile_per_machine():
        pass
    assert not (tmp_path / engine.COMPILE_LOCK_NAME).exists()


def test_a_lock_not_had_in_time_compiles_anyway(tmp_path, monkeypatch):
    """A holder stopped but not dead (Ctrl-Z on `slosh warm-up`) cannot keep workers from starting."""
    import fcntl

    monkeypatch.setattr(engine, "fast_engine_state", lambda: "cold")
    monkeypatch.setattr(_fast, "_CACHE", True)
    monkeypatch.setattr(_fast._integrate._cache, "_cache_path", str(tmp_path))
    monkeypatch.setattr(engine, "COMPILE_LOCK_WAIT_SECONDS", 0.5)
    with open(tmp_path / engine.COMPILE_LOCK_NAME, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        started = time.monotonic()
        with engine._one_compile_per_machine():
            waited = time.monotonic() - started
    assert 0.5 <= waited < 30, waited


def test_a_waiter_that_finds_the_cache_warm_lets_the_lock_go(tmp_path, monkeypatch):
    states = iter(["cold", "cached"])  # cold when it asked, compiled by the holder once it had waited
    monkeypatch.setattr(engine, "fast_engine_state", lambda: next(states))
    monkeypatch.setattr(_fast, "_CACHE", True)
    monkeypatch.setattr(_fast._integrate._cache, "_cache_path", str(tmp_path))
    with engine._one_compile_per_machine():
        import fcntl

        with open(tmp_path / engine.COMPILE_LOCK_NAME, "a") as other:
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free: this process holds nothing
