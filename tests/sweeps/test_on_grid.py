"""on_grid: the samples of a history on its output grid, each grid time once (issue 23)."""

from __future__ import annotations

import numpy as np

from slosh.sweeps.history import on_grid


def test_on_grid_keeps_each_multiple_once_and_never_puts_a_repeat_back():
    t = np.array([0.0, 1.0, 2.0, 2.0])  # a run ending with an event at a grid time
    assert on_grid(t, 1.0).tolist() == [True, True, True, False]
    assert on_grid(np.array([0.0, 1.0, 2.0, 2.5]), 1.0).tolist() == [True, True, True, True]  # off-grid last
    assert on_grid(np.array([0.0, 1.0, 1.5, 2.0, 2.0]), 1.0, keep_last=False).tolist() == [
        True,
        True,
        False,
        True,
        False,
    ]
