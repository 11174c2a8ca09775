"""The app's "the server is stopping" flag, which long-lived responses wait on.

Why: uvicorn's graceful shutdown waits for every open connection to finish its
response, and an event stream (routers/events.py) never finishes on its own while its
sweep is queued or running. Without this flag one `curl -N …/events` kept `slosh serve`
alive for as long as the client stayed (forever with no workers). The server sets the
flag the moment the first SIGTERM/SIGINT arrives (slosh/app/server.py); each stream then
sends `event: shutdown` and ends, and the connection closes within one tick.

The flag may be set from a signal handler or any thread; waiters are coroutines on the
server's event loop, woken through `call_soon_threadsafe`.
"""

from __future__ import annotations

import asyncio
import contextlib


class Shutdown:
    """A one-way flag: `set()` from anywhere, `await wait(timeout)` on the event loop."""

    def __init__(self) -> None:
        self._set = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._event: asyncio.Event | None = None

    def is_set(self) -> bool:
        return self._set

    def set(self) -> None:
        """Safe from a signal handler and from other threads."""
        self._set = True
        loop, event = self._loop, self._event
        if loop is not None and event is not None:
            with contextlib.suppress(RuntimeError):  # that loop is closed already
                loop.call_soon_threadsafe(event.set)

    def _bound_event(self) -> asyncio.Event:
        """The event of the running loop (tests run one loop per request; a server, one)."""
        loop = asyncio.get_running_loop()
        if self._event is None or self._loop is not loop:
            self._loop, self._event = loop, asyncio.Event()
        if self._set:  # set before this loop's event existed, or while it was being made
            self._event.set()
        return self._event

    async def wait(self, timeout: float) -> bool:
        """Sleep up to `timeout` seconds; True (at once) when the server is stopping."""
        event = self._bound_event()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(event.wait(), timeout)
        return event.is_set()
