"""`Allow` lists every method a path answers, on `OPTIONS` and on every 405.

Why this exists: the app has one route per (path, method), and Starlette's router answers
a method that no route of a path takes with the 405 of the first route whose path
matches, so its `Allow` named that route's methods only (`GET` for /v1/sweeps/{id},
which also takes DELETE), and OPTIONS was such a 405. Here, in one pure ASGI middleware:

- `OPTIONS` on a path that some route serves is a 204 whose `Allow` lists every method of
  every route of that path, OPTIONS included. No body, no key needed (it tells nothing
  about any data: the same for every installation), and no CORS header, so that a
  browser's preflight is still never approved (docs/service.md, "Security and threat model");
- every 405 (a route's, or a static mount's, which sends none) carries that same `Allow`.

A path no route serves is left alone (404).
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.routing import iter_route_contexts
from fastapi.staticfiles import StaticFiles
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

ORDER = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def allowed_methods(routes: list, scope: Scope) -> list[str]:
    """The methods `routes` (an app's, included routers and mounts resolved the way FastAPI
    resolves them for its OpenAPI document) serve at the scope's path, OPTIONS included when
    any route is there (an empty list when none is), in a fixed order."""
    methods: set[str] = set()
    for context in iter_route_contexts(routes):
        match, _ = context.matches(scope)
        if match is Match.NONE:  # PARTIAL: the path is the route's, the method is not
            continue
        if isinstance(context.original_route, Mount):
            if isinstance(context.original_route.app, StaticFiles):
                methods |= {"GET", "HEAD"}  # what StaticFiles serves; a 405 for anything else
        elif context.methods:
            methods |= context.methods
    if methods:
        methods.add("OPTIONS")
    return sorted(methods, key=lambda m: (ORDER.index(m) if m in ORDER else len(ORDER), m))


class AllowMiddleware:
    """Answers OPTIONS, and puts the path's whole `Allow` on every 405 (see the module doc)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        routes = scope["app"].router.routes  # the app, set by Starlette before any middleware
        if scope["method"] == "OPTIONS":
            methods = allowed_methods(routes, scope)
            if methods:  # no route of this app takes OPTIONS itself
                headers = [(b"allow", ", ".join(methods).encode()), (b"content-length", b"0")]
                await send({"type": "http.response.start", "status": 204, "headers": headers})
                await send({"type": "http.response.body", "body": b""})
                return

        asked = dict(scope)  # routing rewrites the scope's paths (a mount's root_path) in place

        async def send_with_allow(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] == 405:
                methods = allowed_methods(routes, asked)
                if methods:
                    headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"allow"]
                    headers.append((b"allow", ", ".join(methods).encode()))
                    message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_allow)


def install(app: FastAPI) -> None:
    app.add_middleware(AllowMiddleware)
