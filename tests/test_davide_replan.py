"""The re-plan kernels of the DAVIDE loop: tail program, box QP, Gauss-Newton, model sensitivity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from castopt.core import davide_plant as dp
from castopt.core.davide_replan import (
    RP_CONVERGED,
    box_qp,
    interval_sensitivity,
    replan,
    tail_end,
    tail_states,
)
from castopt.core.davide_sqp import program_end
from castopt.models.davide import DavideGeometry, attachment_points, throw_state

GEOM = DavideGeometry()
ALPHA = 0.7
ATTACH = np.vstack([np.asarray(a, float) for a in attachment_points(ALPHA, GEOM.b)])
X0 = np.asarray(throw_state(ALPHA, GEOM), float)


def _program(M: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = np.r_[rng.uniform(0.0, 10.0, 3 * M), 0.03]
    w = np.ones(M)
    w[0] = 0.4
    return z, w


def test_tail_end_is_the_sqp_programs_arithmetic_without_force():
    """Without a force the tail program is castopt.core.davide_sqp's program, operation for
    operation (end state and Jacobian, from a measured state)."""
    z, w = _program()
    M = len(w)
    J = np.zeros((6, 3 * M + 1))
    J2 = np.zeros_like(J)
    x = X0 + 0.01
    xe = tail_end(z, w, 2, x, ATTACH, 1.1, 0.5, np.zeros(3), J, True)
    xe2 = program_end(z, np.full(M, 3 * M, dtype=np.int64), w,
                      np.arange(3 * M, dtype=np.int64).reshape(M, 3), np.zeros((M, 3)),
                      np.full(M, 2, dtype=np.int64), -1, ALPHA, GEOM.b, GEOM.r, GEOM.omega0,
                      1.1, 0.5, x, True, J2, True)
    assert np.array_equal(xe, xe2)
    np.testing.assert_allclose(J, J2, rtol=0, atol=1e-12 * np.abs(J2).max())


def test_tail_jacobian_matches_central_differences_with_a_force():
    z, w = _program(seed=1)
    F = np.array([0.3, -0.2, 0.1])
    J = np.zeros((6, len(z)))
    tail_end(z, w, 2, X0, ATTACH, 1.1, 0.5, F, J, True)
    fd = np.zeros_like(J)
    for j in range(len(z)):
        e = np.zeros(len(z))
        e[j] = 1e-6
        fd[:, j] = (tail_end(z + e, w, 2, X0, ATTACH, 1.1, 0.5, F, J * 0, False)
                    - tail_end(z - e, w, 2, X0, ATTACH, 1.1, 0.5, F, J * 0, False)) / 2e-6
    assert np.abs(J - fd).max() <= 1e-6 * np.abs(J).max()
    assert np.array_equal(tail_states(z, w, 2, X0, ATTACH, 1.1, 0.5, F)[-1],
                          tail_end(z, w, 2, X0, ATTACH, 1.1, 0.5, F, J, False))


def test_slack_tail_follows_the_force_exactly():
    """Zero tensions: p0 + v0 t + (F/m - g e_z) t^2 / 2 (RK4 is exact on a quadratic)."""
    M = 5
    z = np.r_[np.zeros(3 * M), 0.04]
    w = np.ones(M)
    F = np.array([0.4, -0.3, 0.2])
    m, g = 1.3, 9.81
    xe = tail_end(z, w, 1, X0, ATTACH, m, g, F, np.zeros((6, 3 * M + 1)), False)
    T = 0.2
    acc = F / m - np.array([0.0, 0.0, g])
    np.testing.assert_allclose(xe[:3], X0[:3] + X0[3:] * T + acc * T * T / 2, atol=1e-13)
    np.testing.assert_allclose(xe[3:], X0[3:] + acc * T, atol=1e-13)


def test_box_qp_solves_a_reachable_goal_and_compromises_on_an_unreachable_one():
    rng = np.random.default_rng(3)
    n = 20
    J = rng.standard_normal((6, n))
    zref = rng.uniform(2.0, 8.0, n)
    w = rng.uniform(0.5, 2.0, n)
    lo, hi = np.zeros(n), np.full(n, 10.0)
    b = J @ (zref + rng.uniform(-1.0, 1.0, n))  # reachable: a point in the box maps there
    y = np.empty(n)
    lam = np.zeros(6)
    ok, it, _ = box_qp(zref, w, J, b, lo, hi, 1e10, lam, 1e-12, 200, y)
    assert ok and np.all((y >= lo) & (y <= hi))
    assert np.abs(J @ y - b).max() <= 1e-7
    # optimality: y = clip(zref - W^-1 J^T lam)
    np.testing.assert_allclose(y, np.clip(zref - (J.T @ lam) / w, lo, hi), atol=1e-9)
    far = J @ np.full(n, 100.0)  # out of the box's reach
    ok, _, _ = box_qp(zref, w, J, far, lo, hi, 1e6, np.zeros(6), 1e-9, 500, y)
    assert ok and np.all(np.isfinite(y)) and np.all((y >= lo) & (y <= hi))
    assert np.linalg.norm(J @ y - far) < np.linalg.norm(J @ zref - far)


def test_replan_reaches_a_moved_goal_from_a_perturbed_state():
    M = 30
    h = 0.035
    z0 = np.r_[np.full(3 * M, 5.0), h]
    w = np.ones(M)
    J = np.zeros((6, 3 * M + 1))
    goal0 = tail_end(z0, w, 1, X0, ATTACH, GEOM.m, GEOM.g, np.zeros(3), J, False)
    goal = goal0 + np.array([0.02, -0.01, 0.015, 0.05, 0.0, -0.03])
    x = X0 + np.array([0.005, 0.0, -0.004, 0.02, 0.01, 0.0])
    lo, hi = np.r_[np.zeros(3 * M), 1e-4], np.r_[np.full(3 * M, 10.0), 4 * h]
    wt = np.r_[np.full(3 * M, h), 1e2 * M ** 2]
    z, st, it, defect = replan(z0, wt, lo, hi, goal, w, 1, x, ATTACH, GEOM.m, GEOM.g,
                               np.zeros(3), 1e10, 1e-9, 10, 200)
    assert st == RP_CONVERGED and defect <= 1e-9 and 1 <= it <= 10
    xe = tail_end(z, w, 1, x, ATTACH, GEOM.m, GEOM.g, np.zeros(3), J, False)
    assert np.abs(xe - goal).max() <= 1e-9
    assert np.all((z >= lo) & (z <= hi))
    assert np.abs(z - z0).max() < 5.0  # a correction, not a new program


@pytest.mark.parametrize("stride", [1, 5])
def test_interval_sensitivity_predicts_as_the_plant(stride):
    params = dp.plant_params(ATTACH, 1.0, 9.81, 10.0, mass_error=0.03, wind=(0.2, 0.1))
    u = np.repeat(np.array([[2.0, 9.0, 0.0], [10.0, 0.0, 4.0], [5.0, 5.0, 5.0]]), [20, 21, 21],
                  axis=0)
    idx = np.array([dp.MASS, 12, 13, 14, *range(9)], dtype=np.int64)
    pred, A = interval_sensitivity(X0, u, 1e-3, params, idx, 1e-6, stride)
    assert np.array_equal(pred, dp.plant_run(X0, u, 1e-3, params, 1)[-1])
    fd = np.empty_like(A)
    for j, i in enumerate(idx):
        p, q = params.copy(), params.copy()
        p[i] += 1e-5
        q[i] -= 1e-5
        fd[:, j] = (dp.plant_run(X0, u, 1e-3, p, 1)[-1] - dp.plant_run(X0, u, 1e-3, q, 1)[-1]) \
            / 2e-5
    assert np.abs(A - fd).max() <= 1e-3 * np.abs(fd).max()
    assert math.isfinite(float(np.sum(A)))
