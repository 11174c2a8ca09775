"""The retrograde onset at a boundary where the separation speed jumps from positive to negative.

An impulse (an impact, a thruster change) can take sdot below zero with no downward root of
sdot: the onset is then the boundary itself. The engine runs never hit that path, so these
tests drive `relative_motion_summary` with synthetic marks (no engine).
"""

from __future__ import annotations

from slosh.engine._driver import Mark
from slosh.engine._results import relative_motion_summary
from slosh.engine._segment import SDOT_DOWN, SDOT_UP, SPEED_PEAK


def test_a_jump_to_negative_separation_speed_at_a_boundary_is_the_retrograde_onset():
    """sdot jumps from +0.3 to -0.1 at t = 2, recovers (a minimum of d at t = 3) and only crosses
    zero downward at t = 6: the onset is the jump at t = 2, and the closest approach is after it."""
    marks = [
        Mark(0.0, "boundary_post", 1.0, 0.5, 1.0),
        Mark(1.0, SPEED_PEAK, 1.5, 0.6, -1.0),
        Mark(2.0, "boundary_pre", 2.0, 0.3, -1.0),
        Mark(2.0, "boundary_post", 2.0, -0.1, 1.0),
        Mark(3.0, SDOT_UP, 1.95, 0.0, 1.0),
        Mark(4.5, SPEED_PEAK, 2.4, 0.2, -1.0),
        Mark(6.0, SDOT_DOWN, 2.8, 0.0, -1.0),
        Mark(10.0, "end", 2.5, -0.2, -1.0),
    ]
    out = relative_motion_summary(marks, 10.0)
    assert out["retrograde"] is True
    assert out["retrograde_time"] == 2.0
    assert (out["closest_approach"], out["closest_approach_time"]) == (1.95, 3.0)


def test_a_run_that_jumps_into_retrograde_and_stays_there_is_retrograde():
    """With no downward root of sdot at all, the jump at the boundary is the only sign of the onset."""
    marks = [
        Mark(0.0, "boundary_post", 1.0, 0.5, -1.0),
        Mark(2.0, "boundary_pre", 1.8, 0.3, -1.0),
        Mark(2.0, "boundary_post", 1.8, -0.4, -1.0),
        Mark(8.0, "end", 0.9, -0.6, -1.0),
    ]
    out = relative_motion_summary(marks, 8.0)
    assert (out["retrograde"], out["retrograde_time"]) == (True, 2.0)
    assert (out["closest_approach"], out["closest_approach_time"]) == (0.9, 8.0)


def test_a_negative_separation_speed_at_the_start_is_not_an_onset():
    """The first boundary (t = 0) starting with sdot < 0 is not an onset at a jump; a later one is."""
    marks = [
        Mark(0.0, "boundary_post", 1.0, -0.1, 1.0),
        Mark(1.0, SDOT_UP, 0.95, 0.0, 1.0),
        Mark(3.0, "boundary_pre", 1.4, 0.4, -1.0),
        Mark(3.0, "boundary_post", 1.4, -0.2, -1.0),
        Mark(5.0, "end", 1.0, -0.3, -1.0),
    ]
    out = relative_motion_summary(marks, 5.0)
    assert out["retrograde_time"] == 3.0
