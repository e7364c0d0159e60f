"""Tethered point-mass flight: physics, kernels vs CasADi and scipy, regime, bad input."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from castopt.core import planar_tether as kern
from castopt.errors import ParameterError
from castopt.models.planar_tether import (
    TetherModel,
    _throw_state_local,
    check_regime,
    flight_dynamics,
    simulate_flight,
    throw_state_from_joints,
)

MODEL = TetherModel(m=0.084, g=9.81)
XI0, H = throw_state_from_joints([0.6, 0.0, 0.495], [4.0, 0.0, 0.0])
RNG = np.random.default_rng(3)


def random_starts(n):
    """Throw states from random joint states (q1 in 0.3..0.9, rate 3..5 rad/s)."""
    out = []
    for _ in range(n):
        q1 = RNG.uniform(0.3, 0.9)
        xi, h = throw_state_from_joints([q1, 0.0, RNG.uniform(0.3, 0.7)],
                                        [RNG.uniform(3.0, 5.0), 0.0, 0.0])
        out.append((xi, h))
    return out


def test_energy_conserved_without_tension():
    for xi, h in random_starts(20):
        fl = simulate_flight(xi, h, [0.0, 2.0], [0.0], MODEL, dt=1e-3)
        E = MODEL.energy(fl.x)
        assert fl.landed
        assert np.max(np.abs(E - E[0])) < 1e-12 * abs(E[0])


def test_tension_does_only_negative_work():
    # constant u: dE/dt = -u d|p - H|/dt, so E(t) = E0 - u (r(t) - r0) exactly
    for xi, h in random_starts(10):
        u = 0.2
        fl = simulate_flight(xi, h, [0.0, 2.0], [u], MODEL, dt=1e-4)
        ok = fl.regime.valid or fl.regime.t > 0.05
        assert ok
        n = len(fl.t) if fl.regime.valid else int(np.searchsorted(fl.t, fl.regime.t))
        E = MODEL.energy(fl.x[:n])
        r = np.hypot(fl.x[:n, 0] - h[0], fl.x[:n, 1] - h[1])
        assert np.max(np.abs(E - (E[0] - u * (r - r[0])))) < 1e-9
        assert np.all(np.diff(E) <= 1e-12)  # paying out: the work is never positive
        assert E[-1] < E[0] - 1e-3


def test_piecewise_tension_work_equals_minus_integral_u_rdot():
    fl = simulate_flight(XI0, H, [0.0, 0.2, 0.4, 0.9], [0.3, 0.0, 0.6], MODEL, dt=1e-4)
    assert fl.regime.valid
    d = fl.x[:, :2] - H
    r = np.hypot(d[:, 0], d[:, 1])
    work = -np.sum(fl.u[:-1] * np.diff(r))   # exact per constant-u step
    E = MODEL.energy(fl.x)
    assert work < 0
    assert abs((E[-1] - E[0]) - work) < 1e-8


@pytest.mark.parametrize("offset", [(0.5, 0.7), (0.5, -0.7), (-0.4, -0.3), (-0.3, 0.9), (1.0, 0.0)])
def test_force_points_towards_departure_point_above_and_below(offset):
    u = 0.7
    p = H + np.array(offset)
    a = np.array(kern.acceleration(p[0], p[1], u, H[0], H[1], MODEL.m, MODEL.g))
    pull = a - np.array([0.0, -MODEL.g])
    to_H = (H - p) / np.linalg.norm(H - p)
    assert np.linalg.norm(pull) == pytest.approx(u / MODEL.m, rel=1e-12)
    assert pull @ to_H == pytest.approx(u / MODEL.m, rel=1e-12)
    # the printed Eq. 9 (atan form) equals sign(y - y_H) times the true pull (ERRATA B3)
    th = math.atan((p[0] - H[0]) / (p[1] - H[1])) if p[1] != H[1] else math.nan
    printed = -(u / MODEL.m) * np.array([math.sin(th), math.cos(th)])
    if p[1] > H[1]:
        np.testing.assert_allclose(printed, pull, atol=1e-12)
    elif p[1] < H[1]:
        np.testing.assert_allclose(printed, -pull, atol=1e-12)


def test_casadi_function_matches_kernel():
    f = flight_dynamics(MODEL.m, MODEL.g)
    for _ in range(50):
        xi = RNG.normal(size=4) + np.array([1.0, 0.5, 0.0, 0.0])
        u = RNG.uniform(0, 2)
        ref = np.array(f(xi, u, H)).ravel()
        ax, ay = kern.acceleration(xi[0], xi[1], u, H[0], H[1], MODEL.m, MODEL.g)
        np.testing.assert_allclose(ref, [xi[2], xi[3], ax, ay], rtol=1e-13, atol=1e-13)


def test_throw_state_from_joints_is_eq6_and_its_derivative():
    for _ in range(20):
        q = np.array([RNG.uniform(-1, 1), RNG.uniform(-0.5, 0.5), RNG.uniform(0.2, 1.0)])
        qd = RNG.normal(size=3)
        xi, h = throw_state_from_joints(q, qd)
        xl, hl = _throw_state_local(q, qd, 0.0, 1.695, 0.342)
        np.testing.assert_allclose(xi, xl, atol=1e-14)
        np.testing.assert_allclose(h, hl, atol=1e-14)
        eps = 1e-6
        xp, _ = throw_state_from_joints(q + eps * qd, qd)
        xm, _ = throw_state_from_joints(q - eps * qd, qd)
        np.testing.assert_allclose((xp[:2] - xm[:2]) / (2 * eps), xi[2:], atol=1e-8)
        assert np.hypot(*(xi[:2] - h)) == pytest.approx(q[2], rel=1e-12)


def test_endpoint_matches_scipy_and_sensitivities_match_differences():
    for target, u in [((1.8, 0.0), 0.3), ((1.2, 0.5), 0.5), ((2.6, 0.0), 0.0), ((1.6, 0.0), 0.0)]:
        end, S = np.empty(4), np.empty((3, 5))
        code, tf, _ = kern.flight_endpoint(XI0, u, H[0], H[1], *target, MODEL.m, MODEL.g, 0.0, 3.0,
                                        1e-3, end, S)

        def f(_t, z, u=u):
            ax, ay = kern.acceleration(z[0], z[1], u, H[0], H[1], MODEL.m, MODEL.g)
            return [z[2], z[3], ax, ay]

        def ground(_t, z):
            return z[1]

        def approach(_t, z, target=target):
            return (z[0] - target[0]) * z[2] + (z[1] - target[1]) * z[3]

        ground.terminal, ground.direction, approach.direction = True, -1, 1
        sol = solve_ivp(f, (0, 3), XI0, method="DOP853", rtol=1e-13, atol=1e-13,
                        events=[ground, approach])
        cands = [(0.0, XI0)] + list(zip(sol.t_events[0], sol.y_events[0], strict=True)) + \
            list(zip(sol.t_events[1], sol.y_events[1], strict=True))
        t_ref, x_ref = min(cands, key=lambda c: np.hypot(c[1][0] - target[0], c[1][1] - target[1]))
        assert tf == pytest.approx(t_ref, abs=1e-9)
        np.testing.assert_allclose(end, x_ref, atol=1e-9)
        assert code in (kern.END_INTERIOR, kern.END_GROUND)
        # sensitivities of the terminal point against central differences
        e2, e3, S2 = np.empty(4), np.empty(4), np.empty((3, 5))
        for j in range(5):
            d = 1e-6
            xa, xb, ua, ub = XI0.copy(), XI0.copy(), u, u
            if j < 4:
                xa[j] += d
                xb[j] -= d
            else:
                ua, ub = u + d, max(u - d, 0.0)
            kern.flight_endpoint(xa, ua, H[0], H[1], *target, MODEL.m, MODEL.g, 0.0, 3.0, 1e-3,
                              e2, S2)
            kern.flight_endpoint(xb, ub, H[0], H[1], *target, MODEL.m, MODEL.g, 0.0, 3.0, 1e-3,
                              e3, S2)
            width = 2 * d if j < 4 else ua - ub
            np.testing.assert_allclose((e2[:2] - e3[:2]) / width, S[:2, j], atol=2e-5)


def test_regime_reports_reeling_in_and_slack():
    # at release rdot = 0; it starts to shrink iff u exceeds the circular-motion tension
    # T0 = m (|v|^2 - g (y - y_H)) / r
    r0 = np.hypot(*(XI0[:2] - H))
    T0 = MODEL.m * (XI0[2] ** 2 + XI0[3] ** 2 - MODEL.g * (XI0[1] - H[1])) / r0
    strong = simulate_flight(XI0, H, [0.0, 0.02], [1.02 * T0], MODEL, dt=1e-4)
    assert not strong.regime.valid and strong.regime.reason == "reeling_in"
    assert strong.regime.t < 0.002
    weak = simulate_flight(XI0, H, [0.0, 0.002], [0.98 * T0], MODEL, dt=1e-4)
    assert weak.regime.valid
    ok = simulate_flight(XI0, H, [0.0, 1.5], [0.2], MODEL, dt=1e-3)
    assert ok.regime.valid and ok.landed
    # u = 0 while the mass moves back towards H, then pulling: slack
    # (r falls from 1.0 to 0.9 with u = 0, then rises with u > 0 but stays below 1.0)
    t = np.linspace(0, 1, 11)
    r = np.where(t <= 0.5, 1.0 - 0.2 * t, 0.9 + 0.1 * (t - 0.5))
    rdot = np.where(t < 0.5, -0.2, 0.1)
    x = np.column_stack([H[0] + r, np.full(11, H[1]), rdot, np.zeros(11)])
    u = np.where(t > 0.5, 0.3, 0.0)
    rep = check_regime(t, x, u, H)
    assert rep.reason == "slack" and rep.t == pytest.approx(0.6)


def test_bad_input_is_rejected_with_the_field_named():
    with pytest.raises(ParameterError, match="xi0"):
        simulate_flight([np.nan, 1, 1, 1], H, [0, 1], [0], MODEL)
    with pytest.raises(ParameterError, match="inside the ground"):
        simulate_flight(XI0, [0.2, -0.1], [0, 1], [0], MODEL)
    with pytest.raises(ParameterError, match="below the ground"):
        simulate_flight([1.0, -0.2, 1.0, 0.0], H, [0, 1], [0], MODEL)
    with pytest.raises(ParameterError, match="departure point H"):
        simulate_flight([H[0], H[1], 1.0, 0.0], H, [0, 1], [0], MODEL)
    with pytest.raises(ParameterError, match="not paying out"):
        simulate_flight([H[0] + 0.5, H[1], -1.0, 0.0], H, [0, 1], [0], MODEL)
    with pytest.raises(ParameterError, match="u_values"):
        simulate_flight(XI0, H, [0, 1], [-0.1], MODEL)
    with pytest.raises(ParameterError, match="model.m"):
        TetherModel(m=0.0)
    with pytest.raises(ParameterError, match="throw.q"):
        throw_state_from_joints([0.6, np.nan, 0.5], [4, 0, 0])
