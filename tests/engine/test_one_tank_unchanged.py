"""One tank through the several-tank engine is the run it was before (docs/model.md, "Several tanks").

`data/one_tank_before_several.json` holds what the one-tank engine (before several tanks,
commit c41c629) returned for six cases on the fast engine and five on the reference (the
600-s base case there takes 40 s): every summary field, the step and right-hand-side counts,
every event's time and kind, the number of history samples and every channel at about 50
of them, the last included. The engine today must give the same: the same steps and events, and
every number to 1e-12 relative (measured: identical, bit for bit).

The two Apollo cases have one light contact each (0.16 ms before a release: docs/model.md,
"Light contact"), which changed them by up to 1e-5 relative; they are held instead to
`data/one_tank_light_contact.json`, recorded by this module (`python -m
tests.engine.test_one_tank_unchanged`) when light contacts came, and every other case
to the record from before several tanks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slosh.engine import simulate
from slosh.scenario import Scenario

from . import cases

DATA = Path(__file__).parent / "data"
LIGHT_RECORD = DATA / "one_tank_light_contact.json"
BEFORE = json.loads((DATA / "one_tank_before_several.json").read_text())
# the cases with a light contact, held to their record from when light contacts came
BEFORE |= json.loads(LIGHT_RECORD.read_text())
WITH_LIGHT_CONTACT = ("apollo_60", "apollo_base")
CASES = {
    "isolated_slide": lambda: cases.isolated(duration=30.0, friction=40.0),
    "isolated_bounce": lambda: cases.isolated(duration=30.0, restitution=0.6),
    "thrust_from_rest": lambda: cases.thrust_from_rest(),
    "loop": lambda: cases.loop_the_loop(),
    "apollo_60": lambda: cases.apollo(60.0),
    "apollo_base": lambda: cases.apollo(600.0),
}
NOT_COMPARED = {"wall_time"}


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= 1e-12 * max(abs(a), abs(b))
    return a == b


@pytest.mark.parametrize("key", sorted(BEFORE))
def test_a_one_tank_run_is_the_run_it_was(key):
    name, engine = key.split("/")
    before = BEFORE[key]
    result = simulate(Scenario.model_validate(CASES[name]()), history=True, engine=engine)
    summary = result.summary
    assert (summary["light_contacts"] > 0) == (name in WITH_LIGHT_CONTACT)  # why its record is the one it is
    for field, value in before["summary"].items():
        if field not in NOT_COMPARED:
            assert _close(summary[field], value), (field, summary[field], value)
    events = [(e["t"], e["kind"]) for e in result.history.events]
    assert [kind for _, kind in events] == [kind for _, kind in before["events"]]
    assert all(_close(t, t0) for (t, _), (t0, _) in zip(events, before["events"], strict=True))
    assert result.history.t.size == before["samples"]
    index = before["sampled"]["index"]
    np.testing.assert_allclose(result.history.t[index], before["sampled"]["t"], rtol=1e-12, atol=0)
    for channel, values in before["sampled"]["channels"].items():
        got, expected = result.history.channels[channel][index], np.asarray(values, dtype=float)
        scale = np.nanmax(np.abs(expected)) or 1.0  # (hill_r is NaN without an orbit)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * scale, equal_nan=True)


def _record(key: str) -> dict:
    """What `test_a_one_tank_run_is_the_run_it_was` compares, for the case and engine of `key`."""
    name, engine = key.split("/")
    result = simulate(Scenario.model_validate(CASES[name]()), history=True, engine=engine)
    n = result.history.t.size
    index = sorted({round(x) for x in np.linspace(0, n - 1, 50)} | {n - 1})
    return {
        "summary": {k: v for k, v in result.summary.items() if k not in ("units", "tanks", "wall_time")},
        "events": [[e["t"], e["kind"]] for e in result.history.events],
        "samples": n,
        "sampled": {
            "index": index,
            "t": result.history.t[index].tolist(),
            "channels": {c: np.asarray(v)[index].tolist() for c, v in result.history.channels.items()},
        },
    }


if __name__ == "__main__":  # re-record the light-contact cases (only on purpose: say why in the commit)
    LIGHT_RECORD.write_text(
        json.dumps({key: _record(key) for key in sorted(BEFORE) if key.split("/")[0] in WITH_LIGHT_CONTACT})
    )
