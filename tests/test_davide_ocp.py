"""DAVIDE minimum time: feasibility of tensions, refinement checked by independent integration,
global throwing angle vs a sweep, radial symmetry, bad input, CLI.

The default suite checks every acceptance property on a reduced scale (few angles and bearings);
the full-scale checks (64-angle sweep, 3 distances x 8 bearings) are marked slow.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from castopt.cli import main as cli_main
from castopt.errors import ParameterError
from castopt.models.davide import DavideGeometry, acceleration_np, throw_state
from castopt.models.davide_ocp import DavideMinTime, SolverSettings, bearing
from castopt.ocp import SolveStatus
from castopt.problems import load_problem_file

TARGET = np.array([1.5, 0.0, 0.0])
ALPHA_REL = 5.4  # near the optimum for TARGET (see docs/davide-3d.md)


@pytest.fixture(scope="module")
def solver() -> DavideMinTime:
    return DavideMinTime.from_file(load_problem_file("davide_3d"))


@pytest.fixture(scope="module")
def fixed(solver: DavideMinTime):
    return solver.solve_at(TARGET, ALPHA_REL)


def rotate(v: np.ndarray, beta: float) -> np.ndarray:
    c, s = math.cos(beta), math.sin(beta)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def scipy_end_state(solver: DavideMinTime, refined) -> np.ndarray:
    alpha = refined.statics["alpha0"]
    x = throw_state(alpha, solver.geom)
    for arc in refined.arcs:
        u = np.array(arc.levels)
        sol = solve_ivp(lambda t, y, u=u: np.r_[y[3:], acceleration_np(y, u, alpha, solver.geom)],
                        (0.0, arc.duration), x, method="DOP853", rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
    return x


def test_fixed_angle_solution_is_refined_and_independently_verified(solver, fixed) -> None:
    assert fixed.status is SolveStatus.SUCCESS, fixed.message
    assert fixed.grid.success and fixed.refined.success
    # independent integrations of the refined bang-bang controls land on the target at rest
    goal = np.r_[TARGET, 0, 0, 0]
    assert fixed.defect <= 1e-8
    assert np.max(np.abs(scipy_end_state(solver, fixed.refined) - goal)) <= 1e-8
    # the refinement only moves the grid's switches: tf close to the grid tf, and not above it
    assert abs(fixed.tf - fixed.grid.tf) < 0.02 * fixed.grid.tf
    # every arc is bang-bang at the cable bounds
    for arc in fixed.refined.arcs:
        assert all(v in (0.0, solver.geom.u_max) for v in arc.levels)


def test_tensions_never_leave_the_cable_bounds(solver, fixed) -> None:
    for sol in (fixed.grid, fixed.refined):
        assert np.all(sol.u >= 0.0) and np.all(sol.u <= solver.geom.u_max)
    # and for a second target and angle
    other = solver.solve_fixed(np.array([1.0, 0.6, 0.1]), 4.0)
    assert np.all(other.u >= 0.0) and np.all(other.u <= solver.geom.u_max)


def test_global_angle_not_beaten_by_a_sweep_reduced(solver) -> None:
    """Reduced scale: optimum from a 6-angle sweep vs 8 other fixed angles (slow test: 64)."""
    coarse = solver.sweep(TARGET, n=6, continuation=False)
    res = solver.optimise(TARGET, sweep=coarse)
    assert res.status is SolveStatus.SUCCESS, res.message
    assert res.defect <= 1e-8
    check = solver.sweep(TARGET, relative=np.linspace(0.2, 2 * math.pi - 0.2, 8),
                         continuation=False)
    assert np.nanmin(check.tf) >= res.tf - 1e-9
    # the optimum is an interior point of the circle of angles: neighbours are slower
    for da in (-0.05, 0.05):
        near = solver.solve_fixed(TARGET, res.alpha0 + da, warm=res.grid)
        assert not near.success or near.tf >= res.grid.tf - 1e-9


def test_radial_symmetry_reduced(solver) -> None:
    """One distance, four bearings, same relative angle: refined tf equal to 1e-6 relative."""
    tfs = []
    for beta in (0.0, 1.3, 2.9, 4.4):
        tgt = rotate(TARGET, beta)
        res = solver.solve_at(tgt, bearing(tgt) + ALPHA_REL)
        assert res.success, res.message
        tfs.append(res.tf)
    tfs = np.array(tfs)
    assert (tfs.max() - tfs.min()) / tfs.mean() < 1e-6


def test_symmetric_paper_bounds_are_a_relaxation(solver, fixed) -> None:
    """With u in [-10, 10] (cables that push) the minimum time can only be shorter."""
    paper = DavideMinTime(solver.geom, solver.settings, u_lower=-10.0)
    sol = paper.solve_fixed(TARGET, ALPHA_REL, guess=fixed.grid)
    assert sol.success
    assert sol.tf <= fixed.grid.tf + 1e-9
    assert np.min(sol.u) < -1.0  # it does use pushing


def test_in_plane_angles_are_infeasible_not_solved(solver) -> None:
    sw = solver.sweep(TARGET, relative=np.array([0.0, math.pi]), continuation=False)
    assert all(s is SolveStatus.INFEASIBLE for s in sw.status)
    assert np.all(np.isnan(sw.tf))
    with pytest.raises(ParameterError, match="plane"):
        solver.solve_at(TARGET, 0.0)


def test_unreachable_target_is_not_a_success() -> None:
    geom = DavideGeometry(u_max=0.5)
    tiny = DavideMinTime(geom, SolverSettings(tf_max=0.3, max_iter=150))
    res = tiny.solve_at(np.array([6.0, 0.0, 0.0]), 5.4)
    assert not res.success
    assert res.status is not SolveStatus.SUCCESS and res.message


@pytest.mark.parametrize("setting", ["b=0", "u_max=0", "u_max=-1"])
def test_cli_bad_input_exit_code(setting: str, capsys) -> None:
    code = cli_main(["solve", "davide_3d", "--target", "1.5", "0", "0", "--throw-angle", "5.4",
                     "--set", setting, "--json"])
    assert code == 2
    assert setting.split("=")[0] in capsys.readouterr().err


def test_cli_target_at_attachment_point(capsys) -> None:
    # apex a3 = (0, 0, 2 b sqrt3/3) is on the axis: an attachment point for every angle
    code = cli_main(["solve", "davide_3d", "--target", "0", "0", str(2 * 0.3 * math.sqrt(3) / 3),
                     "--throw-angle", "1.0", "--json"])
    assert code == 2
    assert "attachment" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_fixed_angle_prints_structure(capsys) -> None:
    code = cli_main(["solve", "davide_3d", "--target", "1.5", "0", "0", "--throw-angle",
                     str(ALPHA_REL), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "success"
    assert out["throw_angle"] == pytest.approx(ALPHA_REL)
    assert out["arcs"] and set(out["switching_times"]) == {"u1", "u2", "u3"}
    assert out["tf"] == pytest.approx(out["arcs"][-1]["t_end"])


# ---------------------------------------------------------------------- full scale (slow)
@pytest.mark.slow
def test_global_angle_not_beaten_by_64_point_sweep(solver) -> None:
    res = solver.optimise(TARGET)
    assert res.status is SolveStatus.SUCCESS and res.defect <= 1e-8
    assert np.max(np.abs(scipy_end_state(solver, res.refined) - np.r_[TARGET, 0, 0, 0])) <= 1e-8
    sweep = solver.sweep(TARGET, n=64)
    assert np.nanmin(sweep.tf) >= res.tf - 1e-9


@pytest.mark.slow
def test_radial_symmetry_three_distances_eight_bearings(solver) -> None:
    for d in (1.0, 1.5, 2.0):
        tfs = []
        for k in range(8):
            beta = 2 * math.pi * k / 8 + 0.1
            res = solver.optimise(np.array([d * math.cos(beta), d * math.sin(beta), 0.0]))
            assert res.success, res.message
            assert res.defect <= 1e-8
            tfs.append(res.tf)
        tfs = np.array(tfs)
        assert (tfs.max() - tfs.min()) / tfs.mean() < 1e-6, (d, tfs)


def test_an_unverified_refinement_better_than_the_grid_is_the_answer(monkeypatch):
    """A refinement that ends ``not_bang_bang`` after inserting the arcs the switching function
    asked for, lower than the grid and passing the independent check, is the answer with that
    status: its message said 'the solution with that arc is returned' while the result was the
    grid's tf (1.15833 s instead of 1.1571093 s on (1.52, 0.3, 0.1) with method ipopt)."""
    from types import SimpleNamespace

    from castopt.ocp.status import SolveStatus

    s = DavideMinTime.from_file(load_problem_file("davide_3d"))
    grid = SimpleNamespace(tf=1.15833, statics={"alpha0": 5.62}, success=True)
    arc = SimpleNamespace(duration=0.1, levels=(0.0, 10.0, 0.0), t_start=0.0)
    refined = SimpleNamespace(status=SolveStatus.NOT_BANG_BANG, success=False, tf=1.1571093,
                              arcs=(arc,) * 14, statics={"alpha0": 5.63},
                              message="confirmed: ...", return_status="", iterations=3)
    monkeypatch.setattr(s, "refine", lambda g, fix_alpha0=None: (refined, math.inf))
    for defect, tf in ((6e-11, 1.1571093), (1e-3, 1.15833)):
        monkeypatch.setattr(s, "check", lambda r, d=defect: d)
        res = s._finish(TARGET, grid, None, None, [])
        assert res.status is SolveStatus.NOT_BANG_BANG and res.tf == tf
        assert ("best point the refinement found" in res.message) == (tf < grid.tf)
