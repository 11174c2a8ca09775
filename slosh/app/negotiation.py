"""Content negotiation, once for every route that offers more than one format (RFC 9110, 12.5.1).

A route has a default format (JSON for tables and histories, PNG for plots) and the others it
offers (CSV and Parquet, SVG). An `Accept` header picks another only where its q is above the
default's, or equal and named more specifically; q=0 refuses a format, so a refused one is never
picked, and a header that names nothing offered (a browser's `*/*`) keeps the default.
"""

from __future__ import annotations


def media_ranges(accept: str) -> list[tuple[str, float]]:
    """The (media range, q) pairs of an Accept header; a malformed q counts as 0."""
    out = []
    for part in accept.split(","):
        media, *params = (p.strip() for p in part.split(";"))
        q = 1.0
        for param in params:
            key, _, value = param.partition("=")
            if key.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        if media:
            out.append((media.lower(), q))
    return out


def preference(media_type: str, ranges: list[tuple[str, float]]) -> tuple[float, int]:
    """(q, specificity) of the most specific range that matches `media_type`: 2 for the type
    itself, 1 for `type/*`, 0 for `*/*`; (0, -1) for none."""
    kind = media_type.split("/")[0]
    best = (0.0, -1)
    for media, q in ranges:
        rank = 2 if media == media_type else 1 if media == f"{kind}/*" else 0 if media == "*/*" else -1
        if rank > best[1]:
            best = (q, rank)
    return best


def negotiated(accept: str, default: str, offered: tuple[str, ...]) -> str | None:
    """The one of `offered` that `accept` prefers to `default`, or None for the default
    (`text/csv, */*;q=0.8` is CSV over JSON; `text/csv, application/json` JSON;
    `image/svg+xml;q=0` PNG)."""
    if not accept.strip():
        return None
    ranges = media_ranges(accept)
    best, chosen = preference(default, ranges), None
    for media_type in offered:
        pref = preference(media_type, ranges)
        if pref[0] > 0 and pref > best:
            best, chosen = pref, media_type
    return chosen
