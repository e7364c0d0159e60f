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
point ``pf0``, its sensitivities ``A = d pf / d xi`` (2 x 4), ``b = d pf / d u`` (their parts
across the terminal velocity, see :func:`castopt.online.table.nominal_column`) and the terminal
velocity ``vf``. The local problem::

    min over (du, dt)  | pf0 + A dxi + b du + vf dt - p_t |^2,   0 <= u0 + du <= u_max

is convex (a least-squares problem in two variables, one of them bounded); its solution is
closed-form: project ``vf`` out, ``du = -(r' . b') / |b'|^2``, clip. Then Gauss-Newton steps on the
exact flight model refine ``u`` while the budget of RK4 steps lasts (:func:`gauss_newton`; the
flight is :func:`flight_u`, about 2 us for a 0.7 s flight with 32 ms steps).
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.interp import INSIDE_NO_VALID, OUTSIDE, interp_point
from castopt.core.jit import jit

#: Layout of a nominal-table row (see :mod:`castopt.online.table`).
ROW_U, ROW_XI, ROW_PF, ROW_A, ROW_B, ROW_VF = 0, 1, 5, 7, 15, 17
ROW_SIZE = 19
#: Layout of the ``cfg`` array of :func:`variational_step` (built by :func:`make_cfg`).
CFG_M, CFG_G, CFG_Y_GROUND, CFG_HORIZON, CFG_H, CFG_U_MAX = 0, 1, 2, 3, 4, 5
CFG_BUDGET, CFG_OUTSIDE_BUDGET, CFG_TOL_X = 6, 7, 8
CFG_SIZE = 9
#: Layout of the float work array of :func:`variational_step`.
W_OUT, W_ROW, W_Q, W_QC, W_INTERP, W_DXI, W_FLIGHT, W_XI = 0, 12, 31, 34, 37, 40, 44, 53
WORK_SIZE = 57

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
ST_STALLED = 256      # the refinement found no descent (zero or non-finite d pf/du, halvings)


@jit
def _rhs(z: tuple, u: float, hx: float, hy: float, m: float, g: float) -> tuple:
    """Time derivative of ``(x, y, xd, yd, s_x, s_y, s_xd, s_yd)``, ``s = d state / d u``."""
    x, y, vx, vy, sx, sy, svx, svy = z
    dx, dy = x - hx, y - hy
    r = math.sqrt(dx * dx + dy * dy)
    nx, ny = dx / r, dy / r
    k = u / (m * r)
    kxy = k * nx * ny
    return (vx, vy, -k * dx, -g - k * dy, svx, svy,
            -k * (1.0 - nx * nx) * sx + kxy * sy - nx / m,
            kxy * sx - k * (1.0 - ny * ny) * sy - ny / m)


@jit
def _axpy(z: tuple, a: float, k: tuple) -> tuple:
    return (z[0] + a * k[0], z[1] + a * k[1], z[2] + a * k[2], z[3] + a * k[3],
            z[4] + a * k[4], z[5] + a * k[5], z[6] + a * k[6], z[7] + a * k[7])


@jit
def _rk4(z: tuple, k1: tuple, h: float, u: float, hx: float, hy: float, m: float,
         g: float) -> tuple:
    """One RK4 step of length ``h`` from ``z`` whose derivative ``k1`` is already known."""
    k2 = _rhs(_axpy(z, 0.5 * h, k1), u, hx, hy, m, g)
    k3 = _rhs(_axpy(z, 0.5 * h, k2), u, hx, hy, m, g)
    k4 = _rhs(_axpy(z, h, k3), u, hx, hy, m, g)
    c = h / 6.0
    return (z[0] + c * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            z[1] + c * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            z[2] + c * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            z[3] + c * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            z[4] + c * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            z[5] + c * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            z[6] + c * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
            z[7] + c * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]))


@jit
def _radial_speed(z: tuple, hx: float, hy: float) -> float:
    dx, dy = z[0] - hx, z[1] - hy
    return (dx * z[2] + dy * z[3]) / math.sqrt(dx * dx + dy * dy)


@jit
def _event(kind: int, z: tuple, k: tuple, tx: float, ty: float, y_ground: float) -> tuple:
    """Event function and its time derivative: ``phi = (p - p_t) . v`` (kind 0, closest
    approach) or ``y - y_ground`` (kind 1, ground contact)."""
    if kind == 0:
        rx, ry = z[0] - tx, z[1] - ty
        return rx * z[2] + ry * z[3], z[2] * z[2] + z[3] * z[3] + rx * k[2] + ry * k[3]
    return z[1] - y_ground, z[3]


@jit
def _locate(kind: int, z: tuple, k1: tuple, zn: tuple, kn: tuple, hh: float, u: float,
            hx: float, hy: float, m: float, g: float, tx: float, ty: float,
            y_ground: float) -> tuple:
    """Sub-step length in ``[0, hh]`` where the event function changes sign, the state there and
    the number of RK4 sub-steps spent.

    The root of the step's cubic Hermite interpolant of the event function (values and
    derivatives at both ends; error O(h^4)) is the first guess; then Newton steps on the exact
    RK4 sub-step from ``z`` (the root is that of the RK4 sub-step map, the definition of
    :func:`castopt.core.planar_tether.flight_endpoint`), kept inside the sign-change bracket and
    replaced by a bisection whenever one does not halve ``|f|`` (the trajectory's time
    derivative used as the slope differs from the sub-step map's where the step is long
    against the dynamics, near ``H``). Typically two sub-steps. The returned length and state
    belong together. When a step holds several roots the one found may differ from the 24-state
    kernel's (only with steps long against the dynamics).
    """
    f0, d0 = _event(kind, z, k1, tx, ty, y_ground)
    f1, d1 = _event(kind, zn, kn, tx, ty, y_ground)
    if f0 == 0.0:
        return 0.0, z, 0
    tol = 1e-13 * (abs(f0) + abs(f1))
    d0 *= hh
    d1 *= hh
    s = f0 / (f0 - f1) if f0 != f1 else 0.5
    for _ in range(6):
        s2 = s * s
        s3 = s2 * s
        p = ((2.0 * s3 - 3.0 * s2 + 1.0) * f0 + (s3 - 2.0 * s2 + s) * d0
             + (3.0 * s2 - 2.0 * s3) * f1 + (s3 - s2) * d1)
        dp = ((6.0 * s2 - 6.0 * s) * (f0 - f1) + (3.0 * s2 - 4.0 * s + 1.0) * d0
              + (3.0 * s2 - 2.0 * s) * d1)
        if dp == 0.0:
            break
        sn = s - p / dp
        if not (0.0 < sn < 1.0):
            break
        s = sn
    lo, hi = 0.0, hh
    tau = s * hh
    zt = zn
    f_prev = math.inf
    n = 0
    for _ in range(60):
        zt = _rk4(z, k1, tau, u, hx, hy, m, g)
        n += 1
        f, d = _event(kind, zt, _rhs(zt, u, hx, hy, m, g), tx, ty, y_ground)
        if abs(f) <= tol:
            break
        if (f < 0.0) == (f0 < 0.0):
            lo = tau
        else:
            hi = tau
        if hi - lo <= 1e-15 * hh:
            break
        tn = tau - f / d if d != 0.0 else -1.0
        if not (lo < tn < hi) or abs(f) > 0.5 * abs(f_prev):
            tn = 0.5 * (lo + hi)
        f_prev = f
        tau = tn
    return tau, zt, n


@jit
def flight_u(xi: np.ndarray, u: float, hx: float, hy: float, tx: float, ty: float, m: float,
             g: float, y_ground: float, horizon: float, h: float, out: np.ndarray) -> int:
    """Terminal point of the constant-tension flight from ``xi`` and its derivative in ``u``.

    The augmented state lives in registers (tuples), the derivative at the end of a step is
    the next step's first stage, and events are located on the step's Hermite interpolant
    refined on the exact RK4 sub-step (:func:`_locate`): about 100 ns per RK4 step, event
    location included.

    Parameters
    ----------
    xi
        Start ``(x, y, xd, yd)``; must be above the ground and away from ``H``.
    u, hx, hy, tx, ty, m, g, y_ground, horizon, h
        Tension [N], departure point, target, mass, gravity, ground height, largest remaining
        flight time, RK4 step [s].
    out
        (9,) written: ``x_f, y_f, dx_f/du, dy_f/du, tf, min_rdot, xd_f, yd_f, steps`` (RK4
        steps and event-location sub-steps).

    Returns
    -------
    int
        End code (``END_*``), or -1 when the start is invalid (then ``out`` is NaN).
    """
    dx0, dy0 = xi[0] - hx, xi[1] - hy
    r0 = math.sqrt(dx0 * dx0 + dy0 * dy0)
    if not (r0 > 1e-9 and xi[1] >= y_ground and horizon > 0.0 and h > 0.0):
        for i in range(9):
            out[i] = math.nan
        return -1
    z = (xi[0], xi[1], xi[2], xi[3], 0.0, 0.0, 0.0, 0.0)
    k1 = _rhs(z, u, hx, hy, m, g)
    best = z
    best_d = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
    best_t = 0.0
    best_kind = END_START
    min_rd = _radial_speed(z, hx, hy)
    best_rd = min_rd
    phi0 = (z[0] - tx) * z[2] + (z[1] - ty) * z[3]
    t = 0.0
    steps = max(1, int(math.ceil(horizon / h - 1e-9)))
    hh = horizon / steps
    nstep = 0
    nsub = 0  # RK4 sub-steps of the event location (counted with the steps)
    for k in range(steps):
        zn = _rk4(z, k1, hh, u, hx, hy, m, g)
        kn = _rhs(zn, u, hx, hy, m, g)
        nstep += 1
        phi1 = (zn[0] - tx) * zn[2] + (zn[1] - ty) * zn[3]
        if zn[1] < y_ground:
            tau, ze, ns = _locate(1, z, k1, zn, kn, hh, u, hx, hy, m, g, tx, ty, y_ground)
            nsub += ns
            phig = (ze[0] - tx) * ze[2] + (ze[1] - ty) * ze[3]
            if phi0 < 0.0 and phig > 0.0:
                ke = _rhs(ze, u, hx, hy, m, g)
                tc, zc, ns = _locate(0, z, k1, ze, ke, tau, u, hx, hy, m, g, tx, ty, y_ground)
                nsub += ns
                d = (zc[0] - tx) ** 2 + (zc[1] - ty) ** 2
                if d < best_d:
                    best, best_d, best_t, best_kind = zc, d, t + tc, END_INTERIOR
                    best_rd = min(min_rd, _radial_speed(zc, hx, hy))
            min_rd = min(min_rd, _radial_speed(ze, hx, hy))
            d = (ze[0] - tx) ** 2 + (ze[1] - ty) ** 2
            if d < best_d:
                best, best_d, best_t, best_kind, best_rd = ze, d, t + tau, END_GROUND, min_rd
            break
        if phi0 < 0.0 and phi1 >= 0.0:
            tc, zc, ns = _locate(0, z, k1, zn, kn, hh, u, hx, hy, m, g, tx, ty, y_ground)
            nsub += ns
            d = (zc[0] - tx) ** 2 + (zc[1] - ty) ** 2
            if d < best_d:
                best, best_d, best_t, best_kind = zc, d, t + tc, END_INTERIOR
                best_rd = min(min_rd, _radial_speed(zc, hx, hy))
        z, k1 = zn, kn
        t += hh
        phi0 = phi1
        min_rd = min(min_rd, _radial_speed(z, hx, hy))
        if k == steps - 1:
            d = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
            if d < best_d:
                best, best_d, best_t, best_kind, best_rd = z, d, t, END_HORIZON, min_rd
    # terminal derivative in u: d pf/du = s + v d tf/du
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
    out[8] = nstep + nsub
    return best_kind


@jit
def gauss_newton(xi: np.ndarray, u0: float, hx: float, hy: float, tx: float, ty: float,
                 m: float, g: float, y_ground: float, horizon: float, h: float, u_max: float,
                 max_steps: int, tol_x: float, out: np.ndarray) -> tuple[float, int, int, int]:
    """Projected Gauss-Newton on ``J(u) = |pf(u) - p_t|^2`` over ``[0, u_max]`` from ``u0``.

    Each iteration costs one :func:`flight_u` (plus at most three halvings when a step does not
    decrease ``J``). It stops when the next step would move the terminal point by less than
    ``tol_x`` [m] (``|du| |d pf/du|``; that step is taken: its error is second order), at a
    bound whose gradient points outwards, or when the budget ends. The budget: the first flight
    always runs (it is the starting point); a later one only when the RK4 steps spent (event
    sub-steps included) plus the longest flight so far fit in ``max_steps`` -- so the total
    exceeds ``max_steps`` at most by how much one flight is longer than every flight before
    it. When no flight fits, the Gauss-Newton step from the last flight is taken unverified;
    when the budget ends during the halvings, the best tension flown is kept.

    Returns
    -------
    u, iterations, rk4_steps, state
        The tension (finite, in ``[0, u_max]``; a non-finite ``u0`` starts at 0), the
        Gauss-Newton iterations done, the RK4 steps spent, and the state: 1 converged, 0 budget
        ended, 2 stalled (no descent direction -- ``d pf/du`` zero or not finite -- or four
        halvings without a decrease), -1 the flight could not be evaluated. ``out`` holds the
        flight at the kept tension (at the tension before the step when that step was taken
        unverified).
    """
    if not math.isfinite(u0):
        u0 = 0.0
    u = min(max(u0, 0.0), u_max)
    code = flight_u(xi, u, hx, hy, tx, ty, m, g, y_ground, horizon, h, out)
    if code < 0:
        return u, 0, 0, -1
    spent = int(out[8])
    per = spent
    j = (out[0] - tx) ** 2 + (out[1] - ty) ** 2
    kept = (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8])
    it = 0
    state = 2
    while True:
        rx, ry = kept[0] - tx, kept[1] - ty
        bx, by = kept[2], kept[3]
        bb = bx * bx + by * by
        if not (bb > 0.0 and math.isfinite(bb) and math.isfinite(rx) and math.isfinite(ry)):
            state = 2
            break
        du = -(rx * bx + ry * by) / bb
        cand = min(max(u + du, 0.0), u_max)
        if abs(cand - u) * math.sqrt(bb) < tol_x:
            u = cand
            state = 1
            break
        if spent + per > max_steps:
            # no time for another flight: the step unverified (quadratic convergence near the
            # optimum)
            u = cand
            it += 1
            state = 0
            break
        accepted = False
        for _ in range(4):
            code = flight_u(xi, cand, hx, hy, tx, ty, m, g, y_ground, horizon, h, out)
            n = int(out[8])
            spent += n
            per = max(per, n)
            it += 1
            jc = (out[0] - tx) ** 2 + (out[1] - ty) ** 2
            if code >= 0 and jc <= j:
                u, j = cand, jc
                kept = (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
                        out[8])
                accepted = True
                break
            cand = 0.5 * (cand + u)
            if spent + per > max_steps:
                break
        if not accepted:
            state = 0 if spent + per > max_steps else 2
            break
    for i in range(9):
        out[i] = kept[i]
    return u, it, spent, state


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


def pack_table(axes: np.ndarray, offsets: np.ndarray, sizes: np.ndarray, values: np.ndarray,
               valid: np.ndarray, cfg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nominal table and the step's constants as the two arrays :func:`variational_step`
    reads (fewer arguments: each array costs about 0.1 us of dispatch from Python).

    ``tab_f = [cfg (CFG_SIZE), axes (sum(sizes)), values (n * ROW_SIZE)]`` and
    ``tab_i = [d, sizes (d), offsets (d), valid (n, 0/1)]``; the arguments are those of
    :func:`castopt.core.interp.interp_point` and :func:`make_cfg`.
    """
    axes = np.ascontiguousarray(axes, dtype=np.float64)
    sizes = np.asarray(sizes, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    n = int(np.prod(sizes))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    if sizes.size != 3 or np.any(sizes < 1) or not np.array_equal(offsets, starts):
        raise ValueError(f"pack_table: three axes (x0, tau, dx) with offsets = cumulative "
                         f"sizes expected, got sizes {sizes.tolist()}, offsets "
                         f"{offsets.tolist()} (the step's work arrays are 3 wide)")
    if values.shape != (n, ROW_SIZE) or np.asarray(valid).shape != (n,) or \
            np.asarray(cfg).shape != (CFG_SIZE,) or axes.size != int(sizes.sum()):
        raise ValueError("pack_table: the arrays do not fit the grid "
                         f"{tuple(int(v) for v in sizes)} and rows of {ROW_SIZE} values")
    tab_f = np.concatenate([np.asarray(cfg, dtype=np.float64), axes, values.reshape(-1)])
    tab_i = np.concatenate([[sizes.size], sizes, offsets,
                            np.asarray(valid, dtype=bool).astype(np.int64)]).astype(np.int64)
    return tab_f, tab_i


@jit
def variational_step(tab_f: np.ndarray, tab_i: np.ndarray, x: float, y: float, xd: float,
                     yd: float, x0: float, tau: float, hx: float, hy: float, nhx: float,
                     nhy: float, tx: float, ty: float, u_fallback: float, work: np.ndarray,
                     work_i: np.ndarray) -> int:
    """One online step: table nominal + variational correction + Newton refinement.

    Parameters
    ----------
    tab_f, tab_i
        The nominal table (rows of :data:`ROW_SIZE` values over the axes ``x0, tau, dx``) and
        the constants ``cfg`` -- mass, gravity, ground height, largest remaining flight time,
        RK4 step, tension bound, the RK4 steps the refinement may spend inside / outside the
        table's domain, and its tolerance on the terminal point [m] (:func:`make_cfg`) --
        packed by :func:`pack_table`.
    x, y, xd, yd
        Current flight state.
    x0, tau
        The throw's table coordinate (the aimed-at target of the matched nominal throw) and the
        time since the throw [s].
    hx, hy, nhx, nhy
        Departure point of the flight and of the nominal throw (the rows are relative to it:
        the dynamics are invariant under translation).
    tx, ty
        Target.
    u_fallback
        Tension to start from when the table gives no value (the last command).
    work, work_i
        Work arrays, (:data:`WORK_SIZE`,) float and (3,) int64. ``work[W_OUT:W_OUT + 12]`` is
        written: ``u, u_table, u_variational, x_f, y_f, tf, min_rdot, iterations,
        rk4_steps, miss, 0, 0`` (the terminal point, time, radial speed and miss of the last
        flight, which is at ``u`` unless the last Gauss-Newton step was taken unverified).

    Returns
    -------
    int
        Status bits ``ST_*``. ``work[W_OUT]`` (the tension) is always finite and in
        ``[0, u_max]``.
    """
    d = tab_i[0]
    sizes = tab_i[1:1 + d]
    offsets = tab_i[1 + d:1 + 2 * d]
    valid = tab_i[1 + 2 * d:]
    n_axes = 0
    for k in range(d):
        n_axes += sizes[k]
    cfg = tab_f[0:CFG_SIZE]
    axes = tab_f[CFG_SIZE:CFG_SIZE + n_axes]
    values = tab_f[CFG_SIZE + n_axes:].reshape((valid.shape[0], ROW_SIZE))
    m, g, y_ground = cfg[CFG_M], cfg[CFG_G], cfg[CFG_Y_GROUND]
    horizon, h, u_max = cfg[CFG_HORIZON], cfg[CFG_H], cfg[CFG_U_MAX]
    out = work[W_OUT:W_OUT + 12]
    row = work[W_ROW:W_ROW + ROW_SIZE]
    q = work[W_Q:W_Q + 3]
    qc = work[W_QC:W_QC + 3]
    dxi = work[W_DXI:W_DXI + 4]
    fl = work[W_FLIGHT:W_FLIGHT + 9]
    xi = work[W_XI:W_XI + 4]
    xi[0], xi[1], xi[2], xi[3] = x, y, xd, yd
    q[0] = x0
    q[1] = tau
    q[2] = tx - hx + nhx - x0  # the target relative to the nominal throw's departure point
    status = 0
    uf = u_fallback if math.isfinite(u_fallback) else 0.0
    uf = min(max(uf, 0.0), u_max)
    code = lookup_nominal(axes, offsets, sizes, values, valid, q, qc, row, work_i,
                          work[W_INTERP:W_INTERP + 3])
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
    budget = int(cfg[CFG_OUTSIDE_BUDGET] if (outside or (status & ST_NO_ENTRY))
                 else cfg[CFG_BUDGET])
    its = 0
    spent = 0
    if budget > 0:
        ur, its, spent, conv = gauss_newton(xi, u, hx, hy, tx, ty, m, g, y_ground, horizon, h,
                                            u_max, budget, cfg[CFG_TOL_X], fl)
        if conv < 0:
            status |= ST_FLIGHT_FAIL
        elif math.isfinite(ur):
            u = ur
            status |= ST_CONVERGED if conv == 1 else ST_BUDGET if conv == 0 else ST_STALLED
        else:
            status |= ST_NONFINITE
    else:
        for i in range(9):
            fl[i] = math.nan
    if not math.isfinite(u):
        status |= ST_NONFINITE
        u = uf
    u = min(max(u, 0.0), u_max)
    if u <= 0.0 or u >= u_max:
        status |= ST_CLIPPED
    out[0] = u
    out[1] = u_tab
    out[2] = u_var
    out[3] = fl[0]
    out[4] = fl[1]
    out[5] = fl[4]
    out[6] = fl[5]
    out[7] = its
    out[8] = spent
    out[9] = math.hypot(fl[0] - tx, fl[1] - ty)
    out[10] = 0.0
    out[11] = 0.0
    return status


def make_cfg(m: float, g: float, y_ground: float, horizon: float, h: float, u_max: float,
             budget_steps: int, outside_budget_steps: int, tol_x: float) -> np.ndarray:
    """The ``cfg`` array of :func:`variational_step` (see there for the meaning)."""
    cfg = np.empty(CFG_SIZE)
    cfg[CFG_M], cfg[CFG_G], cfg[CFG_Y_GROUND] = m, g, y_ground
    cfg[CFG_HORIZON], cfg[CFG_H], cfg[CFG_U_MAX] = horizon, h, u_max
    cfg[CFG_BUDGET], cfg[CFG_OUTSIDE_BUDGET], cfg[CFG_TOL_X] = (budget_steps,
                                                                outside_budget_steps, tol_x)
    return cfg


def optimal_tension(xi: np.ndarray, H: np.ndarray, target: tuple[float, float], m: float,
                    g: float, y_ground: float, u_max: float, horizon: float, h: float,
                    n_scan: int = 41, rdot_tol: float = 1e-6) -> tuple[float, np.ndarray]:
    """Global optimum of the one-variable problem with the lean kernels (scan + Gauss-Newton).

    Tensions whose flight leaves the paying-out regime (``min_rdot < -rdot_tol``) are excluded
    from the scan. Returns ``(u, flight output of castopt.core.online.flight_u)``.
    """
    out = np.empty(9)
    xi = np.ascontiguousarray(xi, dtype=float)
    best_u, best_j = math.nan, math.inf
    for u in np.linspace(0.0, u_max, n_scan):
        code = flight_u(xi, u, H[0], H[1], target[0], target[1], m, g, y_ground, horizon, h,
                           out)
        if code < 0 or (u > 0.0 and out[5] < -rdot_tol):
            continue
        j = (out[0] - target[0]) ** 2 + (out[1] - target[1]) ** 2
        if j < best_j:
            best_u, best_j = float(u), j
    if not math.isfinite(best_u):
        return math.nan, np.full(9, np.nan)
    u, _, _, _ = gauss_newton(xi, best_u, H[0], H[1], target[0], target[1], m, g, y_ground,
                                 horizon, h, u_max, 100000, 1e-12, out)
    return float(u), out.copy()
