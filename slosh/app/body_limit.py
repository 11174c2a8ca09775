"""The largest request body the API reads: `SLOSH_MAX_BODY_BYTES`, enforced before parsing.

Why: a body is read whole into memory and then parsed into Python objects several times its
size (a JSON number becomes a float object, a firing a dict), and only then validated; a
100 MB body was accepted after seconds of work. So the body is refused with a 413 before
any of it is parsed: at once when its Content-Length says it is too large (nothing of it is
read), and, for a body sent without a length (chunked), as soon as the bytes received pass
the limit (no more of it is read).

The default, 4 MB, is some two thousand times the largest body a shipped preset needs
(about 2 kB) and holds a schedule of some 70,000 firings; what a sweep may then make of
its body is bounded separately (`SLOSH_MAX_EXPANSION_VALUES`, slosh.sweeps.grid).
"""

from __future__ import annotations

from fastapi import Request

from slosh.settings import Settings

from .problems import ApiError


def limit_of(request: Request) -> int:
    settings = getattr(request.app.state, "settings", None) if "app" in request.scope else None
    return (settings or Settings()).max_body_bytes


def _too_large(limit: int, what: str) -> ApiError:
    return ApiError(
        413,
        f"the request body is larger than {limit} bytes (SLOSH_MAX_BODY_BYTES): {what}; send a smaller"
        " one (a sweep of many runs is a grid or dispersions over one scenario, not many scenarios)",
        slug="too-large",
        errors=[{"loc": ["body"], "msg": f"more than {limit} bytes"}],
    )


async def read_body(request: Request) -> bytes:
    """The whole body, kept on the request as Starlette keeps it (`request.body()` then
    returns it); a 413 above the limit, before anything of it is parsed."""
    if hasattr(request, "_body"):
        return request._body
    limit = limit_of(request)
    declared = request.headers.get("content-length")
    if declared is not None and declared.strip().isdigit() and int(declared) > limit:
        raise _too_large(limit, f"its Content-Length is {int(declared)}")
    chunks: list[bytes] = []
    received = 0
    async for chunk in request.stream():
        received += len(chunk)
        if received > limit:
            raise _too_large(limit, f"{received} bytes had come when it was cut off")
        chunks.append(chunk)
    request._body = b"".join(chunks)
    return request._body
