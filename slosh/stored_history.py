"""A run's history as stored and read back: the one type the store writes and plots draw.

It lives apart from both so that neither imports the other: `slosh.store.blobs` encodes and
decodes it, `slosh.plots` and the API's exports read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class StoredHistory:
    """A decoded history: sample times, named channels, units and events."""

    t: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
