"""`slosh serve`: uvicorn and the embedded worker supervisor, stopped together and in bounded time.

Why it is built this way (docs/service.md, "Failure semantics", graceful shutdown):

- On the first SIGTERM/SIGINT three things start at once: uvicorn stops accepting and
  waits for open requests; the app's shutdown flag is set, so every event stream sends
  `event: shutdown` and ends (an open stream used to hold the server up forever); and the
  workers are told to stop from a thread, so they stop taking work now instead of after
  uvicorn has drained.
- uvicorn's wait for open requests is bounded by `SLOSH_SHUTDOWN_GRACE_SECONDS`
  (`timeout_graceful_shutdown`); whatever is still open then is cancelled.
- A second SIGTERM/SIGINT exits at once, without waiting for requests or workers (stock
  uvicorn forces only on a second SIGINT). The workers have had their SIGTERM already and
  stop on their own, releasing their runs.
- The supervisor starts the executor SLOSH_EXECUTOR names: SLOSH_WORKERS local worker
  processes, or one Dask executor process that sends the runs to SLOSH_DASK_SCHEDULER
  (slosh.executors; docs/scale-out.md). Either is stopped the same way.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from types import FrameType

import uvicorn

from slosh.settings import Settings

log = logging.getLogger("slosh.serve")


class Server(uvicorn.Server):
    """uvicorn's server with a hook on the first exit signal and a forced exit on the second."""

    def __init__(self, config: uvicorn.Config, on_first_signal: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_first_signal = on_first_signal

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        first = not self.should_exit
        super().handle_exit(sig, frame)
        if first:
            self._on_first_signal()
        else:
            self.force_exit = True


def _ignore(signum: int, frame: FrameType | None) -> None:
    """A signal handler that does nothing."""


def serve(settings: Settings) -> int:
    """Run the API and its executor (SLOSH_WORKERS workers, or the Dask executor) until
    SIGTERM/SIGINT; the exit status."""
    from slosh.executors.supervisor import Supervisor

    from .factory import create_app

    app = create_app(settings)
    supervisor = Supervisor(settings)
    if settings.executor == "dask":
        log.info("runs are computed on the Dask cluster at %s", settings.dask_scheduler)
    runner = threading.Thread(target=supervisor.run, name="supervisor", daemon=True)
    stopper = threading.Thread(target=supervisor.stop, name="supervisor-stop", daemon=True)

    def stop_workers() -> None:
        """Start `supervisor.stop()` in its thread, once (called from the main thread only:
        the signal handler or the end of `serve`, so there is no race and no lock to hold)."""
        if stopper.ident is None:
            stopper.start()

    def on_first_signal() -> None:
        grace = settings.shutdown_grace_seconds
        log.info("shutting down: event streams end, workers stop, open requests get %.0f s", grace)
        app.state.shutdown.set()
        stop_workers()

    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level.lower(),
        timeout_graceful_shutdown=settings.shutdown_grace_seconds,  # type: ignore[arg-type]
    )
    server = Server(config, on_first_signal)
    # uvicorn re-raises the signals it handled once it has returned: ignore those (with a
    # Python handler, not SIG_IGN, which the worker processes would inherit)...
    signal.signal(signal.SIGTERM, _ignore)
    signal.signal(signal.SIGINT, _ignore)
    runner.start()
    try:
        server.run()
    finally:
        # ...but a signal that arrives while the workers are still stopping forces the exit.
        forced = threading.Event()
        signal.signal(signal.SIGTERM, lambda signum, frame: forced.set())
        signal.signal(signal.SIGINT, lambda signum, frame: forced.set())
        app.state.shutdown.set()
        stop_workers()  # uvicorn may also have ended without a signal (e.g. the port was taken)
        while stopper.is_alive() and not (server.force_exit or forced.is_set()):
            stopper.join(0.1)
    if server.force_exit or forced.is_set():
        log.warning("forced exit: not waiting for the workers (they stop on their own)")
        return 1
    runner.join(timeout=5)
    return 0
