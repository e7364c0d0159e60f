"""Numba kernels of the DAVIDE flight (Eq. 12 with the geometry of :mod:`castopt.models.davide`).

Plain floats and arrays only. The attachment points are passed explicitly as a ``(3, 3)`` array
(one point per row), so these kernels do not re-derive the geometry; the model module builds them.
"""

from __future__ import annotations

import numpy as np

from castopt.core.jit import jit


@jit
def davide_rhs(x: np.ndarray, u: np.ndarray, attach: np.ndarray, m: float, g: float,
               out: np.ndarray) -> None:
    """``out = xdot`` for state ``x = (p, v)``, tensions ``u`` and attachment points ``attach``."""
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    ax = 0.0
    ay = 0.0
    az = 0.0
    for i in range(3):
        dx = x[0] - attach[i, 0]
        dy = x[1] - attach[i, 1]
        dz = x[2] - attach[i, 2]
        inv = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
        ax -= u[i] * dx * inv
        ay -= u[i] * dy * inv
        az -= u[i] * dz * inv
    out[3] = ax / m
    out[4] = ay / m
    out[5] = az / m - g


@jit
def rk4_piecewise(x0: np.ndarray, durations: np.ndarray, levels: np.ndarray, attach: np.ndarray,
                  m: float, g: float, steps_per_arc: int) -> np.ndarray:
    """Integrate piecewise-constant tensions arc by arc with fixed-step RK4.

    Parameters
    ----------
    x0
        Initial state (6,).
    durations
        Arc durations (n_arcs,), each >= 0.
    levels
        Tensions on each arc (n_arcs, 3).
    attach
        Attachment points (3, 3), one per row.
    m, g
        Mass and gravity.
    steps_per_arc
        RK4 steps on every arc (the step adapts to the arc's length; controls are smooth on it).

    Returns
    -------
    ndarray
        States at the arc boundaries, ``(n_arcs + 1, 6)``.
    """
    n = durations.shape[0]
    out = np.empty((n + 1, 6))
    x = x0.copy()
    out[0] = x
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    tmp = np.empty(6)
    for a in range(n):
        h = durations[a] / steps_per_arc
        u = levels[a]
        for _ in range(steps_per_arc):
            davide_rhs(x, u, attach, m, g, k1)
            for j in range(6):
                tmp[j] = x[j] + 0.5 * h * k1[j]
            davide_rhs(tmp, u, attach, m, g, k2)
            for j in range(6):
                tmp[j] = x[j] + 0.5 * h * k2[j]
            davide_rhs(tmp, u, attach, m, g, k3)
            for j in range(6):
                tmp[j] = x[j] + h * k3[j]
            davide_rhs(tmp, u, attach, m, g, k4)
            for j in range(6):
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        out[a + 1] = x
    return out


@jit
def rk4_grid(x0: np.ndarray, t_grid: np.ndarray, controls: np.ndarray, attach: np.ndarray,
             m: float, g: float, substeps: int) -> np.ndarray:
    """Integrate tensions held on the intervals of ``t_grid``; states at the grid nodes.

    ``controls[i]`` acts on ``[t_grid[i], t_grid[i+1])``; each interval gets ``substeps`` RK4 steps.
    """
    return rk4_piecewise(x0, t_grid[1:] - t_grid[:-1], controls, attach, m, g, substeps)


@jit
def bounded_lsq3(A: np.ndarray, b: np.ndarray, lo: float, hi: float, out: np.ndarray) -> None:
    """``out = argmin |A u - b|`` over ``lo <= u_i <= hi`` for a ``(3, 3)`` ``A``.

    Projected coordinate descent on the normal equations (a strictly convex box-constrained QP
    when ``A`` is regular); 60 sweeps are far more than a 3-variable problem needs.
    """
    Q = A.T @ A
    c = A.T @ b
    for i in range(3):
        out[i] = min(max(0.5 * (lo + hi), lo), hi)
    for _ in range(60):
        for i in range(3):
            if Q[i, i] <= 0.0:
                continue
            r = c[i] - (Q[i, 0] * out[0] + Q[i, 1] * out[1] + Q[i, 2] * out[2])
            out[i] = min(max(out[i] + r / Q[i, i], lo), hi)


@jit
def pd_seed_flight(x0: np.ndarray, target: np.ndarray, attach: np.ndarray, m: float, g: float,
                   u_lo: float, u_hi: float, w: float, zeta: float, dt: float,
                   xs: np.ndarray, us: np.ndarray) -> int:
    """Fly a saturated PD law towards ``target`` and return the step closest to it at rest.

    At each step of length ``dt`` the tensions are the bounded least-squares fit of the PD
    acceleration ``-w^2 (p - target) - 2 zeta w v`` (gravity compensated); the state is advanced by
    two RK4 steps. ``xs`` (``(n + 1, 6)``) and ``us`` (``(n, 3)``) receive the flight; the return
    value is the index of the state nearest to ``(target, 0)``.
    """
    n = us.shape[0]
    G = np.empty((3, 3))
    a_des = np.empty(3)
    u = np.empty(3)
    xs[0] = x0
    best, best_err = 0, np.inf
    for k in range(n):
        x = xs[k]
        for i in range(3):
            dx = x[0] - attach[i, 0]
            dy = x[1] - attach[i, 1]
            dz = x[2] - attach[i, 2]
            inv = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
            G[0, i] = -dx * inv / m
            G[1, i] = -dy * inv / m
            G[2, i] = -dz * inv / m
        for j in range(3):
            a_des[j] = -w * w * (x[j] - target[j]) - 2.0 * zeta * w * x[3 + j]
        a_des[2] += g
        bounded_lsq3(G, a_des, u_lo, u_hi, u)
        us[k] = u
        dur = np.array([dt])
        xs[k + 1] = rk4_piecewise(x, dur, us[k:k + 1], attach, m, g, 2)[-1]
        err = 0.0
        for j in range(3):
            err += (xs[k + 1, j] - target[j]) ** 2 + xs[k + 1, 3 + j] ** 2
        if err < best_err:
            best, best_err = k + 1, err
    return best
