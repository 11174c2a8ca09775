"""Response headers every answer carries (docs/service.md, "Security and threat model").

`X-Content-Type-Options: nosniff` on every response (JSON, problem documents, CSV,
plots, the event stream, the dashboard and its static files): a browser must take each
body for the media type it is sent as, never guess. Without it, a response whose bytes
look like HTML or script (a sweep name, a scenario string echoed back) could be run as
such by a browser that sniffs. A pure ASGI middleware, so that it also covers what is not
a route (the /static mount, 404 and 405 answers) and streams (it never buffers a body).
Problem documents set the header themselves too: a 500 is written outside this middleware.
"""

from __future__ import annotations

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

NOSNIFF = (b"x-content-type-options", b"nosniff")


class NoSniffMiddleware:
    """Adds `X-Content-Type-Options: nosniff` to every HTTP response that lacks it."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_header(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                if all(name.lower() != NOSNIFF[0] for name, _ in headers):
                    headers.append(NOSNIFF)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_header)


def install(app: FastAPI) -> None:
    app.add_middleware(NoSniffMiddleware)
