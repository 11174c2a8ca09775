"""Dotted scenario paths ("tanks.0.particle.mass"): parse, read, and set copy-on-write."""

from __future__ import annotations

from typing import Any


def parts(path: str) -> list[str | int]:
    """The path's keys, list indices as integers."""
    return [int(p) if p.lstrip("-").isdigit() else p for p in path.split(".")]


# Scenario keys no factor or dispersed variable may set: the unit system gives every other
# number its meaning, so varying it within a sweep would make its runs' numbers (1,000 lbm
# or 1,000 kg) and their tallied statistics (ft beside m) mean different things.
FIXED_KEYS = {"units": "the unit system is one for the whole sweep; submit one sweep per unit system"}


def fixed(keys: list[str | int]) -> str | None:
    """Why no factor or variable may set the element at `keys`, or None if one may."""
    return FIXED_KEYS.get(keys[0]) if keys and isinstance(keys[0], str) else None


def get(doc: Any, keys: list[str | int]) -> Any:
    """The element at `keys` (KeyError, IndexError or TypeError if there is none)."""
    for key in keys:
        doc = doc[key]
    return doc


def set_copy(doc: Any, keys: list[str | int], value: Any) -> Any:
    """A copy of `doc` with `keys` set to `value`; only containers along the path are copied."""
    head, rest = keys[0], keys[1:]
    new = dict(doc) if isinstance(doc, dict) else list(doc)
    new[head] = set_copy(doc[head], rest, value) if rest else value  # type: ignore[index]
    return new


def resolved(doc: Any, keys: list[str | int]) -> list[str | int]:
    """`keys` with negative list indices made positive (`tanks.-1` is `tanks.0` in a
    one-tank scenario), so that two paths to the same element compare equal; keys past
    what `doc` holds are kept as they are."""
    out: list[str | int] = []
    node = doc
    for key in keys:
        if isinstance(key, int) and isinstance(node, list) and -len(node) <= key < 0:
            key = len(node) + key
        out.append(key)
        try:
            node = node[key]  # type: ignore[index]
        except (KeyError, IndexError, TypeError):
            node = None
    return out
