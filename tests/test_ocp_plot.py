"""Solution.plot: a panel per state and control, units in the labels, switching times marked."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.figure import Figure

from castopt.ocp import (
    MultipleShooting,
    Ocp,
    OptimalControlProblem,
    Phase,
    Solution,
    SolveStatus,
    solve,
)
from castopt.ocp.plot import axis_label


@pytest.fixture(scope="module")
def refined() -> Solution:
    ocp = Ocp("double_integrator")
    x = ocp.state("x", 1.0)
    v = ocp.state("v", 0.0)
    u = ocp.control("u", -1.0, 1.0)
    ocp.der(x, v)
    ocp.der(v, u)
    ocp.at_end(x == 0, v == 0)
    ocp.minimize_time()
    sol = ocp.solve(N=20, refine=True)
    assert sol.success
    return sol.solution


def _visible(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def _vertical_lines(ax) -> list[float]:
    """x of every vertical line (axvline) on ``ax``."""
    out = []
    for line in ax.get_lines():
        xs = np.asarray(line.get_xdata(), dtype=float)
        if len(xs) == 2 and xs[0] == xs[1] and tuple(line.get_ydata()) == (0, 1):
            out.append(float(xs[0]))
    return out


def test_panels_labels_and_switching_time(refined):
    fig = refined.plot(units={"x": "m", "v": "m/s", "u": "m/s^2"})
    assert isinstance(fig, Figure)
    axes = _visible(fig)
    assert [ax.castopt_name for ax in axes] == ["x", "v", "u"]
    assert [ax.get_ylabel() for ax in axes] == ["x [m]", "v [m/s]", "u [m/s^2]"]
    assert axes[-1].get_xlabel() == "t [s]"
    (t_switch,) = refined.switching_times()["u"]
    for ax in axes:  # the switch is marked on the control and on every state
        assert _vertical_lines(ax) == [t_switch]
    assert abs(t_switch - 1.0) < 1e-8
    title = fig._suptitle.get_text()
    assert "success" in title and "tf = 2 s" in title and "switching at t = 1 s" in title
    # the control is drawn as steps: its levels are exactly the arc levels
    steps = [ln for ln in axes[-1].get_lines() if ln.get_drawstyle() == "steps-post"]
    assert len(steps) == 1 and set(np.unique(steps[0].get_ydata())) == {-1.0, 1.0}


def test_units_come_from_the_problem():
    pr = OptimalControlProblem(
        name="lqr", states=("x",), controls=("u",), phases=(Phase(lambda x, u: u),),
        x_bounds=([-10], [10]), u_bounds=([-5], [5]), tf_bounds=(2.0, 2.0), initial_state=[1.0],
        running_cost=lambda x, u: x**2 + u**2, units={"x": "rad", "u": "rad/min", "t": "min"})
    sol = solve(pr, MultipleShooting(N=10))
    assert sol.success and sol.units == pr.units
    fig = sol.plot()
    axes = _visible(fig)
    assert [ax.get_ylabel() for ax in axes] == ["x [rad]", "u [rad/min]"]
    assert axes[-1].get_xlabel() == "t [min]"
    assert all(_vertical_lines(ax) == [] for ax in axes)  # a grid solution has no arcs
    # a unit given to the call overrides the problem's
    assert _visible(sol.plot(units={"x": "deg"}))[0].get_ylabel() == "x [deg]"


def test_without_units_the_labels_are_the_names(refined):
    bare = dataclasses.replace(refined, units={})
    assert [ax.get_ylabel() for ax in _visible(bare.plot())] == ["x", "v", "u"]
    assert axis_label("v", "m/s") == "v [m/s]" and axis_label("v", "") == "v"


def test_many_panels_are_laid_out_in_columns_and_phases_marked():
    n = 5
    t = np.linspace(0.0, 1.0, n)
    sol = Solution(
        problem="multi", status=SolveStatus.SUCCESS, return_status="", tf=1.0, t=t,
        x=np.zeros((n, 6)), u=np.zeros((n - 1, 3)), phase_of_interval=np.array([0, 0, 1, 1]),
        phase_durations=np.array([0.5, 0.5]), statics={"alpha0": 2.5}, parameters={},
        cost=1.0, iterations=0, wall_time=0.0, max_violation=0.0,
        state_names=tuple("abcdef"), control_names=("u1", "u2", "u3"),
        units={"alpha0": "rad"})
    fig = sol.plot()
    axes = _visible(fig)
    assert len(axes) == 9 and len(fig.axes) == 9
    assert {ax.get_subplotspec().get_geometry()[:2] for ax in axes} == {(3, 3)}
    assert [ax.get_xlabel() for ax in axes[-3:]] == ["t [s]"] * 3
    assert all(_vertical_lines(ax) == [0.5] for ax in axes)  # the phase boundary
    assert "alpha0 = 2.5 rad" in fig._suptitle.get_text()


def test_a_solution_without_controls_plots_its_states(refined):
    sol = dataclasses.replace(refined, u=np.zeros((len(refined.t) - 1, 0)), control_names=(),
                              arcs=())
    axes = _visible(sol.plot())
    assert [ax.castopt_name for ax in axes] == ["x", "v"]


def test_the_figure_draws_itself_once_in_a_notebook(refined, tmp_path):
    fig = refined.plot()
    png = fig._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    fig.savefig(tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    from matplotlib._pylab_helpers import Gcf

    assert all(m.canvas.figure is not fig for m in Gcf.get_all_fig_managers())  # not in pyplot


def test_a_refined_solution_keeps_the_problem_units():
    import casadi as ca

    from castopt.ocp import refine_switching

    pr = OptimalControlProblem(
        name="di", states=("x", "v"), controls=("u",),
        phases=(Phase(lambda x, u: ca.vertcat(x[1], u[0])),),
        x_bounds=([-np.inf, -np.inf], [np.inf, np.inf]), u_bounds=([-1.0], [1.0]),
        tf_bounds=(0.1, 10.0), initial_state=[1.0, 0.0], minimize_time=True,
        terminal_constraint=lambda xf: xf, units={"x": "m", "v": "m/s", "u": "m/s^2"})
    grid = solve(pr, MultipleShooting(N=20))
    refined = refine_switching(pr, grid)
    assert refined.success and refined.arcs
    assert refined.units == pr.units
    assert [ax.get_ylabel() for ax in _visible(refined.plot())] == ["x [m]", "v [m/s]",
                                                                     "u [m/s^2]"]
