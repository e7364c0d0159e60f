"""Numba kernels of the planar casting manipulator (see :mod:`castopt.models.planar_manipulator`).

Plain floats and float arrays only. ``P`` is the parameter vector in the order
``(x_base, y_base, a1, l1, m1, I1, m3, I3, g)``; a state ``x`` is ``(q1, q2, q3, q1d, q2d, q3d)``.
The closed forms below are the symbolic derivation of the model module written out (the tests
compare both over random states):

- ``B``: ``b11 = I1 + I3 + m1 l1^2 + m3 (a1^2 + q3^2 + 2 a1 q3 C2)``, ``b12 = I3 + m3 (q3^2 +
  a1 q3 C2)``, ``b13 = m3 a1 S2``, ``b22 = I3 + m3 q3^2``, ``b23 = 0``, ``b33 = m3``;
- ``h = C qd``: ``h1 = -m3 a1 q3 S2 q2d (2 q1d + q2d) + 2 m3 (q3 + a1 C2) q3d (q1d + q2d)``,
  ``h2 = m3 a1 q3 S2 q1d^2 + 2 m3 q3 q3d (q1d + q2d)``,
  ``h3 = -m3 (a1 C2 q1d^2 + q3 (q1d + q2d)^2)``;
- ``G = (m1 g l1 S1 + m3 g (a1 S1 + q3 S12), m3 g q3 S12, -m3 g C12)``.

Two modes: *free* (``q3`` driven by ``-f3``) and *braked* (``q3`` locked, ``f3`` is then the
constraint force the brake and tether carry).
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.jit import jit

XB, YB, A1, L1, M1, I1, M3, I3, GRAV = range(9)


@jit
def mass_matrix(q2: float, q3: float, P: np.ndarray) -> tuple[float, float, float, float, float]:
    """Entries ``(b11, b12, b13, b22, b33)`` of ``B`` (``b23 = 0``; depends on q2, q3 only)."""
    a1, m3 = P[A1], P[M3]
    c2 = math.cos(q2)
    b11 = P[I1] + P[I3] + P[M1] * P[L1] ** 2 + m3 * (a1 * a1 + q3 * q3 + 2.0 * a1 * q3 * c2)
    b12 = P[I3] + m3 * (q3 * q3 + a1 * q3 * c2)
    b13 = m3 * a1 * math.sin(q2)
    b22 = P[I3] + m3 * q3 * q3
    return b11, b12, b13, b22, m3


@jit
def gamma(x: np.ndarray, P: np.ndarray) -> tuple[float, float, float]:
    """``gamma = -(C qd + G)`` of Eq. 2."""
    q1, q2, q3, w1, w2, w3 = x[0], x[1], x[2], x[3], x[4], x[5]
    a1, m3, g = P[A1], P[M3], P[GRAV]
    s2, c2 = math.sin(q2), math.cos(q2)
    s1 = math.sin(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    w12 = w1 + w2
    h1 = -m3 * a1 * q3 * s2 * w2 * (2.0 * w1 + w2) + 2.0 * m3 * (q3 + a1 * c2) * w3 * w12
    h2 = m3 * a1 * q3 * s2 * w1 * w1 + 2.0 * m3 * q3 * w3 * w12
    h3 = -m3 * (a1 * c2 * w1 * w1 + q3 * w12 * w12)
    g1 = P[M1] * g * P[L1] * s1 + m3 * g * (a1 * s1 + q3 * s12)
    g2 = m3 * g * q3 * s12
    g3 = -m3 * g * c12
    return -(h1 + g1), -(h2 + g2), -(h3 + g3)


@jit
def terms(x: np.ndarray, P: np.ndarray) -> tuple[float, float, float, float, float,
                                                  float, float, float]:
    """``(b11, b12, b13, b22, b33, gamma1, gamma2, gamma3)`` with four trigonometric calls.

    The same expressions as :func:`mass_matrix` and :func:`gamma` (``S12``, ``C12`` by the
    addition theorems); the hot path of the integrator.
    """
    q3, w1, w2, w3 = x[2], x[3], x[4], x[5]
    a1, m3, g = P[A1], P[M3], P[GRAV]
    s1, c1 = math.sin(x[0]), math.cos(x[0])
    s2, c2 = math.sin(x[1]), math.cos(x[1])
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    b11 = P[I1] + P[I3] + P[M1] * P[L1] ** 2 + m3 * (a1 * a1 + q3 * q3 + 2.0 * a1 * q3 * c2)
    b12 = P[I3] + m3 * (q3 * q3 + a1 * q3 * c2)
    b13 = m3 * a1 * s2
    b22 = P[I3] + m3 * q3 * q3
    w12 = w1 + w2
    h1 = -m3 * a1 * q3 * s2 * w2 * (2.0 * w1 + w2) + 2.0 * m3 * (q3 + a1 * c2) * w3 * w12
    h2 = m3 * a1 * q3 * s2 * w1 * w1 + 2.0 * m3 * q3 * w3 * w12
    h3 = -m3 * (a1 * c2 * w1 * w1 + q3 * w12 * w12)
    g1 = P[M1] * g * P[L1] * s1 + m3 * g * (a1 * s1 + q3 * s12)
    g2 = m3 * g * q3 * s12
    g3 = -m3 * g * c12
    return b11, b12, b13, b22, m3, -(h1 + g1), -(h2 + g2), -(h3 + g3)


@jit
def forward_dynamics(x: np.ndarray, tau1: float, f3: float,
                     P: np.ndarray) -> tuple[float, float, float]:
    """``qdd`` of Eq. 2 with ``tau = (tau1, 0, -f3)`` (tether free to pay out)."""
    b11, b12, b13, b22, b33, g1, g2, g3 = terms(x, P)
    r1, r2, r3 = g1 + tau1, g2, g3 - f3
    # b23 = 0: eliminate qdd2, qdd3 (Schur complement of the lower block, positive since B > 0).
    qdd1 = (r1 - b12 * r2 / b22 - b13 * r3 / b33) / (b11 - b12 * b12 / b22 - b13 * b13 / b33)
    return qdd1, (r2 - b12 * qdd1) / b22, (r3 - b13 * qdd1) / b33


@jit
def braked_dynamics(x: np.ndarray, tau1: float, P: np.ndarray) -> tuple[float, float, float]:
    """``(qdd1, qdd2, f3)`` with ``q3`` locked by the brake (``q3d = 0``, ``qdd3 = 0``).

    ``f3`` is the constraint force on joint 3 (tension carried by tether and brake).
    """
    b11, b12, b13, b22, b33, g1, g2, g3 = terms(x, P)
    r1 = g1 + tau1
    det = b11 * b22 - b12 * b12
    qdd1 = (b22 * r1 - b12 * g2) / det
    qdd2 = (b11 * g2 - b12 * r1) / det
    return qdd1, qdd2, g3 - b13 * qdd1


@jit
def linearising_law(x: np.ndarray, u2: float, u3: float, P: np.ndarray) -> tuple[float, float]:
    """``(tau1, f3)`` with ``q2dd = u2`` and ``q3dd = u3`` (law after Eq. 2, ERRATA A5-A6).

    Singular where ``b21 = 0``. ``f3`` may come out negative; the caller saturates.
    """
    b11, b12, b13, b22, b33 = mass_matrix(x[1], x[2], P)
    g1, g2, g3 = gamma(x, P)
    b21, b23, b31, b32 = b12, 0.0, b13, 0.0
    tau1 = ((b21 * b12 - b11 * b22) / b21 * u2 + (b21 * b13 - b11 * b23) / b21 * u3
            + (g2 * b11 - g1 * b21) / b21)
    f3 = ((b31 * b22 - b21 * b32) / b21 * u2 + (b31 * b23 - b21 * b33) / b21 * u3
          + (g3 * b21 - g2 * b31) / b21)
    return tau1, f3


@jit
def link_hold_torque(x: np.ndarray, qdd1: float, f3: float, P: np.ndarray) -> float:
    """``tau1`` giving link acceleration ``qdd1`` while the tether pulls with ``f3`` (free q3)."""
    b11, b12, b13, b22, b33 = mass_matrix(x[1], x[2], P)
    g1, g2, g3 = gamma(x, P)
    qdd2 = (g2 - b12 * qdd1) / b22
    qdd3 = (g3 - f3 - b13 * qdd1) / b33
    return b11 * qdd1 + b12 * qdd2 + b13 * qdd3 - g1


@jit
def link_hold_torque_braked(x: np.ndarray, qdd1: float, P: np.ndarray) -> float:
    """``tau1`` giving link acceleration ``qdd1`` with ``q3`` locked."""
    b11, b12, b13, b22, b33 = mass_matrix(x[1], x[2], P)
    g1, g2, g3 = gamma(x, P)
    qdd2 = (g2 - b12 * qdd1) / b22
    return b11 * qdd1 + b12 * qdd2 - g1


@jit
def rhs(x: np.ndarray, tau1: float, f3: float, braked: bool, P: np.ndarray,
        out: np.ndarray) -> None:
    """State derivative into ``out`` (length 6)."""
    out[0] = x[3]
    out[1] = x[4]
    if braked:
        a, b, _ = braked_dynamics(x, tau1, P)
        out[2] = 0.0
        out[3], out[4], out[5] = a, b, 0.0
    else:
        a, b, c = forward_dynamics(x, tau1, f3, P)
        out[2] = x[5]
        out[3], out[4], out[5] = a, b, c


@jit
def rk4_advance(x: np.ndarray, tau1: float, f3: float, braked: bool, P: np.ndarray,
                h: float, n: int, work: np.ndarray) -> None:
    """Advance ``x`` in place by ``n`` classical RK4 steps of ``h`` with inputs held.

    ``work`` is scratch space of shape ``(5, 6)``.
    """
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    for _ in range(n):
        rhs(x, tau1, f3, braked, P, k1)
        for i in range(6):
            xs[i] = x[i] + 0.5 * h * k1[i]
        rhs(xs, tau1, f3, braked, P, k2)
        for i in range(6):
            xs[i] = x[i] + 0.5 * h * k2[i]
        rhs(xs, tau1, f3, braked, P, k3)
        for i in range(6):
            xs[i] = x[i] + h * k3[i]
        rhs(xs, tau1, f3, braked, P, k4)
        for i in range(6):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@jit
def brake_impulse(x: np.ndarray, P: np.ndarray) -> float:
    """Lock ``q3`` instantly by the joint-3 impulse that zeroes ``q3d``; return the tension impulse.

    The impulse acts on joint 3 only (``B dqd = e3 lam`` with ``dqd3 = -q3d``), so the link and the
    tether angle receive the velocity change the coupling dictates. The returned tension impulse
    ``-lam`` [N s] is >= 0 when the tether was paying out (``q3d >= 0``).
    """
    b11, b12, b13, b22, b33 = mass_matrix(x[1], x[2], P)
    # Column 3 of B^-1 via cofactors (b23 = 0).
    det = b11 * (b22 * b33) - b12 * (b12 * b33) + b13 * (0.0 - b22 * b13)
    c13 = -b22 * b13 / det
    c23 = b12 * b13 / det
    c33 = (b11 * b22 - b12 * b12) / det
    lam = -x[5] / c33
    x[3] += c13 * lam
    x[4] += c23 * lam
    x[5] = 0.0
    return -lam


@jit
def kinematics(x: np.ndarray, P: np.ndarray) -> tuple[float, float, float, float]:
    """End-effector position and linear velocity ``(x_e, y_e, xd_e, yd_e)`` (Eqs. 6-7)."""
    q1, q2, q3, w1, w2, w3 = x[0], x[1], x[2], x[3], x[4], x[5]
    a1 = P[A1]
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    xe = P[XB] + a1 * s1 + q3 * s12
    ye = P[YB] - a1 * c1 - q3 * c12
    vx = (a1 * c1 + q3 * c12) * w1 + q3 * c12 * w2 + s12 * w3
    vy = (a1 * s1 + q3 * s12) * w1 + q3 * s12 * w2 - c12 * w3
    return xe, ye, vx, vy


@jit
def departure_point(q1: float, P: np.ndarray) -> tuple[float, float]:
    """The point ``H`` where the tether leaves the link."""
    return P[XB] + P[A1] * math.sin(q1), P[YB] - P[A1] * math.cos(q1)


@jit
def flight_state(x: np.ndarray, P: np.ndarray) -> tuple[bool, float, float, float, float,
                                                         float, float]:
    """``(finite, x_e, y_e, xd_e, yd_e, h_x, h_y)``: whether the joint state is finite, the
    end-effector state (:func:`kinematics`) and the departure point (one call for the online
    controllers)."""
    for i in range(6):
        if not math.isfinite(x[i]):
            return False, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan
    xe, ye, vx, vy = kinematics(x, P)
    hx, hy = departure_point(x[0], P)
    return True, xe, ye, vx, vy, hx, hy


@jit
def energy(x: np.ndarray, P: np.ndarray) -> float:
    """Total mechanical energy, potential datum at the ground ``y = 0``."""
    b11, b12, b13, b22, b33 = mass_matrix(x[1], x[2], P)
    w1, w2, w3 = x[3], x[4], x[5]
    T = 0.5 * (b11 * w1 * w1 + b22 * w2 * w2 + b33 * w3 * w3) + b12 * w1 * w2 + b13 * w1 * w3
    q1, q2, q3 = x[0], x[1], x[2]
    y_link = P[YB] - P[L1] * math.cos(q1)
    y_end = P[YB] - P[A1] * math.cos(q1) - q3 * math.cos(q1 + q2)
    return T + P[GRAV] * (P[M1] * y_link + P[M3] * y_end)
