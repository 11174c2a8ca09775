"""A step non-finite at every size ends a run, in both engines, with NumericalError saying what and when.

The case that once hung the compiled engine for good: the Apollo scenario with its
particle's mass 1e-20 (lbm then; kg here), accepted then and refused by validation now,
so it is set past validation here. Its derivatives overflow to NaN at t = 3.3 s; SciPy's
controller fed NaN shrinks the step until "step size less than spacing", the compiled one
kept its step and retried forever. Both now shrink, and stop at the same step and time.
"""

from __future__ import annotations

import copy
import math
import threading

import pytest

from slosh.engine import Interrupt, NumericalError, simulate
from slosh.execution import compute as process
from slosh.presets import get_preset
from slosh.scenario import Scenario
from slosh.store import Claim
from slosh.store.schema import NUMERICAL, TERMINATIONS


def apollo(**changes) -> Scenario:
    """The Apollo scenario (20 s) in SI units, with `changes` ({dotted path: value}, SI) set
    past validation (model_copy validates nothing, nor does an SI scenario's to_si): values
    that validation would refuse."""
    scenario = Scenario.model_validate(copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"]))
    scenario = scenario.to_si().model_copy(update={"duration": 20.0})
    for path, value in changes.items():
        scenario = _with(scenario, path.split("."), value)
    return scenario


def _with(obj, names: list[str], value):
    """A copy of obj with the value at the path `names` replaced, nothing validated."""
    head, *rest = names
    if isinstance(obj, list):
        index = int(head)
        return [*obj[:index], _with(obj[index], rest, value) if rest else value, *obj[index + 1 :]]
    return obj.model_copy(update={head: _with(getattr(obj, head), rest, value) if rest else value})


CAP = 20.0  # s: far more than these runs take (milliseconds); past it the run had hung


def numerical_error(scenario: Scenario, engine: str) -> NumericalError:
    """The NumericalError the run raises, computed in a thread of its own: a run that
    would hang (as the compiled engine did on this case) fails the test after CAP s,
    stopped by its interrupt, instead of holding the suite."""
    interrupt = Interrupt()
    raised: list[BaseException] = []

    def run() -> None:
        try:
            simulate(scenario, history=False, engine=engine, interrupt=interrupt)
        except BaseException as error:
            raised.append(error)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(CAP)
    interrupt.request("the test's cap")
    thread.join(5.0)
    assert not thread.is_alive(), f"{engine}: still computing {CAP + 5} s in, after its interrupt"
    assert raised and isinstance(raised[0], NumericalError), (engine, raised)
    return raised[0]


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_an_overflowing_run_fails_as_numerical(engine):
    error = numerical_error(apollo(**{"tanks.0.particle.mass": 1e-20}), engine)
    assert 3.0 < error.t < 3.5 and error.steps == 35, (error.t, error.steps)
    assert "became non-finite" in str(error) and "t = 3.31543 s" in str(error)


def test_both_engines_stop_at_the_same_step_and_time():
    scenario = apollo(**{"tanks.0.particle.mass": 1e-20})
    (t_fast, n_fast), (t_ref, n_ref) = (
        (e.t, e.steps) for e in (numerical_error(scenario, engine) for engine in ("fast", "reference"))
    )
    assert n_fast == n_ref and math.isclose(t_fast, t_ref, rel_tol=1e-12)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_non_finite_start_fails_before_any_step(engine):
    error = numerical_error(apollo(**{"spacecraft.angular_velocity": [math.nan, 0.0, 0.0]}), engine)
    assert error.t == 0.0 and error.steps == 0


def test_the_worker_fails_a_numerical_run_with_terminated_by_numerical(monkeypatch):
    """compute() turns NumericalError into a failure the store files under "numerical"."""
    import slosh.engine

    def overflow(*args, **kwargs):
        raise NumericalError("the state", 1.5, 20.0, 7)

    monkeypatch.setattr(slosh.engine, "simulate", overflow)
    claim = Claim(
        run_seq=1, run_id="r-0", attempt=1, scenario=get_preset("apollo-sm-jettison")["scenario"],
        engine="fast", store_history=False,
    )  # fmt: skip
    outcome = process.compute(claim, Interrupt())
    assert outcome.summary is None and outcome.terminated_by == NUMERICAL == "numerical"
    assert outcome.error.startswith("numerical: the state became non-finite")
    assert NUMERICAL in TERMINATIONS  # a run filter the API accepts
