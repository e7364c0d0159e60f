"""DAVIDE model (Eq. 12 with explicit attachment points): geometry, throw state, kernels."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from castopt.core.davide import davide_rhs, rk4_piecewise
from castopt.errors import ParameterError
from castopt.models.davide import (
    DavideGeometry,
    acceleration_np,
    attachment_points,
    cable_matrix,
    cable_matrix_np,
    check_target,
    dynamics_function,
    normal_coordinate,
    platform_axes,
    throw_state,
)

GEOM = DavideGeometry(b=0.3, r=0.5, omega0=2 * math.pi, g=9.81, u_max=10.0)
RNG = np.random.default_rng(7)


def attach(alpha: float, b: float = GEOM.b) -> np.ndarray:
    return np.array([np.asarray(a, dtype=float) for a in attachment_points(alpha, b)])


@pytest.mark.parametrize("alpha", [0.0, 0.7, 2.4, -1.3])
def test_platform_is_equilateral_centred_on_axis_in_its_plane(alpha: float) -> None:
    a = attach(alpha)
    sides = [np.linalg.norm(a[i] - a[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    assert np.allclose(sides, 2 * GEOM.b, rtol=1e-14)
    assert np.allclose(a.mean(axis=0), 0.0, atol=1e-15)
    _, n = platform_axes(alpha)
    assert np.allclose(a @ n, 0.0, atol=1e-15)  # every attachment point in the plane
    assert abs(n[2]) == 0.0  # the plane contains the vertical axis, hence gravity


def test_gamma_columns_are_unit_vectors_pointing_away_from_attachments() -> None:
    for _ in range(20):
        p = RNG.normal(size=3)
        alpha = RNG.uniform(0, 2 * math.pi)
        G = cable_matrix_np(p, alpha, GEOM.b)
        assert np.allclose(np.linalg.norm(G, axis=0), 1.0, rtol=1e-14)
        for i, a in enumerate(attach(alpha)):
            assert np.allclose(G[:, i] * np.linalg.norm(p - a), p - a)
        # CasADi version agrees
        ps, als = ca.SX.sym("p", 3), ca.SX.sym("a")
        Gc = ca.Function("G", [ps, als], [cable_matrix(ps, als, GEOM.b)])
        assert np.allclose(np.asarray(Gc(p, alpha)), G, rtol=1e-13)


def test_printed_first_two_columns_reproduced_and_third_corrected() -> None:
    """Columns 1-2 equal the paper's Gamma; column 3 is (z - 2b sqrt3/3)/gamma3 with z up."""
    b, alpha = GEOM.b, 0.9
    x, y, z = 0.4, -0.7, 0.2
    C, S = math.cos(alpha), math.sin(alpha)
    g1 = math.sqrt((x + b * C) ** 2 + (y + b * S) ** 2 + (z + b * math.sqrt(3) / 3) ** 2)
    g2 = math.sqrt((x - b * C) ** 2 + (y - b * S) ** 2 + (z + b * math.sqrt(3) / 3) ** 2)
    g3 = math.sqrt(x ** 2 + y ** 2 + (z - 2 * b * math.sqrt(3) / 3) ** 2)
    printed = np.array([[(x + b * C) / g1, (x - b * C) / g2, x / g3],
                        [(y + b * S) / g1, (y - b * S) / g2, y / g3],
                        [(z + b * math.sqrt(3) / 3) / g1, (z + b * math.sqrt(3) / 3) / g2,
                         (z - 2 * b * math.sqrt(3) / 3) / g3]])
    assert np.allclose(cable_matrix_np(np.array([x, y, z]), alpha, b), printed, rtol=1e-14)


@pytest.mark.parametrize("alpha0", [0.0, 1.1, 3.9])
def test_throw_velocity_is_the_time_derivative_of_the_throw_position(alpha0: float) -> None:
    h = 1e-6
    xi = throw_state(alpha0, GEOM)
    dp = (throw_state(alpha0 + h, GEOM)[:3] - throw_state(alpha0 - h, GEOM)[:3]) / (2 * h)
    assert np.allclose(xi[3:], GEOM.omega0 * dp, atol=1e-8)
    assert np.allclose(xi[:3], GEOM.r * np.array([-math.sin(alpha0), math.cos(alpha0), 0.0]))
    # casadi version agrees
    s = ca.SX.sym("s")
    f = ca.Function("xi0", [s], [throw_state(s, GEOM)])
    assert np.allclose(np.asarray(f(alpha0)).ravel(), xi, rtol=1e-14)


def test_cables_only_pull_towards_the_plane_and_gravity_is_in_it() -> None:
    for _ in range(50):
        alpha = RNG.uniform(0, 2 * math.pi)
        p = RNG.normal(size=3)
        u = RNG.uniform(0, 10, size=3)
        acc = acceleration_np(np.r_[p, 0, 0, 0], u, alpha, GEOM)
        s = normal_coordinate(p, alpha)
        an = normal_coordinate(acc, alpha)
        # s'' = -s sum u_i / |p - a_i| (the 1-cable problem along the normal)
        k = sum(u[i] / np.linalg.norm(p - a) for i, a in enumerate(attach(alpha)))
        assert an == pytest.approx(-s * k, rel=1e-12, abs=1e-14)
        assert an * s <= 0.0


def test_casadi_numpy_and_numba_dynamics_agree_and_gravity_selectable() -> None:
    for g in (0.0, 9.81):
        geom = DavideGeometry(g=g)
        f = dynamics_function(geom)
        for _ in range(10):
            x = RNG.normal(size=6)
            u = RNG.uniform(0, 10, size=3)
            alpha = RNG.uniform(-3, 3)
            ref = np.r_[x[3:], acceleration_np(x, u, alpha, geom)]
            got = np.asarray(f(x, u, alpha, np.zeros(3))).ravel()
            out = np.empty(6)
            davide_rhs(x, u, attach(alpha), geom.m, geom.g, out)
            assert np.allclose(got, ref, rtol=1e-13, atol=1e-13)
            assert np.allclose(out, ref, rtol=1e-13, atol=1e-13)
        # zero tension: pure gravity along -z
        out = np.empty(6)
        davide_rhs(np.r_[1.0, 2.0, 3.0, 0, 0, 0], np.zeros(3), attach(0.3), 1.0, g, out)
        assert np.allclose(out[3:], [0.0, 0.0, -g])


def test_dynamics_are_equivariant_under_rotation_about_the_axis() -> None:
    """Rotating state and platform by beta rotates the acceleration (basis of radial symmetry)."""
    for _ in range(10):
        beta = RNG.uniform(0, 2 * math.pi)
        R = np.array([[math.cos(beta), -math.sin(beta), 0], [math.sin(beta), math.cos(beta), 0],
                      [0, 0, 1]])
        x = RNG.normal(size=6)
        u = RNG.uniform(0, 10, size=3)
        alpha = RNG.uniform(0, 6)
        a1 = acceleration_np(x, u, alpha, GEOM)
        a2 = acceleration_np(np.r_[R @ x[:3], R @ x[3:]], u, alpha + beta, GEOM)
        assert np.allclose(R @ a1, a2, atol=1e-13)
        xi1, xi2 = throw_state(alpha, GEOM), throw_state(alpha + beta, GEOM)
        assert np.allclose(R @ xi1[:3], xi2[:3]) and np.allclose(R @ xi1[3:], xi2[3:])


def test_numba_rk4_agrees_with_solve_ivp_on_piecewise_tensions() -> None:
    alpha = 0.8
    A = attach(alpha)
    durations = np.array([0.2, 0.15, 0.3, 0.1])
    levels = RNG.choice([0.0, 10.0], size=(4, 3))
    x0 = throw_state(alpha, GEOM)
    xs = rk4_piecewise(x0, durations, levels, A, GEOM.m, GEOM.g, 2000)
    x = x0.copy()
    for k in range(4):
        sol = solve_ivp(lambda t, y, u=levels[k]: np.r_[y[3:], acceleration_np(y, u, alpha, GEOM)],
                        (0.0, durations[k]), x, method="DOP853", rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]
        assert np.allclose(xs[k + 1], x, atol=1e-10)


def test_zero_tension_flight_is_ballistic() -> None:
    x0 = throw_state(0.4, GEOM)
    t = 0.7
    xs = rk4_piecewise(x0, np.array([t]), np.zeros((1, 3)), attach(0.4), GEOM.m, GEOM.g, 50)
    expect = x0[:3] + x0[3:] * t + 0.5 * np.array([0, 0, -GEOM.g]) * t * t
    assert np.allclose(xs[-1, :3], expect, atol=1e-12)


@pytest.mark.parametrize("field,kwargs", [("b", {"b": 0.0}), ("b", {"b": -1.0}),
                                          ("u_max", {"u_max": 0.0}), ("u_max", {"u_max": -2.0}),
                                          ("r", {"r": 0.0}), ("g", {"g": -9.81}),
                                          ("m", {"m": float("nan")})])
def test_bad_geometry_is_rejected_naming_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(ParameterError, match=field):
        DavideGeometry(**kwargs)


def test_bad_targets_are_rejected() -> None:
    alpha = 1.0
    for a in attach(alpha):
        with pytest.raises(ParameterError, match="target"):
            check_target(a, GEOM, alpha0=alpha)
    _, n = platform_axes(alpha)
    e, _ = platform_axes(alpha)
    with pytest.raises(ParameterError, match="plane"):
        check_target(1.3 * e + np.array([0, 0, 0.2]), GEOM, alpha0=alpha)
    with pytest.raises(ParameterError, match="axis"):
        check_target(np.array([0.0, 0.0, 0.5]), GEOM)
    with pytest.raises(ParameterError, match="target"):
        check_target(np.array([1.0, np.inf, 0.0]), GEOM)
    assert np.allclose(check_target(0.8 * n, GEOM, alpha0=alpha), 0.8 * n)
