"""Planar manipulator model: derived dynamics, Table I comparison, kinematics, kernels, energy."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from castopt.core import planar_manipulator as kern
from castopt.core.jit import jit
from castopt.errors import ParameterError
from castopt.models.planar_manipulator import (
    PlanarManipulator,
    PlanarManipulatorParams,
    functions,
    symbolic,
)
from castopt.problems import load_problem_file

PARAMS = PlanarManipulatorParams()
P = PARAMS.as_array()
MODEL = PlanarManipulator(PARAMS)
N = 1000


def random_states(n: int, seed: int = 0, q2_span: float = np.pi) -> np.ndarray:
    """``n`` random states: any link angle, tether angle in +-q2_span, q3 in [0.05, 3] m."""
    rng = np.random.default_rng(seed)
    return np.column_stack([
        rng.uniform(-np.pi, np.pi, n), rng.uniform(-q2_span, q2_span, n), rng.uniform(0.05, 3.0, n),
        rng.uniform(-8, 8, n), rng.uniform(-8, 8, n), rng.uniform(-5, 5, n)])


X = random_states(N)
Q, QD = X[:, :3].T.copy(), X[:, 3:].T.copy()


def test_mass_matrix_is_symmetric_positive_definite() -> None:
    Bs = np.stack([np.array(functions()["B"](Q[:, i], P)) for i in range(N)])
    assert np.max(np.abs(Bs - Bs.transpose(0, 2, 1))) == 0.0
    eig = np.linalg.eigvalsh(Bs)
    assert eig.min() > 0.0
    # the kernel's entries are the same matrix
    for i in range(0, N, 50):
        b11, b12, b13, b22, b33 = kern.mass_matrix(X[i, 1], X[i, 2], P)
        K = np.array([[b11, b12, b13], [b12, b22, 0.0], [b13, 0.0, b33]])
        np.testing.assert_allclose(K, Bs[i], rtol=1e-13, atol=1e-15)


def test_bdot_minus_2c_is_skew_symmetric() -> None:
    s = symbolic()
    q, qd, p = s["q"], s["qd"], s["p"]
    Bdot = ca.reshape(ca.jtimes(ca.vec(s["B"]), q, qd), 3, 3)  # dB/dt, independent of C
    N_fn = ca.Function("N", [q, qd, p], [Bdot - 2 * s["C"]])
    worst = 0.0
    for i in range(N):
        M = np.array(N_fn(Q[:, i], QD[:, i], P))
        worst = max(worst, np.max(np.abs(M + M.T)))
    assert worst < 1e-10


def independent_euler_lagrange() -> ca.Function:
    """Equations of motion straight from L = T - V with the Euler-Lagrange operator (no B, C, G)."""
    q = ca.SX.sym("q", 3)
    qd = ca.SX.sym("qd", 3)
    qdd = ca.SX.sym("qdd", 3)
    x_b, y_b, a1, l1, m1, I1, m3, I3, g = ca.vertsplit(ca.SX.sym("p", 9))
    p = ca.vertcat(x_b, y_b, a1, l1, m1, I1, m3, I3, g)
    phi = q[0] + q[1]
    xc, yc = x_b + l1 * ca.sin(q[0]), y_b - l1 * ca.cos(q[0])
    xe = x_b + a1 * ca.sin(q[0]) + q[2] * ca.sin(phi)
    ye = y_b - a1 * ca.cos(q[0]) - q[2] * ca.cos(phi)
    vel = [ca.jacobian(c, q) @ qd for c in (xc, yc, xe, ye)]
    T = (0.5 * m1 * (vel[0] ** 2 + vel[1] ** 2) + 0.5 * I1 * qd[0] ** 2
         + 0.5 * m3 * (vel[2] ** 2 + vel[3] ** 2) + 0.5 * I3 * (qd[0] + qd[1]) ** 2)
    L = T - (m1 * g * yc + m3 * g * ye)
    dLdqd = ca.gradient(L, qd)
    ddt = ca.jacobian(dLdqd, qd) @ qdd + ca.jacobian(dLdqd, q) @ qd
    return ca.Function("EL", [q, qd, qdd, p], [ddt - ca.gradient(L, q)])


def test_derivation_matches_independent_euler_lagrange() -> None:
    el = independent_euler_lagrange()
    inv = functions()["inverse_dynamics"]
    rng = np.random.default_rng(3)
    for i in range(0, N, 4):
        qdd = rng.uniform(-20, 20, 3)
        a = np.array(el(Q[:, i], QD[:, i], qdd, P)).ravel()
        b = np.array(inv(Q[:, i], QD[:, i], qdd, P)).ravel()
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10)


def table_one(q: np.ndarray, qd: np.ndarray, printed: bool) -> tuple[np.ndarray, ...]:
    """Table I of the paper; ``printed=False`` applies ERRATA A3 (g1) and A4 (c32)."""
    p = PARAMS
    a1, m3, g = p.a1, p.m3, p.g
    q1, q2, q3 = q
    w1, w2, w3 = qd
    S1, S2, C2 = np.sin(q1), np.sin(q2), np.cos(q2)
    S12, C12 = np.sin(q1 + q2), np.cos(q1 + q2)
    B = np.array([
        [p.I1 + p.I3 + p.m1 * p.l1 ** 2 + m3 * (a1 ** 2 + q3 ** 2 + 2 * a1 * q3 * C2),
         p.I3 + m3 * (q3 ** 2 + a1 * q3 * C2), m3 * a1 * S2],
        [p.I3 + m3 * (q3 ** 2 + a1 * q3 * C2), p.I3 + m3 * q3 ** 2, 0.0],
        [m3 * a1 * S2, 0.0, m3]])
    k = m3 * (a1 * C2 + q3)
    C = np.array([
        [-m3 * a1 * q3 * S2 * w2 + k * w3, -m3 * a1 * q3 * S2 * (w1 + w2) + k * w3, k * (w1 + w2)],
        [m3 * a1 * q3 * S2 * w1 + m3 * q3 * w3, m3 * q3 * w3, m3 * q3 * (w1 + w2)],
        [-k * w1 - m3 * q3 * w2, -m3 * q3 * ((w2 + w3) if printed else (w1 + w2)), 0.0]])
    G = np.array([p.m1 * g * p.l1 * S1 + m3 * g * (a1 * S1 + (q2 if printed else q3) * S12),
                  m3 * g * q3 * S12, -m3 * g * C12])
    return B, C, G


def test_table_one_term_by_term() -> None:
    f = functions()
    worst = {"B": 0.0, "C": 0.0, "G": 0.0, "C_printed": 0.0, "G_printed": 0.0, "skew_printed": 0.0}
    s = symbolic()
    Bdot_fn = ca.Function("Bd", [s["q"], s["qd"], s["p"]],
                          [ca.reshape(ca.jtimes(ca.vec(s["B"]), s["q"], s["qd"]), 3, 3)])
    for i in range(0, N, 5):
        q, qd = Q[:, i], QD[:, i]
        B, C, G = (np.array(f["B"](q, P)), np.array(f["C"](q, qd, P)),
                   np.array(f["G"](q, P)).ravel())
        tB, tC, tG = table_one(q, qd, printed=False)
        _, pC, pG = table_one(q, qd, printed=True)
        worst["B"] = max(worst["B"], np.max(np.abs(B - tB)))
        worst["C"] = max(worst["C"], np.max(np.abs(C - tC)))
        worst["G"] = max(worst["G"], np.max(np.abs(G - tG)))
        worst["C_printed"] = max(worst["C_printed"], abs(C[2, 1] - pC[2, 1]))
        worst["G_printed"] = max(worst["G_printed"], abs(G[0] - pG[0]))
        Np = np.array(Bdot_fn(q, qd, P)) - 2 * pC
        worst["skew_printed"] = max(worst["skew_printed"], np.max(np.abs(Np + Np.T)))
    # the corrected Table I is exactly the derived model (C is the Christoffel factorisation)
    assert worst["B"] < 1e-12 and worst["C"] < 1e-12 and worst["G"] < 1e-12
    # the printed c32 and g1 are different, and the printed C breaks the skew property
    assert worst["C_printed"] > 1e-2 and worst["G_printed"] > 1e-2 and worst["skew_printed"] > 1e-2


def test_jacobian_equals_numerical_derivative_of_eq6() -> None:
    kin, jac = functions()["kinematics"], functions()["jacobian"]
    h = 1e-6
    worst = 0.0
    for i in range(N):
        q = Q[:, i]
        J = np.array(jac(q, P))
        num = np.column_stack([(np.array(kin(q + h * e, P)) - np.array(kin(q - h * e, P))).ravel()
                               / (2 * h) for e in np.eye(3)])
        worst = max(worst, np.max(np.abs(J - num)))
        q1, q2, q3 = q
        S1, C1, S12, C12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
        a1 = PARAMS.a1
        J7 = np.array([[a1 * C1 + q3 * C12, q3 * C12, S12],
                       [a1 * S1 + q3 * S12, q3 * S12, -C12], [1, 1, 0]])  # Eq. 7 as printed
        np.testing.assert_allclose(J, J7, atol=1e-14)
    assert worst < 1e-8


def test_kernels_match_casadi_functions() -> None:
    f = functions()
    rng = np.random.default_rng(5)
    for i in range(0, N, 10):
        x = X[i]
        tau1, f3 = rng.uniform(-5, 5), rng.uniform(0, 10)
        qdd = np.array(kern.forward_dynamics(x, tau1, f3, P))
        ref = np.array(f["forward_dynamics"](x[:3], x[3:], [tau1, 0.0, -f3], P)).ravel()
        np.testing.assert_allclose(qdd, ref, rtol=1e-9, atol=1e-9)
        xe, ye, vx, vy = kern.kinematics(x, P)
        np.testing.assert_allclose([xe, ye], np.array(f["kinematics"](x[:3], P)).ravel()[:2],
                                   atol=1e-14)
        np.testing.assert_allclose([vx, vy],
                                   np.array(f["twist"](x[:3], x[3:], P)).ravel()[:2], atol=1e-12)
        assert kern.energy(x, P) == pytest.approx(float(f["energy"](x[:3], x[3:], P)), rel=1e-12)
        np.testing.assert_allclose(kern.departure_point(x[0], P),
                                   np.array(f["departure_point"](x[:3], P)).ravel(), atol=1e-15)


def test_forward_and_inverse_dynamics_are_inverse() -> None:
    rng = np.random.default_rng(7)
    for i in range(0, N, 20):
        q, qd = Q[:, i], QD[:, i]
        tau = np.array([rng.uniform(-5, 5), 0.0, -rng.uniform(0, 5)])
        qdd = MODEL.forward_dynamics(q, qd, tau[0], -tau[2])
        np.testing.assert_allclose(MODEL.inverse_dynamics(q, qd, qdd), tau, atol=1e-10)


def test_linearising_law_gives_commanded_output_accelerations() -> None:
    xs = random_states(N, seed=11, q2_span=1.2)  # b21 > 0 away from a folded-back tether
    rng = np.random.default_rng(12)
    us = rng.uniform(-50, 50, (N, 2))
    worst, worst_printed = 0.0, 0.0
    law = functions()["linearising_law"]
    for x, (u2, u3) in zip(xs, us, strict=True):
        tau1, f3 = kern.linearising_law(x, u2, u3, P)
        qdd = np.array(kern.forward_dynamics(x, tau1, f3, P))
        worst = max(worst, abs(qdd[1] - u2), abs(qdd[2] - u3))
        np.testing.assert_allclose(np.array(law(x[:3], x[3:], [u2, u3], P)).ravel(), [tau1, f3],
                                   rtol=1e-9, atol=1e-9)
        # closed-loop q1dd of ERRATA A7
        b11, b21, b13, b22, b33 = kern.mass_matrix(x[1], x[2], P)
        g2 = kern.gamma(x, P)[1]
        assert qdd[0] == pytest.approx((g2 - b22 * u2) / b21, rel=1e-9, abs=1e-9)
        # the printed law (A5: constant term of tau1, A6: sign of f3) misses
        g1, g2, g3 = kern.gamma(x, P)
        tau1_p = tau1 - (g2 * b11 - g1 * b21) / b21 + (g1 * b21 + g2 * b11) / b21
        qdd_p = np.array(kern.forward_dynamics(x, tau1_p, -f3, P))
        worst_printed = max(worst_printed, abs(qdd_p[1] - u2), abs(qdd_p[2] - u3))
    assert worst < 1e-9
    assert worst_printed > 1.0


def test_zero_dynamics_is_eq3_pendulum() -> None:
    assert PARAMS.beta == pytest.approx(11.7, abs=0.05)
    for q1 in np.linspace(-1.5, 1.5, 7):
        x = np.array([q1, 0.0, PARAMS.q3bar, 2.0, 0.0, 0.0])
        tau1, f3 = kern.linearising_law(x, 0.0, 0.0, P)
        qdd = kern.forward_dynamics(x, tau1, f3, P)
        assert qdd[0] == pytest.approx(-PARAMS.beta * np.sin(q1), rel=1e-10, abs=1e-12)


@jit
def _free_run(x: np.ndarray, P: np.ndarray, h: float, n: int, braked: bool) -> float:
    work = np.empty((5, 6))
    e0 = kern.energy(x, P)
    worst = 0.0
    for _ in range(n):
        kern.rk4_advance(x, 0.0, 0.0, braked, P, h, 1, work)
        worst = max(worst, abs(kern.energy(x, P) - e0))
    return worst / abs(e0)


@pytest.mark.parametrize("braked", [False, True])
def test_zero_input_energy_drift_over_10_s(braked: bool) -> None:
    rng = np.random.default_rng(21)
    for _ in range(3):
        x = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(0.3, 0.8),
                      rng.uniform(-3, 3), rng.uniform(-3, 3), 0.0 if braked else rng.uniform(0, 2)])
        drift = _free_run(x, P, 1e-4, 100_000, braked)
        assert drift < 1e-8


def test_rk4_plant_agrees_with_dop853_on_casadi_model() -> None:
    x0 = np.array([0.4, -0.2, 0.5, 1.0, -2.0, 0.5])
    fd = functions()["forward_dynamics"]

    def f(_t: float, z: np.ndarray) -> np.ndarray:
        return np.concatenate([z[3:], np.array(fd(z[:3], z[3:], [0.0, 0.0, 0.0], P)).ravel()])

    sol = solve_ivp(f, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    x = x0.copy()
    kern.rk4_advance(x, 0.0, 0.0, False, P, 1e-4, 10_000, np.empty((5, 6)))
    np.testing.assert_allclose(x, sol.y[:, -1], atol=1e-8)
    e = [kern.energy(np.ascontiguousarray(z), P) for z in sol.y.T]
    assert np.ptp(e) / abs(e[0]) < 1e-8


def test_brake_impulse_locks_the_tether_and_pulls() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.3, 2.0),
                      rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(0.1, 5.0)])
        before = x.copy()
        impulse = kern.brake_impulse(x, P)
        assert x[5] == 0.0 and impulse > 0.0
        B = MODEL.mass_matrix(x[:3])
        dp = B @ (x[3:] - before[3:])  # generalised impulse: joint 3 only, a pull (-f3 dt < 0)
        np.testing.assert_allclose(dp[:2], 0.0, atol=1e-12)
        assert dp[2] == pytest.approx(-impulse, rel=1e-12)
        assert kern.energy(x, P) < kern.energy(before, P)  # plastic lock dissipates


@pytest.mark.parametrize(("key", "value"), [("m1", "-1"), ("I1", "-0.01"), ("m3", "0"),
                                            ("I3", "-1e-6"), ("q3bar", "0"), ("a1", "0"),
                                            ("g", "-9.81")])
def test_bad_parameters_name_the_field(key: str, value: str) -> None:
    with pytest.raises(ParameterError, match=f"model.{key}"):
        load_problem_file("planar_manipulator", {key: value})
    with pytest.raises(ParameterError, match=f"model.{key}"):
        PlanarManipulatorParams(**{key: float(value)})


def test_problem_file_defaults_are_table_two() -> None:
    pf = load_problem_file("planar_manipulator")
    m = pf.section("model")
    assert (m["y_base"], m["a1"], m["m1"], m["I1"], m["m3"], m["I3"], m["q3bar"]) == (
        1.695, 0.342, 1.1105, 0.0216, 0.084, 1.344e-5, 0.495)
    assert m["l1"] == pytest.approx(m["a1"] / 2)
    assert PlanarManipulatorParams.from_mapping(m) == PARAMS
