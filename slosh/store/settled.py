"""Is a run settled? Its answers at the sweep's solver settings against its verify re-run's.

A sweep's `verify` re-runs grid runs with the solver tightened (slosh.sweeps.verification;
`fraction: 1` re-runs every one). A run is *settled* when the re-run gives the same
retrograde flag and the same contact and separation counts; the closest approach, a
continuous quantity, is reported with its spread |at the sweep's settings - tightened|
rather than compared. docs/model.md, "Settled runs", says what this measures and costs.

The tally is stricter about less: it counts apart only the runs whose *answer*, the
retrograde flag, changed (`unsettled`: in neither retrograde nor not_retrograde, and
unknown in the interval). A run whose event counts moved but whose flag held is reported
unsettled here and counted by its flag there.
"""

from __future__ import annotations

# What must agree for a run to be settled: summary fields compared exactly.
COMPARED_FIELDS = ("retrograde", "contacts", "separations")


def compare(summary: dict | None, tightened: dict | None) -> dict | None:
    """{settled, changed, closest_approach_spread} of a run and its re-run; None unless both have a summary.

    `changed` lists the COMPARED_FIELDS that differ, in that order; the spread is in the
    summary's length unit, null where either run has no closest approach (it never came back
    within its run).
    """
    if summary is None or tightened is None:
        return None
    changed = [name for name in COMPARED_FIELDS if summary.get(name) != tightened.get(name)]
    near, far = summary.get("closest_approach"), tightened.get("closest_approach")
    spread = abs(near - far) if isinstance(near, float | int) and isinstance(far, float | int) else None
    return {"settled": not changed, "changed": changed, "closest_approach_spread": spread}
