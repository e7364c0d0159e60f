"""Problem 10 (planar steering): both forms by multiple shooting, kernels, status, CLI, input."""

import math

import numpy as np
import pytest

from castopt.cli import main
from castopt.core import planar_tether as kern
from castopt.errors import ParameterError
from castopt.models.planar_steering import PlanarSteering
from castopt.models.planar_tether import TetherModel, throw_state_from_joints
from castopt.ocp import SolveStatus
from castopt.problems import load_model, load_problem_file


@pytest.fixture(scope="module")
def steering():
    return load_model("planar_steering")


def dense_scan_optimum(ps, target, dt=2e-3):
    """Best constant tension by successively refined uniform scans of J(u) (no derivatives)."""
    end, S = np.empty(4), np.empty((3, 5))

    def cost(u):
        _, _, rd = kern.flight_endpoint(ps.xi0, u, ps.H[0], ps.H[1], target[0], target[1],
                                        ps.model.m, ps.model.g, 0.0, ps.horizon, dt, end, S)
        if u > 0 and rd < -ps.rdot_tol:
            return math.inf
        return (end[0] - target[0]) ** 2 + (end[1] - target[1]) ** 2

    lo, hi, n = 0.0, ps.u_max, 1001
    while True:
        us = np.linspace(lo, hi, n)
        js = np.array([cost(u) for u in us])
        i = int(np.argmin(js))
        step = us[1] - us[0]
        if step < 1e-9:
            return us[i], js[i]
        lo, hi, n = max(0.0, us[i] - 2 * step), min(ps.u_max, us[i] + 2 * step), 41


def test_problem_file_defaults_are_the_joint_throw(steering):
    pf = load_problem_file("planar_steering")
    xi, h = throw_state_from_joints(pf.values["throw"]["q"], pf.values["throw"]["qd"])
    np.testing.assert_allclose(pf.values["throw"]["state"], xi, atol=1e-6)
    np.testing.assert_allclose(pf.values["throw"]["H"], h, atol=1e-6)
    np.testing.assert_allclose(steering.xi0, xi)
    direct = load_model("planar_steering", {"throw.source": "state"})
    np.testing.assert_allclose(direct.xi0, xi, atol=1e-6)


GRID = [(x, 0.0) for x in np.linspace(1.5, 2.0, 11)] + \
    [(x, y) for y in (0.15, 0.3, 0.45, 0.6) for x in np.linspace(1.0, 1.9, 10)]


def check_general_reaches(steering, targets):
    worst = 0.0
    for tgt in targets:
        # independent reachability: the one-variable kernel finds an exact constant tension
        assert steering.kernel_optimum(tgt).miss < 1e-9
        res = steering.solve(tgt, "general")
        assert res.status is SolveStatus.SUCCESS, (tgt, res.message)
        assert res.regime.valid
        assert np.all(res.tensions >= 0) and np.all(res.tensions <= steering.u_max)
        worst = max(worst, res.miss, res.resim_miss)
    assert worst < 1e-3
    return worst


@pytest.mark.slow
def test_general_form_reaches_every_target_of_a_51_point_grid(steering):
    assert len(GRID) >= 50
    check_general_reaches(steering, GRID)


def test_general_form_reaches_targets_of_a_coarse_grid(steering):
    check_general_reaches(steering, GRID[::7])


@pytest.mark.parametrize("target", [(1.5, 0.0), (1.8, 0.0), (2.0, 0.0), (1.3, 0.4), (2.5, 0.0)])
def test_constant_form_agrees_with_dense_scan(steering, target):
    res = steering.solve(target, "constant")
    u_scan, j_scan = dense_scan_optimum(steering, target)
    assert res.solution.status is SolveStatus.SUCCESS
    assert abs(res.tensions[0] - u_scan) < 1e-6
    assert abs(steering.kernel_optimum(target).u - u_scan) < 1e-6
    assert res.miss == pytest.approx(math.sqrt(j_scan), abs=1e-6)
    expected = SolveStatus.SUCCESS if j_scan < 1e-12 else SolveStatus.UNREACHABLE
    assert res.status is expected


def test_unreachable_target_reports_the_closest_point(steering):
    from castopt.analytic.ballistic import landing_point

    far = (2.7, 0.0)
    for form in ("general", "constant"):
        res = steering.solve(far, form)
        assert res.status is SolveStatus.UNREACHABLE and not res.success
        # beyond the free-flight range the closest reachable point is the u = 0 landing point
        assert res.point[0] == pytest.approx(landing_point(steering.xi0), abs=1e-5)
        assert res.point[1] == pytest.approx(0.0, abs=2e-6)
        assert res.as_dict()["closest_reachable_point"] == res.point.tolist()
        assert "unreachable" in res.message


def test_endpoint_sensitivity_predicts_a_perturbed_state(steering):
    tgt = (1.8, 0.0)
    base = steering.endpoint(0.25, tgt)
    dxi = np.array([0.002, -0.001, 0.01, -0.01])
    du = 0.01
    moved = steering.endpoint(0.25 + du, tgt, state=steering.xi0 + dxi)
    pred = base.point + base.dpoint_dstate @ dxi + base.dpoint_du * du
    assert np.linalg.norm(moved.point - pred) < 0.05 * np.linalg.norm(moved.point - base.point)


def test_online_form_from_a_mid_flight_state(steering):
    fl = steering.solve((1.8, 0.0), "constant").flight
    mid = fl.x[len(fl.t) // 3]
    res = steering.solve((1.7, 0.0), "constant", state=mid)   # the target came closer
    assert res.success and res.miss < 1e-6


def test_bad_input_gets_a_clear_error(steering):
    with pytest.raises(ParameterError, match="target.y"):
        steering.solve((1.8, -0.01))
    with pytest.raises(ParameterError, match="target"):
        steering.solve((np.nan, 0.0))
    with pytest.raises(ParameterError, match="u_max"):
        load_model("planar_steering", {"u_max": "-1"})
    with pytest.raises(ParameterError, match="u_max"):
        PlanarSteering(TetherModel(), -0.5, steering.xi0, steering.H)
    with pytest.raises(ParameterError, match="throw.state"):
        PlanarSteering(TetherModel(), 1.0, [0.5, np.nan, 1.0, 1.0], steering.H)
    with pytest.raises(ParameterError, match="inside the ground"):
        PlanarSteering(TetherModel(), 1.0, steering.xi0, [0.2, -0.3])
    with pytest.raises(ParameterError, match="inside the ground"):
        load_model("planar_steering", {"throw.source": "state", "throw.H": "0.2,0.0"})
    with pytest.raises(ParameterError, match="form"):
        steering.solve((1.8, 0.0), "bang_bang")


def test_cli_prints_and_sets_the_exit_code(capsys):
    assert main(["solve", "planar_steering", "--target", "1.7", "--form", "constant",
                 "--json"]) == 0
    out = capsys.readouterr().out
    assert '"status": "success"' in out and '"tension_N"' in out
    assert main(["solve", "planar_steering", "--target", "2.8"]) == 1
    cap = capsys.readouterr()
    assert "unreachable" in cap.err and "closest reachable point" in cap.err
    assert "closest reachable point [m]:" in cap.out  # the human output, with its unit
    assert main(["solve", "planar_steering", "--target", "1.7,-1"]) == 2
