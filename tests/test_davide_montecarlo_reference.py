"""The plant's own offline optimum, the reference of a static cast's arrival time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from castopt.core import davide_plant as dp
from castopt.lut.davide_seed import optimum_from_table
from castopt.models.davide import attachment_points
from castopt.models.davide_ocp import DavideMinTime
from castopt.online.davide_plan import TableSeed
from castopt.online.davide_reference import PlantModel, PlantReference
from castopt.problems import load_problem_file
from castopt.sim.davide_montecarlo import markdown_table, summarise

TARGET = np.array([1.5 * math.cos(2.0), 1.5 * math.sin(2.0), 0.1])
ERRORS = np.array([[0.03, -0.02, 0.01], [-0.04, 0.02, 0.0], [0.01, 0.04, -0.03]])


@pytest.fixture(scope="module")
def seed() -> TableSeed:
    return TableSeed(DavideMinTime.from_file(load_problem_file("davide_3d")))


@pytest.fixture(scope="module")
def optimum(seed):
    res = optimum_from_table(seed.solver, seed.table, TARGET).result
    assert res.success, res.message
    return res


@pytest.fixture(scope="module")
def ref(seed) -> PlantReference:
    return PlantReference(seed.solver.geom)


def _attach(alpha, b):
    return np.vstack([np.asarray(a, float) for a in attachment_points(alpha, b)])


def test_plant_model_is_the_plant_the_loop_builds(seed):
    """At any angle: the parameters of davide_loop's plant (plant_params of that angle's points
    and the scenario's errors)."""
    g = seed.solver.geom
    plant = PlantModel.from_errors(g, -0.04, ERRORS, (0.3, -0.2))
    for alpha in (0.0, 1.3, -2.7):
        want = dp.plant_params(_attach(alpha, g.b), g.m, g.g, g.u_max, mass_error=-0.04,
                               attach_error=ERRORS, wind=(0.3, -0.2))
        np.testing.assert_allclose(plant.params(alpha, g), want, rtol=0, atol=1e-15)
    assert plant.mass == pytest.approx(0.96 * g.m, rel=1e-15)


def test_without_model_error_the_plant_optimum_is_the_nominal_one(ref, optimum, seed):
    """The same optimum as the nominal model's (refined by its own SQP) to the reference's
    gain tolerance, never below it (measured: 1.4e-5 s above on TARGET, 2.2e-6 s on the
    other; 1e-11 s when both refinements find the same structure)."""
    plant = PlantModel.from_errors(seed.solver.geom)
    other = np.array([-0.72028189, 1.57812137, 0.16533837])
    res = optimum_from_table(seed.solver, seed.table, other).result
    assert res.success, res.message
    for target, nominal in ((TARGET, optimum), (other, res)):
        r = ref.at_angle(plant, target, nominal.alpha0, nominal.grid.u, nominal.grid.tf)
        assert r.success, r.message
        assert nominal.tf - 1e-9 <= r.tf <= nominal.tf * (1 + ref.gain_tol)
        assert r.defect <= 1e-8 and r.alpha0 == nominal.alpha0


def test_a_heavier_plant_needs_more_time_a_lighter_one_less(ref, optimum, seed):
    """Mass (1 + e) m: about (1 + e / 2) times the time; the refined arcs reach the target at
    rest in the plant they were solved for, and miss it in the nominal plant."""
    g = seed.solver.geom
    out = {}
    for e in (-0.05, 0.05):
        plant = PlantModel.from_errors(g, e)
        r = ref.at_angle(plant, TARGET, optimum.alpha0, optimum.grid.u, optimum.grid.tf)
        assert r.success, r.message
        ratio = r.tf / optimum.tf
        assert abs(ratio - (1 + e / 2)) < 0.01
        assert ref.check(plant, r.refined) <= 1e-8
        assert ref.check(PlantModel.from_errors(g), r.refined) > 1e-3
        out[e] = r.tf
    assert out[-0.05] < optimum.tf < out[0.05]


def test_the_free_angle_is_no_slower_than_the_thrown_one(ref, optimum, seed):
    g = seed.solver.geom
    plant = PlantModel.from_errors(g, 0.03, ERRORS, (0.4, 0.1))
    thrown = optimum.alpha0 + 0.08  # a throw off the optimum's angle
    fixed = ref.at_angle(plant, TARGET, thrown, optimum.grid.u, optimum.grid.tf)
    assert fixed.success, fixed.message
    free = ref.free_angle(plant, TARGET, thrown, fixed.grid, span=0.1, points=3,
                          others=((optimum.alpha0, optimum.grid.u, optimum.grid.tf),))
    assert free.success, free.message
    assert free.tf < fixed.tf - 1e-4  # the thrown angle was not the plant's best
    assert abs(free.alpha0 - thrown) > 1e-3
    seeds = [s["seed"] for s in free.scan]
    assert seeds[0] == "thrown angle" and "given" in seeds and seeds[-1] == "free"
    assert min(s["tf"] for s in free.scan if s["status"] == "success") >= free.grid_tf - 1e-9


def test_a_failed_reference_keeps_its_status(seed, optimum):
    short = PlantReference(seed.solver.geom, max_iter=2)
    plant = PlantModel.from_errors(seed.solver.geom, 0.05)
    r = short.at_angle(plant, TARGET, optimum.alpha0, optimum.grid.u, optimum.grid.tf)
    assert not r.success and r.status.value == "iteration_limit"
    assert math.isnan(r.tf) and "grid solve" in r.message
    free = short.free_angle(plant, TARGET, optimum.alpha0, r.grid)
    assert not free.success and math.isnan(free.tf)


def _row(trial, arrival, ref_tf, status="success"):
    return {"trial": trial, "controller": "closed_loop", "thrown": True, "caught": True,
            "speed": 0.0, "wind_N": 0.0, "miss": 0.001, "arrival": arrival, "nominal_tf": 1.0,
            "reference_tf": 1.0, "compute_s": [1e-4], "compute_cpu_s": [1e-4],
            "throw_decision_s": 1e-3, "real_time_factor": 40.0,
            "real_time_factor_without_vision": 100.0, "real_time_factor_cpu": 40.0,
            "decisions": 10, "failures": 0, "holds": 0, "tensions_ok": True,
            "plant_reference_tf": ref_tf, "plant_reference_status": status,
            "plant_free_tf": ref_tf, "plant_free_status": status}


def test_the_summary_counts_failed_plant_references_without_replacing_them():
    rows = [_row(0, 1.01, 1.0), _row(1, 1.05, 1.0), _row(2, 1.0, math.nan, "not_bang_bang")]
    v = summarise(rows, ("closed_loop",))["closed_loop"]["arrival_vs_plant_reference"]
    assert v["n"] == 2 and v["solved"] == 3
    assert v["statuses"] == {"success": 2, "not_bang_bang": 1}
    assert v["within_2_percent"] == 1
    assert v["ratio_median"] == pytest.approx(1.03) and v["ratio_max"] == pytest.approx(1.05)
    table = markdown_table({"summary": summarise(rows, ("closed_loop",))})
    assert "1.0300 / 1.0500, 1/2" in table and "not_bang_bang 1, success 2" in table
