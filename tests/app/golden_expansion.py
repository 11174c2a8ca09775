"""Sweep bodies whose stored runs tests/app/test_submission_limits.py compares with digests
taken from the expansion as it was before it streamed into the store (all runs built in
memory, then inserted): every row's id, role, index, factors, levels, scenario and sample,
in insertion order. `python -m tests.app.golden_expansion` prints the digests of this tree."""

from __future__ import annotations

import copy
import hashlib
import json
import sqlite3
import tempfile
from pathlib import Path

from tests.service_helpers import short_scenario, small_grid


def bodies() -> dict[str, dict]:
    """A grid with nominal runs; a grid whose nominal runs are all distinct (a mass factor);
    a Monte Carlo sweep in two cells with a rotation, a ball and a verify share."""
    masses = copy.deepcopy(small_grid())
    masses["factors"].append({"name": "mass", "path": "spacecraft.mass", "values": [10650.0, 11000.0]})
    return {
        "grid": {"scenario": short_scenario(), "grid": small_grid()},
        "distinct_nominal": {"scenario": short_scenario(), "grid": masses, "history": "summary"},
        "monte_carlo": {
            "scenario": short_scenario(),
            "grid": small_grid(cf=[200.0]),
            "dispersions": {
                "seed": 7,
                "samples": 3,
                "design": "lhs",
                "variables": [
                    {
                        "name": "position",
                        "path": "tanks.0.particle.position_normalized",
                        "distribution": {"kind": "ball", "x_low": -1.0, "x_high": 0.0},
                    },
                    {
                        "name": "tilt",
                        "path": "thrusters.0",
                        "distribution": {"kind": "rotation", "std_deg": 0.5},
                    },
                    {
                        "name": "rate_x",
                        "path": "spacecraft.angular_velocity.0",
                        "distribution": {"kind": "uniform", "low": -0.001, "high": 0.001},
                    },
                ],
            },
            "verify": {"fraction": 0.5},
        },
    }


def stored_digest(db: Path, sweep_id: str) -> tuple[int, str]:
    """(rows, sha256 of the sweep's run rows in insertion order, the sweep id left out)."""
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT r.id, r.nominal, r.idx, r.factors, r.levels, r.scenario, r.sample FROM runs r"
            " JOIN sweeps s ON s.seq = r.sweep_seq WHERE s.id = ? ORDER BY r.seq",
            (sweep_id,),
        ).fetchall()
    canon = [[row[0].removeprefix(sweep_id), *row[1:]] for row in rows]
    return len(rows), hashlib.sha256(json.dumps(canon).encode()).hexdigest()


def main() -> None:
    from slosh.app.factory import create_app
    from slosh.settings import Settings
    from tests.service_helpers import InProcess

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "slosh.db"
        api = InProcess(create_app(Settings(db=str(db), workers=0)), db)
        for name, body in bodies().items():
            r = api.post("/v1/sweeps", json=body)
            assert r.status_code == 202, r.text
            print(f"{name!r}: {stored_digest(db, r.json()['id'])},")


if __name__ == "__main__":
    main()
