"""Every accepted scenario finishes, fails with a named error, or stops at its budget.

Property-based (hypothesis): scenarios drawn across the accepted ranges, extremes
included (tests/engine/extremes.py), through both engines, each stopped by its
interrupt after CAP seconds and required to end within the worker's own grace
(STOP_GRACE_SECONDS: a worker whose run takes longer is replaced). A draw validation
refuses is not counted (`assume`: hypothesis draws until EXAMPLES are accepted);
refusing is an allowed answer, its 422 tested with the bounds (tests/scenario).
bench/accepted_extremes.py runs many more and tallies them. (What validation refuses
never reaches the engine here: the compiled engine's own NaN hang is guarded, past
validation, by tests/engine/test_non_finite.py.)
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, assume, given, settings

from slosh.execution.compute import STOP_GRACE_SECONDS
from tests.engine.extremes import ENDINGS, drawn_scenarios, run_capped, validate

CAP = 0.5  # s of computing before the interrupt
GRACE = STOP_GRACE_SECONDS  # s the run has to stop after it (the engines stop within a step)
EXAMPLES = 40


@pytest.fixture(scope="module")
def fast_engine():
    from slosh.engine import warm_up

    warm_up()


@pytest.mark.usefixtures("fast_engine")
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,  # the same draws on every run of the suite
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(drawn=drawn_scenarios())
def test_every_accepted_draw_ends_on_both_engines(drawn):
    scenario_dict, changes = drawn
    scenario = validate(scenario_dict)
    assume(scenario is not None)  # refused at validation, with a named field: an allowed answer
    for engine in ("fast", "reference"):
        ended = run_capped(scenario, engine, CAP, GRACE)
        assert ended.outcome in ENDINGS, (engine, changes, ended)
