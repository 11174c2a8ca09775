"""Monte Carlo draws: designs, distributions, modes, reproducibility and what a draw changes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from slosh.presets import get_preset
from slosh.sweeps import Grid, GridError, expand
from slosh.sweeps import dispersions as sampling
from slosh.sweeps.dispersion_models import Dispersions, Variable
from slosh.sweeps.verification import chosen_indices, tightened

from ..service_helpers import short_scenario, small_grid


def _dispersions(
    variables: list[dict], design: str = "lhs", samples: int = 50, seed: int = 11
) -> Dispersions:
    return Dispersions.model_validate(
        {"seed": seed, "samples": samples, "design": design, "variables": variables}
    )


UNIFORM = {
    "name": "C_f",
    "path": "tanks.0.friction_coefficient",
    "distribution": {"kind": "uniform", "low": 100, "high": 600},
}
NORMAL = {
    "name": "wx",
    "path": "spacecraft.angular_velocity.0",
    "distribution": {"kind": "normal", "mean": 0, "std": 0.002},
}
ROTATION = {
    "name": "att",
    "path": "spacecraft.attitude",
    "distribution": {"kind": "rotation", "std_deg": 0.5},
}
BALL = {
    "name": "pos",
    "path": "tanks.0.particle.position_normalized",
    "distribution": {"kind": "ball", "x_low": -1, "x_high": 0},
}


def test_lhs_hits_every_stratum_exactly_once_per_variable():
    n = 64
    d = _dispersions([UNIFORM, NORMAL, ROTATION, BALL], samples=n)
    blocks = sampling.design(d)
    for name, block in blocks.items():
        for column in block.T:
            assert sorted(np.floor(column * n).astype(int)) == list(range(n)), name
    # ... and so do the values, through each distribution's CDF
    draws = sampling.draw(d).values
    strata = np.floor((np.array(draws["C_f"]) - 100) / 500 * n).astype(int)
    assert sorted(strata) == list(range(n))
    u = stats.norm(0, 0.002).cdf(draws["wx"])
    assert sorted(np.floor(u * n).astype(int)) == list(range(n))


@pytest.mark.parametrize("design", ["random", "lhs", "sobol", "halton"])
def test_the_same_request_gives_the_same_draws(design):
    a = sampling.draw(_dispersions([UNIFORM, NORMAL, ROTATION], design))
    b = sampling.draw(_dispersions([UNIFORM, NORMAL, ROTATION], design))
    assert a.values == b.values
    c = sampling.draw(_dispersions([UNIFORM, NORMAL, ROTATION], design, seed=12))
    assert c.values["C_f"] != a.values["C_f"]


@pytest.mark.parametrize("design", ["random", "lhs"])
def test_adding_or_reordering_variables_leaves_the_others_draws(design):
    alone = sampling.draw(_dispersions([UNIFORM], design)).values["C_f"]
    more = sampling.draw(_dispersions([NORMAL, ROTATION, UNIFORM], design)).values
    assert more["C_f"] == alone
    assert sampling.draw(_dispersions([NORMAL], design)).values["wx"] == more["wx"]


def test_sobol_columns_are_one_joint_design():
    """Documented: for sobol/halton the columns are dimensions of one sequence, so the
    variable list changes them (this pins the documented behaviour)."""
    alone = sampling.draw(_dispersions([UNIFORM], "sobol", samples=16)).values["C_f"]
    more = sampling.draw(_dispersions([NORMAL, UNIFORM], "sobol", samples=16)).values["C_f"]
    assert alone != more
    u = (np.array(alone) - 100) / 500  # 16 scrambled Sobol points: one in each sixteenth
    assert sorted(np.floor(u * 16).astype(int)) == list(range(16))


def test_distributions_are_scipys_inverse_cdfs():
    n = 400
    variables = [
        {
            "name": "t",
            "path": "x",
            "distribution": {"kind": "truncnorm", "mean": 1, "std": 2, "low": 0, "high": 2},
        },
        {"name": "l", "path": "x", "distribution": {"kind": "lognormal", "median": 300, "sigma": 0.2}},
        {
            "name": "c",
            "path": "x",
            "distribution": {"kind": "choice", "values": ["a", "b"], "weights": [1, 3]},
        },
    ]
    d = _dispersions(variables, samples=n)
    u = sampling.design(d)
    draws = sampling.draw(d).values
    expected_t = stats.truncnorm(-0.5, 0.5, loc=1, scale=2).ppf(u["t"][:, 0])
    assert np.allclose(draws["t"], expected_t, rtol=0, atol=1e-12)
    assert min(draws["t"]) >= 0 and max(draws["t"]) <= 2
    assert np.allclose(draws["l"], stats.lognorm(s=0.2, scale=300).ppf(u["l"][:, 0]), rtol=1e-14)
    assert abs(np.median(draws["l"]) - 300) < 3
    # LHS stratifies the choice's uniform: exactly 1/4 and 3/4 of the draws, to one stratum
    assert abs(draws["c"].count("b") - 300) <= 1


def test_a_ball_is_uniform_by_volume_in_its_slab():
    n = 800
    d = _dispersions([BALL], samples=n)
    points = np.array(sampling.draw(d).values["pos"])
    assert (np.linalg.norm(points, axis=1) <= 1 + 1e-12).all()
    assert (points[:, 0] >= -1).all() and (points[:, 0] <= 0).all()
    # the cap -1 <= x <= -1/2 over the half ball, by volume: (G(-1/2) - G(-1)) / (G(0) - G(-1)),
    # G = x - x^3/3
    share = (-0.5 + 0.125 / 3 + 2 / 3) / (2 / 3)
    assert abs(np.mean(points[:, 0] <= -0.5) - share) <= 1.5 / n  # the x column is stratified


def _variable(doc: dict) -> Variable:
    return Variable.model_validate(doc)


def test_modes_set_add_scale():
    v = {"name": "m", "path": "x", "distribution": {"kind": "uniform", "low": 1, "high": 2}}
    assert sampling.apply(_variable(v), 10.0, 1.5) == 1.5
    assert sampling.apply(_variable({**v, "mode": "add"}), 10.0, 1.5) == 11.5
    assert sampling.apply(_variable({**v, "mode": "scale"}), 10.0, 1.5) == 15.0
    assert sampling.apply(_variable({**v, "mode": "scale"}), [1.0, 2.0, 3.0], 2.0) == [2.0, 4.0, 6.0]
    with pytest.raises(sampling.DrawError):
        sampling.apply(_variable({**v, "mode": "add"}), "text", 1.5)


def test_a_rotation_composes_with_a_dcm_by_its_drawn_angle():
    u, _, vt = np.linalg.svd(np.array(get_preset("apollo-sm-jettison")["scenario"]["spacecraft"]["attitude"]))
    c = u @ vt  # the Apollo DCM, orthonormal to round-off
    rotvec = [0.3, -0.2, 0.4]
    new = np.array(sampling.apply(_variable(ROTATION), c.tolist(), rotvec))
    assert np.abs(new.T @ new - np.eye(3)).max() < 1e-15
    relative = new @ c.T
    assert np.allclose(relative, sampling.rotation_matrix(rotvec), rtol=0, atol=1e-15)
    angle = np.degrees(np.arccos((np.trace(relative) - 1) / 2))
    assert angle == pytest.approx(np.linalg.norm(rotvec), rel=1e-6)  # arccos near 1 keeps ~6 digits
    recorded = sampling.record(_variable(ROTATION), rotvec)
    assert recorded["angle_deg"] == pytest.approx(np.linalg.norm(rotvec), rel=1e-15)
    assert np.allclose(np.array(recorded["axis"]) * recorded["angle_deg"], rotvec)


def test_a_rotated_thruster_tilts_about_its_point_of_application():
    thruster = {"name": "minus_x", "force": [-400.0, 0.0, 0.0], "torque": [5.0, 363.33, 193.33]}
    v = _variable({"name": "mis", "path": "thrusters.0", "distribution": {"kind": "rotation", "std_deg": 1}})
    tilted = sampling.apply(v, thruster, [0.0, 2.0, 1.0])
    f, tau = np.array(thruster["force"]), np.array(thruster["torque"])
    f2, tau2 = np.array(tilted["force"]), np.array(tilted["torque"])
    assert np.linalg.norm(f2) == pytest.approx(400.0, rel=1e-14)
    assert np.degrees(np.arccos(f @ f2 / 400.0**2)) == pytest.approx(np.sqrt(5.0), rel=1e-6)
    point = np.cross(f, tau) / (f @ f)  # where the line of action passes nearest b
    couple = tau2 - np.cross(point, f2)  # the new line still passes through it: what is left is a couple
    assert np.allclose(np.cross(couple, f2), 0.0, atol=1e-9)  # along the new thrust
    assert couple @ f2 / 400.0 == pytest.approx(tau @ f / 400.0, rel=1e-12)  # of the same size


def test_every_cell_gets_the_same_draws_sample_major():
    grid = Grid.model_validate(small_grid(cf=[100.0, 300.0]))  # 4 cells
    d = _dispersions([NORMAL, ROTATION], samples=3)
    e = expand(short_scenario(), grid, include_nominal=False, max_runs=1000, dispersions=d)
    assert [r.index for r in e.runs] == list(range(12))
    cells = 4
    for s in range(3):
        replica = e.runs[s * cells : (s + 1) * cells]
        assert [r.levels for r in replica] == [r.levels for r in e.runs[:cells]]
        assert all(r.sample == replica[0].sample for r in replica)
        assert {r.scenario["spacecraft"]["angular_velocity"][0] for r in replica} == {replica[0].sample["wx"]}
    assert e.runs[0].sample != e.runs[cells].sample


def test_a_variable_that_can_make_an_invalid_scenario_is_refused_naming_it():
    mass = {
        "name": "m_P",
        "path": "tanks.0.particle.mass",
        "distribution": {"kind": "normal", "mean": 8600, "std": 2000},
    }
    with pytest.raises(GridError) as caught:
        expand(
            short_scenario(),
            Grid(),
            include_nominal=False,
            max_runs=100,
            dispersions=_dispersions([UNIFORM, mass]),
        )
    error = caught.value.errors[0]
    assert error["loc"] == ["body", "dispersions", "variables", 1, "distribution"]
    assert "'m_P'" in error["msg"] and "truncnorm" in error["msg"]
    bounded = {
        **mass,
        "distribution": {"kind": "truncnorm", "mean": 8600, "std": 2000, "low": 1000, "high": 16000},
    }
    e = expand(
        short_scenario(), Grid(), include_nominal=False, max_runs=100, dispersions=_dispersions([bounded])
    )
    assert min(r.scenario["tanks"][0]["particle"]["mass"] for r in e.runs) >= 1000


def test_a_draw_that_makes_a_run_invalid_names_the_variable_and_the_sample():
    """Restitution uniform over [0.5, 1.5]: the extremes check finds 1.5 > 1."""
    e = {
        "name": "e",
        "path": "tanks.0.restitution",
        "distribution": {"kind": "uniform", "low": 0.5, "high": 1.5},
    }
    with pytest.raises(GridError) as caught:
        expand(short_scenario(), Grid(), include_nominal=False, max_runs=100, dispersions=_dispersions([e]))
    assert caught.value.errors[0]["loc"] == ["body", "dispersions", "variables", 0, "distribution"]
    assert "restitution" in caught.value.errors[0]["msg"]


def test_too_many_runs_is_a_413_on_samples():
    with pytest.raises(GridError) as caught:
        expand(
            short_scenario(),
            Grid.model_validate(small_grid()),
            include_nominal=False,
            max_runs=100,
            dispersions=_dispersions([UNIFORM], samples=26),
        )
    assert caught.value.status == 413
    assert caught.value.errors[0]["loc"] == ["body", "dispersions", "samples"]


def test_verify_picks_a_seeded_subset_and_tightens_the_solver():
    from slosh.sweeps.dispersion_models import Verify

    v = Verify.model_validate({"fraction": 0.1, "rtol_factor": 0.01, "max_step_factor": 0.25})
    picked = chosen_indices(1260, v, seed=5)
    assert len(picked) == 126 and picked == sorted(set(picked)) and picked == chosen_indices(1260, v, seed=5)
    assert picked != chosen_indices(1260, v, seed=6)
    doc = tightened(short_scenario(), v, "fast")
    assert doc["solver"]["rtol"] == pytest.approx(1e-10) and doc["solver"]["max_step"] == pytest.approx(0.025)


def test_verify_may_tighten_the_step_cap_alone_but_not_nothing():
    """rtol_factor 1 keeps the run's rtol (the step cap's own effect, docs/model.md "Settled
    runs"); with max_step_factor 1 too the re-run would be the run itself, refused at the field."""
    from pydantic import ValidationError

    from slosh.sweeps.dispersion_models import Verify

    v = Verify.model_validate({"fraction": 1, "rtol_factor": 1, "max_step_factor": 0.02})
    doc = tightened(short_scenario(), v, "fast")
    assert doc["solver"]["rtol"] == pytest.approx(1e-8) and doc["solver"]["max_step"] == pytest.approx(0.002)
    with pytest.raises(ValidationError) as refused:
        Verify.model_validate({"fraction": 1, "rtol_factor": 1, "max_step_factor": 1})
    assert [e["loc"] for e in refused.value.errors()] == [("max_step_factor",)]
    with pytest.raises(ValidationError):
        Verify.model_validate({"fraction": 1, "rtol_factor": 1.01})


def test_the_mc_preset_expands_and_validates():
    preset = get_preset("apollo-sm-jettison-mc")
    d = Dispersions.model_validate(preset["dispersions"])
    d = d.model_copy(update={"samples": 4})
    e = expand(
        preset["scenario"],
        Grid.model_validate(preset["grid"]),
        include_nominal=True,
        max_runs=10_000,
        dispersions=d,
    )
    assert len(e.runs) == 6 * 4
    assert {tuple(r.factors.values()) for r in e.runs[:6]} == {
        (s, f) for s in ("original", "revised") for f in "123"
    }
    positions = np.array([r.scenario["tanks"][0]["particle"]["position_normalized"] for r in e.runs])
    assert (positions[:, 0] <= 0).all() and (np.linalg.norm(positions, axis=1) <= 1).all()


def test_a_variable_may_not_disperse_what_the_grid_sets():
    grid = Grid.model_validate(small_grid(cf=[100.0, 600.0]))  # factor C_f sets tanks.0.friction_coefficient
    for variable, loc in (
        ({**UNIFORM, "name": "friction"}, "path"),  # the same path
        (
            {**UNIFORM, "name": "friction", "path": "tanks.-1.friction_coefficient"},
            "path",
        ),  # written otherwise
        ({**UNIFORM, "name": "m", "path": "tanks.0.particle.mass"}, "path"),  # set by the fill levels
        ({**NORMAL, "name": "C_f"}, "name"),  # the name of a factor
    ):
        with pytest.raises(GridError) as caught:
            expand(
                short_scenario(),
                grid,
                include_nominal=False,
                max_runs=1000,
                dispersions=_dispersions([variable]),
            )
        assert caught.value.errors[0]["loc"] == ["body", "dispersions", "variables", 0, loc], variable


def test_no_stream_is_a_per_run_stream_and_names_never_share_one():
    """Per-run randomness would come from SeedSequence(seed, spawn_key=(run_index,))."""
    seed = 9
    per_run = {tuple(np.random.SeedSequence(seed, spawn_key=(i,)).generate_state(4)) for i in range(100)}
    ours = [
        sampling._stream(seed, sampling.DESIGN_STREAM, 0),
        sampling._stream(seed, sampling.VERIFY_STREAM, 0),
        sampling.variable_stream(seed, "C_f"),
    ]
    for rng in ours:
        assert tuple(rng.bit_generator.seed_seq.generate_state(4)) not in per_run
    # two names whose CRC-32 is the same still get their own draws
    a = _dispersions(
        [{**UNIFORM, "name": "plumless"}, {**UNIFORM, "name": "buckeroo", "path": "x"}], "random"
    )
    values = sampling.draw(a).values
    assert values["plumless"] != values["buckeroo"]


def test_huge_choice_weights_are_fine():
    d = _dispersions(
        [
            {
                "name": "c",
                "path": "x",
                "distribution": {"kind": "choice", "values": [1, 2], "weights": [1e308, 1e308]},
            }
        ],
        samples=100,
    )
    assert sampling.draw(d).values["c"].count(1) == 50


@pytest.mark.parametrize(
    ("variable", "english", "si"),
    [
        (
            {"path": "tanks.0.particle.mass", "distribution": {"kind": "normal", "mean": 0, "std": 1}},
            "lbm",
            "kg",
        ),
        (
            {
                "path": "tanks.0.particle.mass",
                "mode": "scale",
                "distribution": {"kind": "uniform", "low": 1, "high": 2},
            },
            None,
            None,
        ),
        ({"path": "spacecraft.attitude", "distribution": {"kind": "rotation", "std_deg": 1}}, "deg", "deg"),
        ({"path": "tanks.0.particle.position_normalized", "distribution": {"kind": "ball"}}, None, None),
        (
            {
                "path": "thrusters.0.force.1",
                "mode": "add",
                "distribution": {"kind": "normal", "mean": 0, "std": 1},
            },
            "lbf",
            "N",
        ),
    ],
)
def test_a_drawn_value_has_the_unit_of_what_it_sets(variable, english, si):
    from slosh.sweeps.dispersion_models import Variable
    from slosh.sweeps.dispersions import variable_unit

    v = Variable.model_validate({"name": "x", **variable})
    assert (variable_unit(v, "english"), variable_unit(v, "si")) == (english, si)
