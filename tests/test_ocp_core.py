"""The optimal-control core on problems with known answers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from castopt.errors import ParameterError, SolveError
from castopt.ocp import (
    MultipleShooting,
    Ocp,
    OptimalControlProblem,
    Phase,
    Solution,
    SolveStatus,
    StaticVariable,
    SwitchingTimeRefinement,
    detect_structure,
    refine_switching,
)


def double_integrator(tf_max: float = 20.0, running_cost: bool = False) -> OptimalControlProblem:
    """x'' = u, |u| <= 1, from (x0 * scale, 0) to (0, 0); the optimum is 2 sqrt(|x0 scale|)."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    s = ca.SX.sym("s", 1)
    p = ca.SX.sym("p", 1)
    f = ca.Function("f", [x, u, s, p], [ca.vertcat(x[1], u)])
    L = ca.Function("L", [x, u, s, p], [u**2]) if running_cost else None
    return OptimalControlProblem(
        name="double_integrator",
        states=("x", "v"),
        controls=("u",),
        phases=(Phase(f),),
        x_bounds=([-np.inf] * 2, [np.inf] * 2),
        u_bounds=([-1.0], [1.0]),
        tf_bounds=(0.01, tf_max),
        initial_state=ca.Function("x0", [s, p], [ca.vertcat(p[0] * s[0], 0)]),
        parameters={"x0": 1},
        statics=(StaticVariable("scale", 0.5, 2.0, 1.0),),
        terminal_constraint=ca.Function("c", [x, s, p], [x]),
        running_cost=L,
        minimize_time=True,
    )


@pytest.fixture(scope="module")
def problem() -> OptimalControlProblem:
    return double_integrator()


@pytest.fixture(scope="module")
def method() -> MultipleShooting:
    return MultipleShooting(N=40)


@pytest.mark.parametrize("x0", [0.7, 1.0, 3.0])
def test_grid_then_refined_time_optimal(problem, method, x0):
    grid = method.solve(problem, {"x0": x0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    exact = 2.0 * np.sqrt(x0)
    assert grid.status is SolveStatus.SUCCESS
    assert abs(grid.tf - exact) < 2e-2 * exact
    refined = refine_switching(problem, grid, fix_statics={"scale": 1.0})
    assert refined.success
    assert refined.tf == pytest.approx(exact, rel=1e-10)
    # one switch, from -1 to +1, at half time
    assert [a.levels[0] for a in refined.arcs] == [-1.0, 1.0]
    assert refined.switching_times()["u"] == pytest.approx([exact / 2], rel=1e-10)
    assert np.all(np.abs(refined.u) <= 1.0)


def test_nlp_built_once_and_reused(problem, method):
    nlp = method.transcribe(problem)
    assert method.transcribe(problem) is nlp
    for x0 in (0.8, 1.2, 1.6):
        nlp.solve({"x0": x0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    assert len(nlp.built._solvers) == 1


def test_static_variable_is_optimised(problem, method):
    sol = method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0})
    # the fastest start is the one closest to the origin: scale at its lower bound
    assert sol.statics["scale"] == pytest.approx(0.5, abs=1e-6)
    assert sol.tf == pytest.approx(2 * np.sqrt(0.5), rel=2e-2)


def test_warm_start_takes_fewer_iterations(problem, method):
    cold = method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    warm = method.solve(problem, {"x0": 1.05}, warm_start=cold, fix_statics={"scale": 1.0})
    assert warm.success
    assert warm.iterations < cold.iterations


def test_infeasible_raises_with_status_or_returns_failed():
    short = double_integrator(tf_max=0.5)  # 2 sqrt(1) = 2 > 0.5: unreachable in time
    method = MultipleShooting(N=20)
    with pytest.raises(SolveError) as info:
        method.solve(short, {"x0": 1.0}, guess={"tf": 0.4}, fix_statics={"scale": 1.0})
    assert not info.value.status.success
    failed = method.solve(short, {"x0": 1.0}, guess={"tf": 0.4}, fix_statics={"scale": 1.0},
                          raise_on_failure=False)
    assert failed.status is not SolveStatus.SUCCESS
    assert failed.status is info.value.status


def test_singular_structure_is_reported_not_forced():
    problem = double_integrator(running_cost=True)  # u^2 cost: interior controls
    grid = MultipleShooting(N=40).solve(problem, {"x0": 1.0}, guess={"tf": 2.0},
                                        fix_statics={"scale": 1.0})
    structure = detect_structure(problem, grid)
    assert not structure.bang_bang
    assert "intermediate" in structure.reason
    out = SwitchingTimeRefinement().refine(problem, grid, raise_on_failure=False)
    assert out.status is SolveStatus.NOT_BANG_BANG
    with pytest.raises(SolveError):
        refine_switching(problem, grid)


def test_solution_round_trips_through_arrays(problem, method):
    sol = refine_switching(problem, method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0},
                                                 fix_statics={"scale": 1.0}),
                           fix_statics={"scale": 1.0})
    back = Solution.from_arrays(sol.to_arrays(), problem=problem.name, state_names=problem.states,
                                control_names=problem.controls, static_names=("scale",))
    assert back.status is sol.status
    assert back.tf == sol.tf
    np.testing.assert_array_equal(back.x, sol.x)
    assert back.arcs == sol.arcs


def test_status_mapping_acceptable_is_not_success():
    assert SolveStatus.from_casadi_stats({"return_status": "Solve_Succeeded"}).success
    acc = SolveStatus.from_casadi_stats({"return_status": "Solved_To_Acceptable_Level",
                                         "success": True})
    assert acc is SolveStatus.ACCEPTABLE and not acc.success
    assert SolveStatus.from_casadi_stats(
        {"return_status": "Maximum_Iterations_Exceeded"}) is SolveStatus.ITERATION_LIMIT
    assert SolveStatus.from_casadi_stats(
        {"return_status": "Infeasible_Problem_Detected"}) is SolveStatus.INFEASIBLE


@pytest.mark.parametrize(
    ("change", "field"),
    [({"tf_bounds": (0.0, 1.0)}, "tf_min"), ({"tf_bounds": (1.0, 0.5)}, "tf_max"),
     ({"u_bounds": ([1.0], [-1.0])}, "u_bounds"), ({"u_bounds": ([np.inf], [np.inf])}, "u_bounds"),
     ({"tf_bounds": (1.0, float("nan"))}, "tf_max"), ({"tf_guess": 50.0}, "tf_guess")],
)
def test_bad_problem_definitions(change, field):
    base = double_integrator()
    kwargs = {k: getattr(base, k) for k in base.__dataclass_fields__}
    kwargs.update(change)
    with pytest.raises(ParameterError) as info:
        OptimalControlProblem(**kwargs)
    assert info.value.field == field


def test_bad_parameters(problem, method):
    nlp = method.transcribe(problem)
    with pytest.raises(ParameterError, match="x0"):
        nlp.solve({}, guess={"tf": 2.0})
    with pytest.raises(ParameterError, match="finite"):
        nlp.solve({"x0": float("nan")}, guess={"tf": 2.0})
    with pytest.raises(ParameterError, match="scale"):
        nlp.solve({"x0": 1.0}, guess={"tf": 2.0}, fix_statics={"scale": 5.0})
    with pytest.raises(ParameterError, match="N"):
        MultipleShooting(N=0)
    with pytest.raises(ParameterError, match="integrator"):
        MultipleShooting(integrator="magic")


def test_refinement_worse_than_grid_is_not_a_success(problem, method):
    grid = method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    good = SwitchingTimeRefinement().refine(problem, grid, fix_statics={"scale": 1.0})
    assert good.success
    # a grid cost the refinement cannot reach (as when the refinement lands on another
    # stationary point than the one the grid found) must not be reported as a success
    grid.cost = good.cost * 0.9
    out = SwitchingTimeRefinement().refine(problem, grid, fix_statics={"scale": 1.0},
                                           raise_on_failure=False)
    assert out.status is SolveStatus.NUMERICAL_ERROR
    assert "worse" in out.message
    # the worse refined point is not handed back: the grid solution is, saying so
    assert out.cost == grid.cost and out.tf == grid.tf and out.arcs == ()
    assert "rejected" in out.message and out.method == grid.method


def goddard() -> OptimalControlProblem:
    """COPS 3.0 Goddard rocket (Dolan, More, Munson 2004, problem 10), scaled: h(tf) = 1.01283."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    s, p, tf = ca.SX.sym("s", 0), ca.SX.sym("p", 0), ca.SX.sym("tf")
    h, v, m = x[0], x[1], x[2]
    drag = 310.0 * v**2 * ca.exp(-500.0 * (h - 1.0))
    f = ca.Function("f", [x, u, s, p], [ca.vertcat(v, (u - drag) / m - 1 / h**2, -u / 0.5)])
    return OptimalControlProblem(
        name="goddard", states=("h", "v", "m"), controls=("T",), phases=(Phase(f),),
        x_bounds=([1, 0, 0.6], [np.inf, np.inf, 1]), u_bounds=([0], [3.5]), tf_bounds=(0.01, 1.0),
        initial_state=ca.Function("x0", [s, p], [ca.DM([1, 0, 1])]),
        terminal_cost=ca.Function("J", [x, tf, s, p], [-x[0]]),
        terminal_constraint=ca.Function("c", [x, s, p], [x[2] - 0.6]))


def test_goddard_singular_arc_is_never_refined_to_bang_bang():
    """A singular arc spanning one or two intervals looks like a switch on a coarse grid; the
    switching function of the refined full-thrust/coast structure has the wrong sign."""
    problem = goddard()
    refinement = SwitchingTimeRefinement()
    statuses = {}
    for N in range(4, 13):
        grid = MultipleShooting(N=N).solve(problem, {}, guess={"tf": 0.2, "u": [1.75]})
        out = refinement.refine(problem, grid, raise_on_failure=False)
        statuses[N] = out.status
        assert out.status in (SolveStatus.NOT_BANG_BANG, SolveStatus.NUMERICAL_ERROR), N
        assert out.cost <= grid.cost, (N, out.cost, grid.cost)  # never worse than the grid
        if N <= 8:  # the indicated coast arc gains: a confirmed wrong sign
            assert "confirmed" in out.message, (N, out.message)
    # the coarse grids are the ones that used to be forced: there the switching function says it
    assert all(statuses[N] is SolveStatus.NOT_BANG_BANG for N in range(4, 9))


def test_switching_function_of_a_true_bang_bang_is_nonnegative(problem, method):
    from castopt.ocp.verify import check_switching_function

    grid = method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    ref = SwitchingTimeRefinement()
    refined = ref.refine(problem, grid, fix_statics={"scale": 1.0})
    check = check_switching_function(problem, refined, ref.segments, ref.substeps)
    assert check.ok and check.scale > 0.1
    assert check.worst >= -1e-6 * check.scale


def test_path_constraints_between_the_nodes():
    """Bryson-Denham (x <= 1/9): with the path constraint at the substeps too, the exact
    trajectory of the piecewise-constant control overshoots the bound 100x less."""
    pr = OptimalControlProblem(
        name="bryson_denham", states=("x", "v"), controls=("u",),
        phases=(Phase(lambda x, u: ca.vertcat(x[1], u), path=lambda x, u: 1 / 9 - x[0]),),
        x_bounds=([-np.inf] * 2, [np.inf] * 2), u_bounds=([-np.inf], [np.inf]),
        tf_bounds=(1.0, 1.0), initial_state=[0.0, 1.0],
        terminal_constraint=lambda xf: xf - ca.DM([0, -1]), running_cost=lambda x, u: 0.5 * u**2)

    def overshoot(sol: Solution) -> float:
        a = np.linspace(0.0, 1.0, 41)[None, :] * np.diff(sol.t)[:, None]
        x = sol.x[:-1, :1] + sol.x[:-1, 1:] * a + 0.5 * sol.u[:, :1] * a**2
        return float(np.max(x) - 1 / 9)

    nodes = MultipleShooting(N=20, substeps=8).solve(pr)
    inner = MultipleShooting(N=20, substeps=8, path_at_substeps=True).solve(pr)
    assert nodes.success and inner.success
    assert overshoot(nodes) > 5e-5
    assert overshoot(inner) < overshoot(nodes) / 50
    assert inner.cost >= nodes.cost  # a tighter feasible set
    assert "path_at_substeps" not in MultipleShooting(N=20).options()  # table digests keep


def test_needle_re_solve_confirms_only_real_improvements(problem, method):
    from castopt.ocp.verify import SwitchingCheck

    ref = SwitchingTimeRefinement()
    grid = method.solve(problem, {"x0": 1.0}, guess={"tf": 2.0}, fix_statics={"scale": 1.0})
    refined = ref.refine(problem, grid, fix_statics={"scale": 1.0})
    # a needle u = +1 inside the u = -1 arc of the true optimum: the re-solve cannot gain
    fake = SwitchingCheck(False, -1.0, 1.0, 0.5, "u", 1.0)
    found = ref._confirm_needle(problem, refined, fake, {"scale": 1.0})
    assert found.status in (SolveStatus.SUCCESS, SolveStatus.ACCEPTABLE)
    assert found.cost >= refined.cost - 1e-9


def fuller(T: float = 3.0) -> Ocp:
    """Fuller's problem: x'' = u, |u| <= 1, min int x^2 on [0, T] from (1, 0), free end.

    From (1, 0) the optimal trajectory reaches the origin at t* ~ 2.7 after infinitely many
    switches accumulating at t*, the arcs shrinking by the ratio 0.2444 (Fuller 1963), so for
    T = 3 no finite bang-bang structure is optimal; for T = 2 < t* the optimum is bang-bang
    with one switch.
    """
    ocp = Ocp("fuller")
    x, v = ocp.state("x", 1.0), ocp.state("v", 0.0)
    u = ocp.control("u", -1.0, 1.0)
    ocp.der(x, v)
    ocp.der(v, u)
    ocp.fixed_time(T)
    ocp.minimize(integral=x**2)
    return ocp


def test_fuller_switching_function_sees_a_tail_below_the_relative_tolerance():
    """The 4-arc refinement of Fuller's problem has a wrong sign near tf of 1e-4 max|sigma|
    (the costate vanishes at the free end): the cost-scaled first-order gain flags it."""
    from castopt.ocp.verify import check_switching_function

    ocp = fuller()
    pr = ocp.problem()
    ref = SwitchingTimeRefinement(verify=False)
    four = ref.refine(pr, ocp.solve(N=10).solution)
    assert four.success and len(four.arcs) == 4
    check = check_switching_function(pr, four, ref.segments, ref.substeps)
    assert not check.ok
    assert check.worst > -1e-3 * check.scale  # the relative test alone passes it
    assert check.gain > 1e-9 * max(abs(four.cost), 1.0)
    assert check.t > four.arcs[-1].t_start  # the needle sits on the last arc
    # and the needle the check points at really lowers the cost
    found = ref._confirm_needle(pr, four, check, None)
    assert found.cost < four.cost - 1e-6


def test_fuller_chattering_is_not_a_bang_bang_success():
    sol = fuller().solve(N=10, refine=True)
    assert sol.status is SolveStatus.NOT_BANG_BANG, sol.message
    assert "confirmed" in sol.message
    # what is handed back is the best refined point, better than the 4-arc one
    assert sol.objective < 0.7640294 - 1e-6


def test_fuller_short_horizon_is_bang_bang_and_beats_the_grid():
    """T = 2 ends before the chattering: one switch, verified, better than a fine grid."""
    ocp = fuller(T=2.0)
    sol = ocp.solve(N=10, refine=True)
    assert sol.success, sol.message
    assert [a.levels[0] for a in sol.arcs] == [-1.0, 1.0]
    assert sol.objective < ocp.solve(N=100).objective


@pytest.mark.slow
@pytest.mark.parametrize("N", range(5, 18))
def test_fuller_is_never_a_bang_bang_success_on_any_grid(N):
    sol = fuller().solve(N=N, refine=True)
    assert sol.status is SolveStatus.NOT_BANG_BANG, (N, sol.message)


@pytest.mark.parametrize("N", [3, 4])
def test_rejected_refinement_of_a_singular_arc_hands_back_the_grid(N):
    """x' = u, |u| <= 1, min int_0^2 x^2 from x(0) = 1: u = -1 to the origin at t = 1, then the
    singular arc u = 0, J = 1/3. On 3 or 4 intervals the grid reads as one switch, whose
    refinement converges to the worse bang-bang point J = 10/27: the grid is returned."""
    ocp = Ocp("singular")
    x, u = ocp.state("x", 1.0), ocp.control("u", -1.0, 1.0)
    ocp.der(x, u)
    ocp.fixed_time(2.0)
    ocp.minimize(integral=x**2)
    grid = ocp.solve(N=N)
    out = ocp.solve(N=N, refine=True)
    assert grid.success and out.status is SolveStatus.NUMERICAL_ERROR
    assert out.objective == grid.objective < 10 / 27 - 1e-3
    assert out.arcs == () and out.tf == grid.tf
    assert "rejected" in out.message and "0.37037" in out.message


def _free_motion(**kwargs) -> OptimalControlProblem:
    """x' = u, |u| <= 1, x(0) = 0, tf in [0.01, 20]: nothing forces tf above tf_min."""
    base = dict(name="free_motion", states=("x",), controls=("u",),
                phases=(Phase(lambda x, u: u),), x_bounds=([-np.inf], [np.inf]),
                u_bounds=([-1.0], [1.0]), tf_bounds=(0.01, 20.0), initial_state=[0.0],
                minimize_time=True)
    return OptimalControlProblem(**{**base, **kwargs})


@pytest.mark.parametrize("phases", [1, 2])
def test_minimum_time_stopped_only_by_tf_min_is_not_a_success(phases):
    pr = _free_motion(phases=(Phase(lambda x, u: u),) * phases)
    sol = MultipleShooting(N=6).solve(pr, raise_on_failure=False)
    assert sol.tf == pytest.approx(0.01, rel=1e-6)  # the solution is the bound's
    assert sol.status is SolveStatus.INVALID_PROBLEM and not sol.success
    assert "tf_min = 0.01" in sol.message and "active" in sol.message
    with pytest.raises(SolveError, match="tf_min"):
        MultipleShooting(N=6).solve(pr)
    # with a target the bound is inactive: an ordinary success, no message
    reach = MultipleShooting(N=6).solve(_free_motion(terminal_constraint=lambda xf: xf - 1))
    assert reach.success and reach.tf == pytest.approx(1.0, rel=1e-6) and reach.message == ""


def test_an_active_horizon_tf_max_is_a_success_that_says_so():
    # max x(tf) with x' = u, 0 <= u <= 1, tf <= 3: the horizon decides, u = 1, x(tf) = 3
    pr = OptimalControlProblem(
        name="horizon", states=("x",), controls=("u",), phases=(Phase(lambda x, u: u),),
        x_bounds=([-np.inf], [np.inf]), u_bounds=([0.0], [1.0]), tf_bounds=(0.1, 3.0),
        initial_state=[0.0], terminal_cost=lambda xf: -xf[0])
    sol = MultipleShooting(N=6).solve(pr)
    assert sol.success and sol.tf == pytest.approx(3.0, rel=1e-6)
    assert "tf_max = 3" in sol.message and "active" in sol.message
    # a fixed time is never reported as a bound
    fixed = MultipleShooting(N=6).solve(OptimalControlProblem(
        **{**{k: getattr(pr, k) for k in pr.__dataclass_fields__}, "tf_bounds": (3.0, 3.0)}))
    assert fixed.success and fixed.message == ""


@pytest.mark.parametrize("N", [2.5, 10.0, True, None, [3, 2.5], []])
def test_multiple_shooting_names_a_bad_number_of_intervals(N):
    with pytest.raises(ParameterError) as info:
        MultipleShooting(N=N)
    assert info.value.field == "N"
    assert MultipleShooting(N=[3, 4]).N == [3, 4]  # one per phase stays accepted


def test_a_constant_initial_state_outside_x_bounds_is_refused():
    base = dict(name="box", states=("a", "b"), controls=("u",),
                phases=(Phase(lambda x, u: ca.vertcat(u, u)),), x_bounds=([0, 0], [1, 1]),
                u_bounds=([-1], [1]), tf_bounds=(1, 1), running_cost=lambda x, u: u**2)
    with pytest.raises(ParameterError, match=r"state 'b' is 3, outside its bounds \[0, 1\]"):
        OptimalControlProblem(**base, initial_state=[0.5, 3.0])
    # a start that depends on a parameter cannot be checked here, a constant within is fine
    assert OptimalControlProblem(**base, initial_state=[0.5, 1.0]).nx == 2
    OptimalControlProblem(**base, parameters={"b0": 1},
                          initial_state=lambda s, p: ca.vertcat(0.5, p[0]))
