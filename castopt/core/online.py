"""Numba kernels of the online steering solver (Sec. II-B-2): flight, Gauss-Newton, variation.

Plain floats and float arrays only; no allocation in any function of this module (the caller
passes every work array), so the online step runs in a few microseconds.

The flight is the tethered point mass of :mod:`castopt.core.planar_tether` (Eq. 9 corrected,
``p'' = -g e_y - (u/m) (p - H)/|p - H|``) under a *constant* tension ``u`` with the forward
sensitivity ``s = d xi / d u`` only (8 states instead of the 24 of
:func:`castopt.core.planar_tether.flight_endpoint`). The terminal point has the same definition:
closest approach to the target on ``[0, t_end]``, ``t_end`` the landing or the horizon; its
derivative is ``d pf/du = s + v d tf/du`` with ``d tf/du = -(s . v + (p - p_t) . s_v) / (|v|^2 +
(p - p_t) . a)`` at an interior closest approach and ``-s_y / yd`` on the ground.

The variational step (:func:`variational_step`) is the paper's "nominal constant tension from the
lookup table plus a small variation": the table row interpolated at the query holds the nominal
tension ``u0``, the nominal state ``xi0`` (relative to its departure point), the nominal terminal
point ``pf0``, its sensitivities ``A = d pf / d xi`` (2 x 4), ``b = d pf / d u`` and the terminal
velocity ``vf``. The local problem

    min over (du, dt)  | pf0 + A dxi + b du + vf dt - p_t |^2,   0 <= u0 + du <= u_max

is convex (a least-squares problem in two variables, one of them bounded); its solution is
closed-form: project ``vf`` out, ``du = -(r' . b') / |b'|^2``, clip. Then Gauss-Newton steps on the
exact flight model refine ``u`` while the budget of RK4 steps lasts.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.interp import INSIDE_NO_VALID, OUTSIDE, interp_point
from castopt.core.jit import jit

#: Layout of a nominal-table row (see :mod:`castopt.online.table`).
ROW_U, ROW_XI, ROW_PF, ROW_A, ROW_B, ROW_VF = 0, 1, 5, 7, 15, 17
ROW_SIZE = 19
#: Size of the lean augmented flight state (state + d state / d u).
NL = 8

#: ``flight_u`` end codes (same meaning as :mod:`castopt.core.planar_tether`'s ``END_*``).
END_INTERIOR, END_GROUND, END_HORIZON, END_START = 0, 1, 2, 3

#: Status bits of :func:`variational_step` (combined with ``|``).
ST_TABLE = 1          # nominal from an interpolated table entry
ST_OUTSIDE = 2        # query outside the table: nominal from the nearest entry (clamped query)
ST_NO_ENTRY = 4       # no valid neighbouring entry: started from the fallback tension
ST_CLIPPED = 8        # the tension hit a bound
ST_CONVERGED = 16     # Newton refinement converged (|du| below tolerance)
ST_BUDGET = 32        # the refinement budget ended before convergence
ST_NONFINITE = 64     # a non-finite intermediate value was met; the last finite tension is kept
ST_FLIGHT_FAIL = 128  # the flight could not be evaluated (start at H, below ground, ...)


@jit
def _rhs_u(z: np.ndarray, u: float, hx: float, hy: float, m: float, g: float,
           out: np.ndarray) -> None:
    dx, dy = z[0] - hx, z[1] - hy
    r = math.sqrt(dx * dx + dy * dy)
    nx, ny = dx / r, dy / r
    k = u / (m * r)
    out[0] = z[2]
    out[1] = z[3]
    out[2] = -k * dx
    out[3] = -g - k * dy
    out[4] = z[6]
    out[5] = z[7]
    out[6] = -k * (1.0 - nx * nx) * z[4] + k * nx * ny * z[5] - nx / m
    out[7] = k * nx * ny * z[4] - k * (1.0 - ny * ny) * z[5] - ny / m


@jit
def rk4_u(z: np.ndarray, u: float, h: float, hx: float, hy: float, m: float, g: float,
          out: np.ndarray, work: np.ndarray) -> None:
    """One RK4 step of length ``h`` of (state, d state/du) from ``z`` into ``out``.

    ``work`` is a (5, 8) array.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    _rhs_u(z, u, hx, hy, m, g, k1)
    for i in range(NL):
        tmp[i] = z[i] + 0.5 * h * k1[i]
    _rhs_u(tmp, u, hx, hy, m, g, k2)
    for i in range(NL):
        tmp[i] = z[i] + 0.5 * h * k2[i]
    _rhs_u(tmp, u, hx, hy, m, g, k3)
    for i in range(NL):
        tmp[i] = z[i] + h * k3[i]
    _rhs_u(tmp, u, hx, hy, m, g, k4)
    for i in range(NL):
        out[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@jit
def _phi(z: np.ndarray, tx: float, ty: float) -> float:
    return (z[0] - tx) * z[2] + (z[1] - ty) * z[3]


@jit
def _locate_u(z0: np.ndarray, u: float, h: float, hx: float, hy: float, m: float, g: float,
              tx: float, ty: float, kind: int, f_lo: float, f_hi: float, out: np.ndarray,
              work: np.ndarray) -> float:
    """Step length in ``(0, h]`` where ``phi`` (kind 0) or ``y - ty`` (kind 1) vanishes."""
    lo, hi = 0.0, h
    flo, fhi = f_lo, f_hi
    tau = h
    for _ in range(60):
        tau = hi - fhi * (hi - lo) / (fhi - flo)
        if not (lo < tau < hi):
            tau = 0.5 * (lo + hi)
        rk4_u(z0, u, tau, hx, hy, m, g, out, work)
        f = _phi(out, tx, ty) if kind == 0 else out[1] - ty
        if abs(f) < 1e-14 or hi - lo < 1e-14:
            break
        if (f < 0.0) == (flo < 0.0):
            lo, flo = tau, f
            fhi *= 0.5
        else:
            hi, fhi = tau, f
            flo *= 0.5
    return tau


@jit
def flight_u(xi: np.ndarray, u: float, hx: float, hy: float, tx: float, ty: float, m: float,
             g: float, y_ground: float, horizon: float, h: float, out: np.ndarray,
             work: np.ndarray) -> int:
    """Terminal point of the constant-tension flight from ``xi`` and its derivative in ``u``.

    Parameters
    ----------
    xi
        Start ``(x, y, xd, yd)``; must be above the ground and away from ``H``.
    u, hx, hy, tx, ty, m, g, y_ground, horizon, h
        Tension [N], departure point, target, mass, gravity, ground height, largest remaining
        flight time, RK4 step [s].
    out
        (9,) written: ``x_f, y_f, dx_f/du, dy_f/du, tf, min_rdot, xd_f, yd_f, steps``.
    work
        (9, 8) work array.

    Returns
    -------
    int
        End code (``END_*``), or -1 when the start is invalid (then ``out`` is NaN).
    """
    z, zn, ze, best = work[5], work[6], work[7], work[8]
    w5 = work[0:5]
    dx0, dy0 = xi[0] - hx, xi[1] - hy
    r0 = math.sqrt(dx0 * dx0 + dy0 * dy0)
    if not (r0 > 1e-9 and xi[1] >= y_ground and horizon > 0.0 and h > 0.0):
        for i in range(9):
            out[i] = math.nan
        return -1
    for i in range(4):
        z[i] = xi[i]
        z[4 + i] = 0.0
    for i in range(NL):
        best[i] = z[i]
    best_d = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
    best_t = 0.0
    best_kind = END_START
    min_rd = (dx0 * z[2] + dy0 * z[3]) / r0
    best_rd = min_rd
    phi0 = _phi(z, tx, ty)
    t = 0.0
    steps = int(math.ceil(horizon / h - 1e-9))
    if steps < 1:
        steps = 1
    hh = horizon / steps
    nstep = 0
    for k in range(steps):
        rk4_u(z, u, hh, hx, hy, m, g, zn, w5)
        nstep += 1
        phi1 = _phi(zn, tx, ty)
        if zn[1] < y_ground:
            tau = _locate_u(z, u, hh, hx, hy, m, g, tx, y_ground, 1, z[1] - y_ground,
                            zn[1] - y_ground, ze, w5)
            phig = _phi(ze, tx, ty)
            if phi0 < 0.0 and phig > 0.0:
                tc = _locate_u(z, u, tau, hx, hy, m, g, tx, ty, 0, phi0, phig, zn, w5)
                d = (zn[0] - tx) ** 2 + (zn[1] - ty) ** 2
                if d < best_d:
                    for i in range(NL):
                        best[i] = zn[i]
                    best_d, best_t, best_kind, best_rd = d, t + tc, END_INTERIOR, min_rd
            d = (ze[0] - tx) ** 2 + (ze[1] - ty) ** 2
            if d < best_d:
                for i in range(NL):
                    best[i] = ze[i]
                best_d, best_t, best_kind, best_rd = d, t + tau, END_GROUND, min_rd
            break
        if phi0 < 0.0 and phi1 >= 0.0:
            tc = _locate_u(z, u, hh, hx, hy, m, g, tx, ty, 0, phi0, phi1, ze, w5)
            d = (ze[0] - tx) ** 2 + (ze[1] - ty) ** 2
            if d < best_d:
                for i in range(NL):
                    best[i] = ze[i]
                best_d, best_t, best_kind, best_rd = d, t + tc, END_INTERIOR, min_rd
        for i in range(NL):
            z[i] = zn[i]
        t += hh
        phi0 = phi1
        ddx, ddy = z[0] - hx, z[1] - hy
        rd = (ddx * z[2] + ddy * z[3]) / math.sqrt(ddx * ddx + ddy * ddy)
        if rd < min_rd:
            min_rd = rd
        if k == steps - 1:
            d = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
            if d < best_d:
                for i in range(NL):
                    best[i] = z[i]
                best_d, best_t, best_kind, best_rd = d, t, END_HORIZON, min_rd
    # terminal derivative in u
    dx, dy = best[0] - hx, best[1] - hy
    r = math.sqrt(dx * dx + dy * dy)
    kk = u / (m * r)
    ax, ay = -kk * dx, -g - kk * dy
    rx, ry = best[0] - tx, best[1] - ty
    vx, vy = best[2], best[3]
    sx, sy, svx, svy = best[4], best[5], best[6], best[7]
    if best_kind == END_INTERIOR:
        den = vx * vx + vy * vy + rx * ax + ry * ay
        dtf = -(sx * vx + sy * vy + rx * svx + ry * svy) / den if den != 0.0 else 0.0
    elif best_kind == END_GROUND:
        dtf = -sy / vy if vy != 0.0 else 0.0
    else:
        dtf = 0.0
    out[0] = best[0]
    out[1] = best[1]
    out[2] = sx + vx * dtf
    out[3] = sy + vy * dtf
    out[4] = best_t
    out[5] = best_rd
    out[6] = vx
    out[7] = vy
    out[8] = nstep
    return best_kind


@jit
def gauss_newton(xi: np.ndarray, u0: float, hx: float, hy: float, tx: float, ty: float,
                 m: float, g: float, y_ground: float, horizon: float, h: float, u_max: float,
                 max_steps: int, tol_u: float, out: np.ndarray,
                 work: np.ndarray) -> tuple[float, int, int, int]:
    """Projected Gauss-Newton on ``J(u) = |pf(u) - p_t|^2`` over ``[0, u_max]`` from ``u0``.

    Each iteration costs one :func:`flight_u` (plus at most three halvings when a step does not
    decrease ``J``). It stops when ``|du| < tol_u``, at a bound whose gradient points outwards,
    or when the next flight would exceed ``max_steps`` RK4 steps in total (the time budget);
    then the last Gauss-Newton step is taken without a verifying flight.

    Returns
    -------
    u, iterations, rk4_steps, state
        The tension, Gauss-Newton iterations done, RK4 steps spent, and 1 converged / 0 budget
        ended / -1 the flight could not be evaluated. ``out`` holds the last flight's result
        at ``u``.
    """
    u = min(max(u0, 0.0), u_max)
    spent = 0
    code = flight_u(xi, u, hx, hy, tx, ty, m, g, y_ground, horizon, h, out, work)
    if code < 0:
        return u, 0, 0, -1
    spent += int(out[8])
    per = int(out[8]) + 1
    j = (out[0] - tx) ** 2 + (out[1] - ty) ** 2
    it = 0
    while True:
        rx, ry = out[0] - tx, out[1] - ty
        bx, by = out[2], out[3]
        bb = bx * bx + by * by
        if not (bb > 0.0) or not math.isfinite(bb):
            return u, it, spent, 1
        du = -(rx * bx + ry * by) / bb
        cand = min(max(u + du, 0.0), u_max)
        if abs(cand - u) < tol_u:
            return u, it, spent, 1
        if spent + per > max_steps:
            # no time for another flight: take the Gauss-Newton step unverified (quadratic
            # convergence near the optimum); out still holds the flight at the previous u
            if math.isfinite(cand):
                u = cand
            return u, it + 1, spent, 0
        u_prev, j_prev = u, j
        accepted = False
        for _ in range(4):
            code = flight_u(xi, cand, hx, hy, tx, ty, m, g, y_ground, horizon, h, out, work)
            spent += int(out[8])
            it += 1
            jc = (out[0] - tx) ** 2 + (out[1] - ty) ** 2
            if code >= 0 and jc <= j_prev:
                u, j = cand, jc
                accepted = True
                break
            cand = 0.5 * (cand + u_prev)
            if spent + per > max_steps:
                break
        if not accepted:
            # restore the flight at the kept tension
            flight_u(xi, u_prev, hx, hy, tx, ty, m, g, y_ground, horizon, h, out, work)
            spent += int(out[8])
            return u_prev, it, spent, 0 if spent + per > max_steps else 1


@jit
def lookup_nominal(axes: np.ndarray, offsets: np.ndarray, sizes: np.ndarray,
                   values: np.ndarray, valid: np.ndarray, q: np.ndarray, qc: np.ndarray,
                   row: np.ndarray, work_i: np.ndarray, work_f: np.ndarray) -> int:
    """Interpolated nominal row at ``q``; a query outside the grid is clamped (``qc``).

    Returns the :func:`castopt.core.interp.interp_point` code of the (clamped) query, plus 8 when
    the query had to be clamped.
    """
    d = sizes.shape[0]
    clamped = 0
    for k in range(d):
        lo = axes[offsets[k]]
        hi = axes[offsets[k] + sizes[k] - 1]
        v = q[k]
        if not (v >= lo):
            v = lo
            clamped = 8
        elif not (v <= hi):
            v = hi
            clamped = 8
        qc[k] = v
    code = interp_point(axes, offsets, sizes, values, valid, qc, row, work_i, work_f)
    return code + clamped


@jit
def variational_correction(row: np.ndarray, dxi: np.ndarray, rtx: float, rty: float,
                           u_max: float) -> float:
    """Solution of the local convex problem (module docstring) for a nominal ``row``.

    ``dxi`` is the state's deviation from the nominal (both relative to their departure
    points); ``(rtx, rty)`` the target relative to the departure point. Returns ``u`` clipped
    to ``[0, u_max]`` (NaN when the row is not finite).
    """
    rx = row[ROW_PF] - rtx
    ry = row[ROW_PF + 1] - rty
    for j in range(4):
        rx += row[ROW_A + j] * dxi[j]
        ry += row[ROW_A + 4 + j] * dxi[j]
    bx, by = row[ROW_B], row[ROW_B + 1]
    vx, vy = row[ROW_VF], row[ROW_VF + 1]
    vv = vx * vx + vy * vy
    if vv > 0.0:
        # free terminal time: remove the component along the terminal velocity
        cr = (rx * vx + ry * vy) / vv
        cb = (bx * vx + by * vy) / vv
        rx, ry = rx - cr * vx, ry - cr * vy
        bx, by = bx - cb * vx, by - cb * vy
    bb = bx * bx + by * by
    du = -(rx * bx + ry * by) / bb if bb > 1e-12 else 0.0
    u = row[ROW_U] + du
    if not math.isfinite(u):
        return math.nan
    return min(max(u, 0.0), u_max)


@jit
def variational_step(axes: np.ndarray, offsets: np.ndarray, sizes: np.ndarray,
                     values: np.ndarray, valid: np.ndarray, q: np.ndarray, xi: np.ndarray,
                     hx: float, hy: float, nhx: float, nhy: float, tx: float, ty: float,
                     m: float, g: float, y_ground: float, horizon: float, h: float,
                     u_max: float, u_fallback: float, budget_steps: int,
                     outside_budget_steps: int, tol_u: float, out: np.ndarray,
                     work: np.ndarray, row: np.ndarray, qc: np.ndarray, work_i: np.ndarray,
                     work_f: np.ndarray, dxi: np.ndarray) -> int:
    """One online step: table nominal + variational correction + Newton refinement.

    Parameters
    ----------
    axes, offsets, sizes, values, valid
        The nominal table in the layout of :func:`castopt.core.interp.interp_point` (rows of
        :data:`ROW_SIZE` values).
    q
        The table query (its axes' coordinates).
    xi, hx, hy
        Current flight state and departure point; ``nhx, nhy`` the nominal entry's departure
        point (the row is relative to it: the dynamics are invariant under translation).
    tx, ty
        Target.
    m, g, y_ground, horizon, h, u_max
        Flight model, largest remaining flight time, RK4 step, tension bound.
    u_fallback
        Tension to start from when the table gives no value (the last command).
    budget_steps, outside_budget_steps
        RK4 steps the refinement may spend inside / outside the table's domain.
    tol_u
        Convergence tolerance of the refinement [N].
    out
        (12,) written: ``u, u_table, u_variational, x_f, y_f, tf, min_rdot, iterations,
        rk4_steps, miss, 0, 0``.
    work, row, qc, work_i, work_f, dxi
        Work arrays: (9, 8), (ROW_SIZE,), (d,), (d,) int64, (d,), (4,).

    Returns
    -------
    int
        Status bits ``ST_*``. ``out[0]`` is always finite and in ``[0, u_max]``.
    """
    status = 0
    uf = u_fallback if math.isfinite(u_fallback) else 0.0
    uf = min(max(uf, 0.0), u_max)
    code = lookup_nominal(axes, offsets, sizes, values, valid, q, qc, row, work_i, work_f)
    outside = code >= 8
    if outside:
        status |= ST_OUTSIDE
        code -= 8
    u_tab = math.nan
    u_var = math.nan
    if code == INSIDE_NO_VALID or code == OUTSIDE:
        status |= ST_NO_ENTRY
        u = uf
    else:
        status |= ST_TABLE
        u_tab = row[ROW_U]
        dxi[0] = (xi[0] - hx) - row[ROW_XI]
        dxi[1] = (xi[1] - hy) - row[ROW_XI + 1]
        dxi[2] = xi[2] - row[ROW_XI + 2]
        dxi[3] = xi[3] - row[ROW_XI + 3]
        u_var = variational_correction(row, dxi, tx - hx, ty - hy, u_max)
        if math.isfinite(u_var):
            u = u_var
        else:
            status |= ST_NONFINITE
            u = uf if not math.isfinite(u_tab) else min(max(u_tab, 0.0), u_max)
    budget = outside_budget_steps if (outside or (status & ST_NO_ENTRY)) else budget_steps
    its = 0
    spent = 0
    if budget > 0:
        ur, its, spent, conv = gauss_newton(xi, u, hx, hy, tx, ty, m, g, y_ground, horizon, h,
                                            u_max, budget, tol_u, out[3:12], work)
        if conv < 0:
            status |= ST_FLIGHT_FAIL
        elif math.isfinite(ur):
            u = ur
            status |= ST_CONVERGED if conv == 1 else ST_BUDGET
        else:
            status |= ST_NONFINITE
    if budget <= 0:
        for i in range(3, 12):
            out[i] = math.nan
    if not math.isfinite(u):
        status |= ST_NONFINITE
        u = uf
    u = min(max(u, 0.0), u_max)
    if u <= 0.0 or u >= u_max:
        status |= ST_CLIPPED
    # out[3:12] holds the flight's (x_f, y_f, dx/du, dy/du, tf, min_rdot, vx, vy, steps):
    xf, yf, tf, rd = out[3], out[4], out[7], out[8]
    out[0] = u
    out[1] = u_tab
    out[2] = u_var
    out[3] = xf
    out[4] = yf
    out[5] = tf
    out[6] = rd
    out[7] = its
    out[8] = spent
    out[9] = math.hypot(xf - tx, yf - ty) if budget > 0 else math.nan
    out[10] = 0.0
    out[11] = 0.0
    return status
