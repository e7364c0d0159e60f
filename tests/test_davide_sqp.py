"""The active-set SQP of the DAVIDE grid and switching-time problems, and the table seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from castopt.core.davide_sqp import program_end
from castopt.errors import TableError
from castopt.lut.davide_seed import check_compatible, optimum_from_table
from castopt.lut.spec import SPEC_DIR
from castopt.lut.table import LookupTable
from castopt.models.davide import DavideGeometry
from castopt.models.davide_ocp import DavideMinTime, SolverSettings
from castopt.problems import load_problem_file

ALPHA = 5.4
TARGETS = (np.array([1.6, 0.0, 0.0]), np.array([1.62, 0.0, 0.0]))


@pytest.fixture(scope="module")
def solvers():
    geom = DavideGeometry(g=0.0)
    sqp = DavideMinTime(geom, SolverSettings(method="sqp"))
    ipopt = DavideMinTime(geom, SolverSettings(method="ipopt", tol=1e-12))
    first = ipopt.solve_fixed(TARGETS[0], ALPHA)
    assert first.success
    return sqp, ipopt, first


@pytest.fixture(scope="module")
def table():
    return LookupTable.load(SPEC_DIR / "davide.h5")


def _program(solver, free_alpha):
    return solver.sqp.grid_program(free_alpha)


def test_end_state_jacobian_matches_finite_differences(solvers):
    sqp, _, first = solvers
    g = sqp.geom
    prog = _program(sqp, True)
    z = np.r_[first.u.ravel(), first.tf, ALPHA]
    J = np.zeros((6, z.size))
    dummy = np.zeros((6, z.size))

    def end(zz, want, out):
        return program_end(zz, prog.dur_var, prog.dur_w, prog.u_var, prog.u_fix, prog.substeps,
                           prog.alpha_var, 0.0, g.b, g.r, g.omega0, g.m, g.g, np.zeros(6),
                           False, out, want)

    end(z, True, J)
    fd = np.zeros_like(J)
    for j in range(z.size):
        e = 1e-6 * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += e
        zm[j] -= e
        fd[:, j] = (end(zp, False, dummy) - end(zm, False, dummy)) / (2 * e)
    assert np.max(np.abs(J - fd)) < 1e-7 * max(1.0, np.max(np.abs(J)))


def test_warm_grid_solve_equals_the_tight_ipopt_optimum(solvers):
    sqp, ipopt, first = solvers
    ref = ipopt.solve_fixed(TARGETS[1], ALPHA, warm=first)
    sol = sqp.solve_fixed(TARGETS[1], ALPHA, warm=first)
    assert ref.success and sol.success
    assert sol.method.startswith("active_set_sqp")
    assert abs(sol.tf - ref.tf) < 1e-9
    assert np.all(sol.u >= 0.0) and np.all(sol.u <= sqp.geom.u_max)
    assert np.max(np.abs(sol.x[-1] - np.r_[TARGETS[1], 0, 0, 0])) < 1e-9


def test_free_angle_solve_equals_ipopt(solvers):
    sqp, ipopt, first = solvers
    ref = ipopt.solve_free(TARGETS[1], first)
    sol = sqp.solve_free(TARGETS[1], first)
    assert ref.success and sol.success and sol.method.startswith("active_set_sqp")
    assert abs(sol.tf - ref.tf) < 1e-8
    assert abs(sol.statics["alpha0"] - ref.statics["alpha0"]) < 1e-6


def test_replanning_from_a_measured_state_reaches_the_target(solvers):
    sqp, _, first = solvers
    k = 10  # a quarter of the flight in: plan the rest from the state there
    x_mid = first.x[k]
    rest = first.tf - first.t[k]
    new_target = TARGETS[0] + np.array([0.0, 0.01, 0.01])
    # a shrinking horizon: the nominal's remaining intervals, on their own grid
    sol = sqp.sqp.solve_grid(new_target, first.u[k:], rest, ALPHA, x0=x_mid)
    assert sol.success, sol.message
    assert np.max(np.abs(sol.x[-1] - np.r_[new_target, 0, 0, 0])) < 1e-9
    assert np.allclose(sol.x[0], x_mid) and sol.u.shape == (40 - k, 3)
    assert sol.iterations <= 30


def test_a_solve_that_does_not_converge_is_a_reported_failure(solvers):
    from castopt.models.davide_sqp import DavideSQP, SQPSettings

    sqp, _, first = solvers
    tight = DavideSQP(sqp.geom, settings=SQPSettings(max_iter=1, stage_step=10.0))
    sol = tight.solve_grid(np.array([1.9, 0.3, 0.2]), first.u, first.tf, ALPHA)
    assert sol.status.value == "iteration_limit"
    assert "active-set SQP: iteration limit" in sol.message


def test_refinement_equals_the_casadi_refinement(solvers):
    sqp, _, first = solvers
    grid = sqp.solve_free(TARGETS[0], first)
    fast, defect = sqp.refine(grid)
    assert fast.success and fast.method.startswith("active_set_sqp")
    assert defect <= sqp.settings.defect_tol
    ref = sqp.refinement.refine(sqp.problem, grid, raise_on_failure=False)
    assert ref.success
    assert abs(fast.tf - ref.tf) < 1e-9


def test_switching_check_flags_a_wrong_level(solvers):
    sqp, _, first = solvers
    grid = sqp.solve_free(TARGETS[0], first)
    fast, _ = sqp.refine(grid)
    steps = sqp.settings.refine_segments * sqp.settings.refine_substeps
    worst, scale, _, _, _ = sqp.sqp.switching_check(fast, steps)
    assert worst <= 1e-3 * scale
    # the longest arc with cable 1 flipped: no longer extremal, the check must see it
    levels = np.asarray(fast.u, dtype=float).copy()
    a = int(np.argmax(np.diff(fast.t)))
    levels[a, 0] = sqp.geom.u_max - levels[a, 0]
    wrong = sqp.sqp.solve_arcs(TARGETS[0], levels, np.diff(fast.t), fast.statics["alpha0"],
                               steps, free_alpha=True)
    if wrong.success:
        worst, scale, arc, cable, _ = sqp.sqp.switching_check(wrong, steps)
        assert worst > 1e-3 * scale
    else:
        assert wrong.message


def test_table_seeded_optimum_equals_the_rotated_entry_refined(table):
    d = DavideMinTime.from_file(load_problem_file("davide_3d"))
    i, j = 12, 4
    dist, h = table.axes[0].values[i], table.axes[1].values[j]
    beta = 2.1
    on_grid = optimum_from_table(d, table, np.array([dist, 0.0, h]))
    rotated = optimum_from_table(d, table, np.array([dist * math.cos(beta),
                                                     dist * math.sin(beta), h]))
    assert on_grid.source == rotated.source == "table"
    assert on_grid.result.success and rotated.result.success
    assert abs(on_grid.result.tf - rotated.result.tf) < 1e-9
    assert abs(((rotated.result.alpha0 - on_grid.result.alpha0 - beta + math.pi)
                % (2 * math.pi)) - math.pi) < 1e-6
    assert rotated.solve_time_s > 0


def test_outside_the_table_runs_the_full_search_and_says_why(table, monkeypatch):
    d = DavideMinTime.from_file(load_problem_file("davide_3d"))
    sentinel = object()
    monkeypatch.setattr(d, "optimise", lambda target: sentinel)
    out = optimum_from_table(d, table, np.array([2.5, 0.0, 0.0]))
    assert out.result is sentinel and out.source == "global_search"
    assert "distance" in out.reason and "outside" in out.reason


def test_a_table_of_another_robot_is_refused(table):
    other = DavideMinTime(DavideGeometry(m=2.0))
    with pytest.raises(TableError, match="another robot"):
        check_compatible(table, other)


def _kernel_solve(solver, z0, goal, max_iter=60):
    """``sqp_solve`` on the grid program of ``solver`` (angle fixed at ALPHA)."""
    from castopt.core.davide_sqp import sqp_solve

    g, prog = solver.geom, solver.sqp.grid_program(False)
    return sqp_solve(np.asarray(z0, dtype=float), prog.lo, prog.hi, np.asarray(goal, float),
                     prog.dur_var, prog.dur_w, prog.u_var, prog.u_fix, prog.substeps,
                     prog.substeps_h, prog.alpha_var, ALPHA, g.b, g.r, g.omega0, g.m, g.g,
                     np.zeros(6), False, 1e-4, 1e-11, 1e-10, 1e-9, max_iter)


def test_a_non_finite_goal_or_start_is_never_converged(solvers):
    from castopt.core.davide_sqp import SQP_NOT_FINITE

    sqp, _, first = solvers
    z = np.r_[first.u.ravel(), first.tf]
    # the start is the optimum of TARGETS[0]: only the NaN in the goal is wrong
    for k in range(6):
        goal = np.r_[TARGETS[0], 0.0, 0.0, 0.0]
        goal[k] = np.nan
        out = _kernel_solve(sqp, z, goal)
        assert out[3] == SQP_NOT_FINITE and not math.isfinite(out[5]), k
    bad = z.copy()
    bad[7] = np.nan
    out = _kernel_solve(sqp, bad, np.r_[TARGETS[0], 0.0, 0.0, 0.0])
    assert out[3] == SQP_NOT_FINITE


@pytest.mark.parametrize("field,kwargs", [
    ("target", {"target": np.array([1.6, 0.0, np.nan])}),
    ("target", {"target": np.array([1.6, 0.0])}),
    ("u", {"u": "nan"}),
    ("tf", {"tf": math.inf}),
    ("alpha0", {"alpha0": math.nan}),
    ("x0", {"x0": np.zeros(3)}),
    ("x0", {"x0": np.full(6, np.nan)}),
])
def test_solve_grid_refuses_bad_input_naming_the_field(solvers, field, kwargs):
    from castopt.errors import ParameterError

    sqp, _, first = solvers
    args = {"target": TARGETS[0], "u": first.u, "tf": first.tf, "alpha0": ALPHA}
    args.update(kwargs)
    if isinstance(args["u"], str):
        args["u"] = first.u.copy()
        args["u"][3, 1] = np.nan
    x0 = args.pop("x0", None)
    if x0 is not None:
        args["u"] = first.u[10:]
    with pytest.raises(ParameterError, match=field):
        sqp.sqp.solve_grid(args["target"], args["u"], args["tf"], args["alpha0"], x0=x0)


def test_a_target_on_the_domain_boundary_is_seeded_from_the_table(table, monkeypatch):
    # distance 1.0 (and height 0.5) written with cos/sin: hypot rounds just below 1.0 at this
    # bearing, which is still the table's edge, not outside it
    d = DavideMinTime.from_file(load_problem_file("davide_3d"))
    monkeypatch.setattr(d, "optimise", lambda target: pytest.fail("full search ran"))
    beta = -2.701769682087222
    assert math.hypot(math.cos(beta), math.sin(beta)) < 1.0
    out = optimum_from_table(d, table, np.array([math.cos(beta), math.sin(beta),
                                                 0.5 + 1e-15]))
    assert out.source == "table" and out.result.success
    edge = optimum_from_table(d, table, np.array([1.0, 0.0, 0.5]))
    assert abs(out.result.tf - edge.result.tf) < 1e-9


def test_just_outside_the_domain_names_the_value_with_its_digits(table, monkeypatch):
    d = DavideMinTime.from_file(load_problem_file("davide_3d"))
    monkeypatch.setattr(d, "optimise", lambda target: None)
    out = optimum_from_table(d, table, np.array([2.0 + 1e-7, 0.0, 0.0]))
    assert out.source == "global_search"
    assert "distance = 2.0000001 m not in [1, 2]" in out.reason


def test_a_seed_the_sqp_cannot_solve_is_solved_by_ipopt_from_the_entry_and_said(table,
                                                                              monkeypatch):
    from castopt.models.davide_sqp import DavideSQP, SQPSettings

    d = DavideMinTime.from_file(load_problem_file("davide_3d"))
    monkeypatch.setattr(d, "optimise", lambda target: pytest.fail("full search ran"))
    # grid solves by an SQP that cannot converge (the refinement's stays the normal one)
    tight = DavideSQP(d.geom, settings=SQPSettings(max_iter=1, stage_iter=1, stage_step=10.0))
    monkeypatch.setattr(d.sqp, "solve_grid", tight.solve_grid)
    beta = 0.7
    target = np.array([1.53 * math.cos(beta), 1.53 * math.sin(beta), 0.05])
    out = optimum_from_table(d, table, target)
    assert out.source == "table" and out.result.success
    grid = out.result.grid
    assert grid.method.startswith("multiple_shooting")
    assert "active-set SQP: iteration limit" in grid.message and "IPOPT" in grid.message
    assert out.seeds[0]["method"] == grid.method and out.seeds[0]["message"] == grid.message
    u = np.asarray(grid.u)
    assert np.all(u >= 0.0) and np.all(u <= d.geom.u_max)


def test_method_ipopt_seeds_from_the_table_with_ipopt_only(table, monkeypatch):
    pf = load_problem_file("davide_3d", overrides={"solver.method": "ipopt"})
    d = DavideMinTime.from_file(pf)
    monkeypatch.setattr(d.sqp, "solve_grid", lambda *a, **k: pytest.fail("SQP ran"))
    monkeypatch.setattr(d.sqp, "solve_arcs", lambda *a, **k: pytest.fail("SQP ran"))
    monkeypatch.setattr(d, "optimise", lambda target: pytest.fail("full search ran"))
    out = optimum_from_table(d, table, np.array([0.0, 1.5, 0.0]))
    assert out.source == "table"
    assert out.result.grid.success and out.result.grid.method.startswith("multiple_shooting")
    ref = optimum_from_table(DavideMinTime.from_file(load_problem_file("davide_3d")), table,
                             np.array([0.0, 1.5, 0.0]))
    assert abs(out.result.grid.tf - ref.result.grid.tf) < 1e-7


def test_an_out_of_reach_target_in_the_domain_is_refused_without_solving(table, monkeypatch):
    pf = load_problem_file("davide_3d", overrides={"solver.tf_max": 0.05})
    d = DavideMinTime.from_file(pf)
    for obj, name in ((d.sqp, "solve_grid"), (d, "solve_free"), (d, "sweep")):
        monkeypatch.setattr(obj, name, lambda *a, **k: pytest.fail("a solve ran"))
    out = optimum_from_table(d, table, np.array([1.5, 0.0, 0.0]))
    assert out.result.status.value == "unreachable"
    assert "out of reach" in out.reason and "stopping the throw speed" in out.reason


def test_cli_json_reports_the_ipopt_fallback_of_the_grid_solve(capsys, monkeypatch):
    import json

    from castopt.cli import main
    from castopt.models.davide_sqp import DavideSQP, SQPSettings

    grid_solve = DavideSQP.solve_grid

    def cannot_converge(self, *args, **kwargs):
        keep = self.settings
        self.settings = SQPSettings(max_iter=1, stage_iter=1, stage_step=10.0)
        try:
            return grid_solve(self, *args, **kwargs)
        finally:
            self.settings = keep

    monkeypatch.setattr(DavideSQP, "solve_grid", cannot_converge)
    beta = 0.7
    target = [1.53 * math.cos(beta), 1.53 * math.sin(beta), 0.05]
    code = main(["solve", "davide_3d", "-q", "--json", "--target", *map(str, target)])
    res = json.loads(capsys.readouterr().out)
    assert code == 0 and res["status"] == "success" and res["global_method"] == "table"
    assert res["grid_method"].startswith("multiple_shooting")
    assert "active-set SQP: iteration limit" in res["grid_message"]
    assert "solved by IPOPT" in res["grid_message"]
    assert res["refinement_method"].startswith("active_set_sqp")


@pytest.mark.parametrize("argv, words", [
    (["--table", "lut/davide.h5", "--no-table"], "not allowed with argument"),
    (["--table", "lut/davide.h5", "--throw-angle", "5.4"], "--table"),
])
def test_cli_refuses_a_table_it_would_not_use(capsys, argv, words):
    from castopt.cli import main

    try:
        code = main(["solve", "davide_3d", "-q", "--json", *argv])
    except SystemExit as exc:  # argparse's usage error
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and words in err


def test_cli_solve_time_excludes_loading_the_kernels(capsys, monkeypatch):
    import json
    import time

    from castopt.cli import main
    from castopt.models.davide_ocp import DavideMinTime

    def slow_load(self):
        time.sleep(1.0)  # what the numba cache costs a fresh process, made unmistakable
        return 1.0

    monkeypatch.setattr(DavideMinTime, "load_kernels", slow_load)
    code = main(["solve", "davide_3d", "-q", "--json", "--target", "1.1", "0.9", "0.1"])
    res = json.loads(capsys.readouterr().out)
    assert code == 0 and res["global_method"] == "table"
    assert res["kernel_load_s"] == 1.0 and res["solve_time_s"] < 1.0


def test_a_replan_from_a_measured_state_keeps_the_angle(solvers):
    from castopt.errors import ParameterError

    sqp, _, first = solvers
    # mid-flight the platform stands at its throwing angle: it is no variable any more
    with pytest.raises(ParameterError, match="free_alpha"):
        sqp.sqp.solve_grid(TARGETS[1], first.u[10:], first.tf - first.t[10], ALPHA,
                           free_alpha=True, x0=first.x[10])


@pytest.mark.parametrize("field,value", [
    ("max_stages", 0), ("stage_step", 0.0), ("stage_step", math.nan), ("max_iter", 0),
    ("stage_iter", 0), ("ctol", -1.0), ("gtol", math.inf), ("mtol", 0.0),
    ("stage_ctol", math.nan), ("bound_tol", -1e-4), ("max_iter", 2.5),
])
def test_sqp_settings_refuse_values_that_cannot_solve(field, value):
    from castopt.errors import ParameterError
    from castopt.models.davide_sqp import SQPSettings

    with pytest.raises(ParameterError, match=field):
        SQPSettings(**{field: value})


def test_solve_arcs_refuses_levels_outside_the_tension_bounds(solvers):
    from castopt.errors import ParameterError

    sqp, _, first = solvers
    grid = sqp.solve_free(TARGETS[0], first)
    fast, _ = sqp.refine(grid)
    steps = sqp.settings.refine_segments * sqp.settings.refine_substeps
    for bad in (sqp.geom.u_max * 1.5, -1.0):
        levels = np.asarray(fast.u, dtype=float).copy()
        levels[2, 1] = bad
        with pytest.raises(ParameterError, match="levels"):
            sqp.sqp.solve_arcs(TARGETS[0], levels, np.diff(fast.t), fast.statics["alpha0"],
                               steps, free_alpha=True)
