"""Ballistic pieces of the impulse-based law: landing point, braking time, circle swing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from castopt.analytic.ballistic import (
    BrakingError,
    braking_time,
    circle_swing,
    landing_point,
    quartic_real_roots,
    solve_braking,
)
from castopt.errors import ParameterError

G = 9.81
H = (0.12, 1.38)  # a departure point of the Table II robot (q1 ~ 0.37 rad)


def random_throws(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(0.0, 2.0, n),
                            rng.uniform(-5, 5, n), rng.uniform(-5, 5, n)])


def test_landing_point_equals_integration_over_1000_throws() -> None:
    throws = random_throws(1000)
    closed = landing_point(throws, G)

    def f(_t: float, z: np.ndarray) -> list[float]:
        return [z[2], z[3], 0.0, -G]

    def ground(_t: float, z: np.ndarray) -> float:
        return z[1]

    ground.terminal = True
    ground.direction = -1.0
    worst = 0.0
    for s, xl in zip(throws, closed, strict=True):
        if s[1] == 0.0 and s[3] <= 0.0:
            continue  # pragma: no cover - measure zero
        sol = solve_ivp(f, (0.0, 10.0), s, method="RK45", rtol=1e-13, atol=1e-13, events=ground,
                        first_step=1e-3)
        worst = max(worst, abs(sol.y_events[0][0][0] - xl))
    assert worst < 1e-9
    # the printed formula (range halved, ERRATA B1) is off
    s = throws[:, :]
    printed = s[:, 0] + s[:, 2] / (2 * G) * (s[:, 3] + np.sqrt(s[:, 3] ** 2 + 2 * G * s[:, 1]))
    assert np.max(np.abs(printed - closed)) > 0.5


def test_quartic_roots_match_numpy() -> None:
    rng = np.random.default_rng(2)
    out = np.empty(4)
    for _ in range(500):
        c = rng.normal(size=5)
        n = quartic_real_roots(c[0], c[1], c[2], c[3], c[4], out)
        ref = np.roots(c)
        real = np.sort(ref[np.abs(ref.imag) < 1e-7].real)
        mine = np.sort(out[:n])
        assert len(mine) == len(real)
        np.testing.assert_allclose(mine, real, atol=1e-7)


def good_throws(n: int, seed: int) -> list[tuple[np.ndarray, tuple[float, float]]]:
    """Throws from near the swing circle with a ground target between H's circle and landing."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        th = rng.uniform(0.0, 1.2)
        w = rng.uniform(2.0, 5.0)
        p = np.array([0.837 * math.sin(th), 1.695 - 0.837 * math.cos(th)])
        v = 0.837 * w * np.array([math.cos(th), math.sin(th)])
        s = np.concatenate([p, v])
        xl = landing_point(s, G)
        tx = rng.uniform(0.5, 1.0) * xl
        if math.hypot(tx - H[0], H[1]) > math.hypot(*(p - H)) + 1e-3:
            out.append((s, (tx, rng.uniform(0.0, 0.3))))
    return out


def test_braking_time_hits_the_target_distance_over_1000_throws() -> None:
    worst = 0.0
    for s, tgt in good_throws(1000, 1):
        sol = solve_braking(s, H, tgt, G)
        if not sol.reachable:
            assert sol.reason == "lands_first"
            continue
        t = sol.t_b
        p = s[:2] + s[2:] * t - 0.5 * G * t * t * np.array([0.0, 1.0])
        R = math.hypot(H[0] - tgt[0], H[1] - tgt[1])
        worst = max(worst, abs(math.hypot(*(p - H)) - R))
        # the first crossing: inside the circle before t_b
        ts = np.linspace(0.0, t, 50)[:-1]
        ps = s[:2] + np.outer(ts, s[2:]) - 0.5 * G * np.outer(ts ** 2, [0.0, 1.0])
        assert np.all(np.hypot(ps[:, 0] - H[0], ps[:, 1] - H[1]) < R)
        assert t <= sol.t_land
    assert worst < 1e-9


def test_braking_time_decreases_when_the_target_comes_closer() -> None:
    s = np.array([0.29, 0.91, 3.29, 1.23])
    targets = np.linspace(2.1, 1.0, 23)
    tbs = [braking_time(s, H, (tx, 0.0), G) for tx in targets]
    assert np.all(np.diff(tbs) < 0.0)


def test_no_root_is_reported_clearly() -> None:
    s = np.array([0.29, 0.91, 3.29, 1.23])
    # target closer to H than the end-effector already is
    sol = solve_braking(s, H, (0.2, 1.0), G)
    assert not sol.reachable and sol.reason == "tether_already_longer"
    assert math.isnan(sol.t_b) and "already" in sol.message
    with pytest.raises(BrakingError, match="no braking time"):
        braking_time(s, H, (0.2, 1.0), G)
    # a target beyond the landing point: the flight lands first
    far = (landing_point(s, G) + 0.5, 0.0)
    sol = solve_braking(s, H, far, G)
    assert not sol.reachable and sol.reason == "lands_first"
    with pytest.raises(BrakingError, match="before landing"):
        braking_time(s, H, far, G)


def test_circle_swing_after_braking_passes_the_target() -> None:
    s = np.array([0.29, 0.91, 3.29, 1.23])
    for tx in (1.6, 1.8, 2.0):
        sol = solve_braking(s, H, (tx, 0.0), G)
        t = sol.t_b
        state = np.array([*sol.point, s[2], s[3] - G * t])
        swing = circle_swing(state, H, (tx, 0.0), G)
        assert swing.crossed and swing.miss < 1e-9
        assert swing.min_tension_per_mass > 0.0
        # a target that moves after the brake is missed by its displacement
        moved = circle_swing(state, H, (tx - 0.1, 0.0), G)
        assert moved.miss == pytest.approx(0.1, abs=1e-9)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ParameterError, match="state"):
        landing_point([0.0, math.nan, 1.0, 1.0])
    with pytest.raises(ParameterError, match="state.y"):
        landing_point([0.0, -0.1, 1.0, 1.0])
    with pytest.raises(ParameterError, match="g"):
        landing_point([0.0, 1.0, 1.0, 1.0], g=0.0)
    with pytest.raises(ParameterError, match="target"):
        solve_braking([0.0, 1.0, 1.0, 1.0], H, (math.inf, 0.0))
    with pytest.raises(ParameterError, match="H"):
        solve_braking([0.0, 1.0, 1.0, 1.0], (0.0,), (1.0, 0.0))
