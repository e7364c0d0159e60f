"""Numba kernels of the tethered point-mass flight (Sec. II-B, Eq. 9 corrected, ERRATA B3).

Plain floats and float arrays only (no casadi). State ``xi = (x, y, xd, yd)``; the tether leaves
the robot at the fixed point ``H = (hx, hy)`` and pulls the mass ``m`` with tension ``u >= 0``::

    p'' = -g e_y - (u / m) (p - H) / |p - H|

(the printed atan form equals ``sign(y - hy)`` times this force, so below ``H`` it would push).

Terminal point of a flight (the definition shared with :mod:`castopt.models.planar_steering`):
the flight ends at ``t_end``, the first time the mass reaches the ground ``y = y_ground`` or the
``horizon``, whichever comes first; the terminal time ``tf`` is the instant of *closest approach* to
the target ``p_t`` on ``[0, t_end]`` (Problem 10: minimise ``|p(tf) - p_t|^2`` over a free tf, the
flight staying above the ground). ``tf`` is an interior local minimum of the distance, where
``phi = (p - p_t) . v`` changes sign from - to +, or an end of ``[0, t_end]``.

Sensitivities: the variational equations ``S' = A S + [0 | b]`` of ``S = d xi / d(xi0, u)``
(4 x 5, columns ``x0, y0, xd0, yd0, u``) are integrated with the state by the same RK4 steps.
The terminal point ``pf = p(tf)`` then has ``d pf / d theta = dp/d theta + v d tf / d theta`` with

- interior minimum (``phi = 0``): ``d tf = -(dp . v + (p - p_t) . dv) / (|v|^2 + (p - p_t) . a)``,
- ground end (``y = y_ground``): ``d tf = -dy / yd``,
- horizon end or ``tf = 0``: ``d tf = 0``.

Integration: fixed RK4 steps of length ``dt``; events (closest approach, ground) are located
inside a step by solving for the length ``tau`` of a single RK4 step from the step's start
(regula falsi), so the terminal point is a smooth function of ``u`` and ``xi0``.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.jit import jit

#: Codes of how the terminal point was found (``flight_endpoint``'s first return value).
END_INTERIOR = 0   # closest approach inside the flight
END_GROUND = 1     # the mass reached the ground (closest point is the landing point)
END_HORIZON = 2    # the horizon ended the flight
END_START = 3      # the start itself is the closest point
#: Size of the augmented state (4 states + 4 x 5 sensitivities).
NZ = 24


@jit
def acceleration(x: float, y: float, u: float, hx: float, hy: float, m: float,
                 g: float) -> tuple[float, float]:
    """Acceleration of the mass: gravity plus the tether pull ``u / m`` towards ``H``."""
    dx, dy = x - hx, y - hy
    r = math.sqrt(dx * dx + dy * dy)
    k = u / (m * r)
    return -k * dx, -g - k * dy


@jit
def energy(xi: np.ndarray, m: float, g: float) -> float:
    """Mechanical energy ``m |v|^2 / 2 + m g y`` (ground as potential datum)."""
    return 0.5 * m * (xi[2] * xi[2] + xi[3] * xi[3]) + m * g * xi[1]


@jit
def radial_speed(xi: np.ndarray, hx: float, hy: float) -> float:
    """Rate of change of the distance to ``H`` (the tether's pay-out speed when taut)."""
    dx, dy = xi[0] - hx, xi[1] - hy
    r = math.sqrt(dx * dx + dy * dy)
    return (dx * xi[2] + dy * xi[3]) / r


@jit
def _aug_rhs(z: np.ndarray, u: float, hx: float, hy: float, m: float, g: float,
             out: np.ndarray) -> None:
    """Right-hand side of state + sensitivities (``z[4 + 5 i + j] = d xi_i / d theta_j``)."""
    dx, dy = z[0] - hx, z[1] - hy
    r = math.sqrt(dx * dx + dy * dy)
    nx, ny = dx / r, dy / r
    k = u / (m * r)
    out[0] = z[2]
    out[1] = z[3]
    out[2] = -k * dx
    out[3] = -g - k * dy
    # d a / d p = -k (I - n n^T); d a / d u = -n / m
    a11 = -k * (1.0 - nx * nx)
    a12 = k * nx * ny
    a22 = -k * (1.0 - ny * ny)
    for j in range(5):
        sx, sy = z[4 + j], z[9 + j]
        out[4 + j] = z[14 + j]
        out[9 + j] = z[19 + j]
        out[14 + j] = a11 * sx + a12 * sy
        out[19 + j] = a12 * sx + a22 * sy
    out[18] += -nx / m
    out[23] += -ny / m


@jit
def _rk4_aug(z: np.ndarray, u: float, h: float, hx: float, hy: float, m: float, g: float,
             out: np.ndarray, work: np.ndarray) -> None:
    """One RK4 step of length ``h`` of the augmented system from ``z`` into ``out``."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    _aug_rhs(z, u, hx, hy, m, g, k1)
    for i in range(NZ):
        tmp[i] = z[i] + 0.5 * h * k1[i]
    _aug_rhs(tmp, u, hx, hy, m, g, k2)
    for i in range(NZ):
        tmp[i] = z[i] + 0.5 * h * k2[i]
    _aug_rhs(tmp, u, hx, hy, m, g, k3)
    for i in range(NZ):
        tmp[i] = z[i] + h * k3[i]
    _aug_rhs(tmp, u, hx, hy, m, g, k4)
    for i in range(NZ):
        out[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@jit
def rk4_step(xi: np.ndarray, u: float, h: float, hx: float, hy: float, m: float, g: float,
             out: np.ndarray) -> None:
    """One RK4 step of length ``h`` of the flight state (no sensitivities)."""
    x, y, vx, vy = xi[0], xi[1], xi[2], xi[3]
    a1x, a1y = acceleration(x, y, u, hx, hy, m, g)
    a2x, a2y = acceleration(x + 0.5 * h * vx, y + 0.5 * h * vy, u, hx, hy, m, g)
    v2x, v2y = vx + 0.5 * h * a1x, vy + 0.5 * h * a1y
    a3x, a3y = acceleration(x + 0.5 * h * v2x, y + 0.5 * h * v2y, u, hx, hy, m, g)
    v3x, v3y = vx + 0.5 * h * a2x, vy + 0.5 * h * a2y
    a4x, a4y = acceleration(x + h * v3x, y + h * v3y, u, hx, hy, m, g)
    v4x, v4y = vx + h * a3x, vy + h * a3y
    out[0] = x + h / 6.0 * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
    out[1] = y + h / 6.0 * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
    out[2] = vx + h / 6.0 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
    out[3] = vy + h / 6.0 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)


@jit
def simulate(xi0: np.ndarray, t_knots: np.ndarray, u_values: np.ndarray, hx: float, hy: float,
             m: float, g: float, y_ground: float, dt: float, out_t: np.ndarray,
             out_x: np.ndarray, out_u: np.ndarray) -> int:
    """Integrate a piecewise-constant tension profile; stop at the ground or the last knot.

    ``u_values[i]`` acts on ``[t_knots[i], t_knots[i + 1])``. Each interval is split into equal
    RK4 steps of at most ``dt``; a step that crosses ``y_ground`` is shortened (regula falsi on the
    step length) to end on the ground. Returns the number of samples written to ``out_t``
    (times), ``out_x`` (states) and ``out_u`` (tension on the step that *starts* at the sample).
    """
    n_out = out_t.shape[0]
    xi = xi0.copy()
    nxt = np.empty(4)
    out_t[0] = t_knots[0]
    out_x[0, :] = xi
    n = 1
    for i in range(u_values.shape[0]):
        span = t_knots[i + 1] - t_knots[i]
        if span <= 0.0:
            continue
        steps = max(1, int(math.ceil(span / dt - 1e-9)))
        h = span / steps
        u = u_values[i]
        for s in range(steps):
            rk4_step(xi, u, h, hx, hy, m, g, nxt)
            t_next = t_knots[i] + (s + 1) * h
            ground = nxt[1] < y_ground
            if ground:
                lo, hi = 0.0, h
                flo, fhi = xi[1] - y_ground, nxt[1] - y_ground
                tau = h
                for _ in range(60):
                    tau = hi - fhi * (hi - lo) / (fhi - flo)
                    rk4_step(xi, u, tau, hx, hy, m, g, nxt)
                    f = nxt[1] - y_ground
                    if abs(f) < 1e-13:
                        break
                    if f > 0.0:
                        lo, flo = tau, f
                        fhi *= 0.5
                    else:
                        hi, fhi = tau, f
                        flo *= 0.5
                t_next = t_knots[i] + s * h + tau
            out_u[n - 1] = u
            if n >= n_out:
                return n
            xi[:] = nxt
            out_t[n] = t_next
            out_x[n, :] = xi
            n += 1
            if ground:
                out_u[n - 1] = u
                return n
    out_u[n - 1] = u_values[u_values.shape[0] - 1]
    return n


@jit
def _phi(z: np.ndarray, tx: float, ty: float) -> float:
    """``(p - p_t) . v``: negative while approaching the target."""
    return (z[0] - tx) * z[2] + (z[1] - ty) * z[3]


@jit
def _locate(z0: np.ndarray, u: float, h: float, hx: float, hy: float, m: float, g: float,
            tx: float, ty: float, kind: int, f_lo: float, f_hi: float, out: np.ndarray,
            work: np.ndarray) -> float:
    """Length ``tau`` in ``(0, h]`` of the RK4 step from ``z0`` on which an event function is 0.

    ``kind`` 0: ``phi = (p - p_t) . v`` (closest approach); 1: ``y - y_ground`` with the ground
    height passed in ``ty``. ``f_lo``/``f_hi`` are the function's values at 0 and ``h``. The
    augmented state at ``tau`` is left in ``out``.
    """
    lo, hi = 0.0, h
    flo, fhi = f_lo, f_hi
    tau = h
    for _ in range(80):
        tau = hi - fhi * (hi - lo) / (fhi - flo)
        if not (lo < tau < hi):
            tau = 0.5 * (lo + hi)
        _rk4_aug(z0, u, tau, hx, hy, m, g, out, work)
        f = _phi(out, tx, ty) if kind == 0 else out[1] - ty
        if abs(f) < 1e-15 or hi - lo < 1e-15:
            break
        if (f < 0.0) == (flo < 0.0):
            lo, flo = tau, f
            fhi *= 0.5
        else:
            hi, fhi = tau, f
            flo *= 0.5
    return tau


@jit
def _terminal_sensitivity(z: np.ndarray, u: float, hx: float, hy: float, m: float, g: float,
                          tx: float, ty: float, kind: int, sens: np.ndarray) -> None:
    """``sens[0:2, :] = d pf / d theta`` and ``sens[2, :] = d tf / d theta`` at an end ``kind``."""
    ax, ay = acceleration(z[0], z[1], u, hx, hy, m, g)
    rx, ry = z[0] - tx, z[1] - ty
    vx, vy = z[2], z[3]
    for j in range(5):
        sx, sy, svx, svy = z[4 + j], z[9 + j], z[14 + j], z[19 + j]
        if kind == END_INTERIOR:
            den = vx * vx + vy * vy + rx * ax + ry * ay
            dtf = -(sx * vx + sy * vy + rx * svx + ry * svy) / den
        elif kind == END_GROUND:
            dtf = -sy / vy
        else:
            dtf = 0.0
        sens[0, j] = sx + vx * dtf
        sens[1, j] = sy + vy * dtf
        sens[2, j] = dtf


@jit
def flight_endpoint(xi0: np.ndarray, u: float, hx: float, hy: float, tx: float, ty: float,
                    m: float, g: float, y_ground: float, horizon: float, dt: float,
                    end_state: np.ndarray, sens: np.ndarray) -> tuple[int, float, float]:
    """Terminal point of the flight under a constant tension ``u`` (see the module docstring).

    Parameters
    ----------
    xi0
        Start state ``(x, y, xd, yd)`` (above the ground, not at ``H``).
    u, hx, hy, tx, ty, m, g, y_ground, horizon, dt
        Tension, departure point, target, mass, gravity, ground height, largest flight time,
        RK4 step.
    end_state
        Output (4,): the state at ``tf``.
    sens
        Output (3, 5): rows ``d x_f, d y_f, d tf`` with respect to ``(x0, y0, xd0, yd0, u)``.

    Returns
    -------
    code, tf, min_rdot
        How the end was found (``END_*``), the terminal time, and the smallest pay-out speed
        ``d|p - H|/dt`` on ``[0, tf]`` (negative: the trajectory leaves the taut, paying-out
        regime when ``u > 0``).
    """
    work = np.empty((5, NZ))
    z = np.zeros(NZ)
    zn = np.empty(NZ)
    ze = np.empty(NZ)
    best = np.empty(NZ)
    z[0:4] = xi0
    for i in range(4):
        z[4 + 5 * i + i] = 1.0
    d0 = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
    best[:] = z
    best_d, best_t, best_kind = d0, 0.0, END_START
    rd = radial_speed(z, hx, hy)
    min_rd = rd
    best_rd = rd
    phi0 = _phi(z, tx, ty)
    t = 0.0
    steps = max(1, int(math.ceil(horizon / dt - 1e-9)))
    h = horizon / steps
    for k in range(steps):
        _rk4_aug(z, u, h, hx, hy, m, g, zn, work)
        phi1 = _phi(zn, tx, ty)
        ground = zn[1] < y_ground
        if ground:
            tau = _locate(z, u, h, hx, hy, m, g, tx, y_ground, 1, z[1] - y_ground,
                          zn[1] - y_ground, ze, work)
            # a closest approach before touching down within this step
            phig = _phi(ze, tx, ty)
            if phi0 < 0.0 and phig > 0.0:
                tau_c = _locate(z, u, tau, hx, hy, m, g, tx, ty, 0, phi0, phig, zn, work)
                d = (zn[0] - tx) ** 2 + (zn[1] - ty) ** 2
                rdc = min(min_rd, radial_speed(zn, hx, hy))
                if d < best_d:
                    best[:] = zn
                    best_d, best_t, best_kind, best_rd = d, t + tau_c, END_INTERIOR, rdc
            min_rd = min(min_rd, radial_speed(ze, hx, hy))
            d = (ze[0] - tx) ** 2 + (ze[1] - ty) ** 2
            if d < best_d:
                best[:] = ze
                best_d, best_t, best_kind, best_rd = d, t + tau, END_GROUND, min_rd
            break
        if phi0 < 0.0 and phi1 >= 0.0:
            tau_c = _locate(z, u, h, hx, hy, m, g, tx, ty, 0, phi0, phi1, ze, work)
            d = (ze[0] - tx) ** 2 + (ze[1] - ty) ** 2
            rdc = min(min_rd, radial_speed(ze, hx, hy))
            if d < best_d:
                best[:] = ze
                best_d, best_t, best_kind, best_rd = d, t + tau_c, END_INTERIOR, rdc
        z[:] = zn
        t += h
        phi0 = phi1
        min_rd = min(min_rd, radial_speed(z, hx, hy))
        if k == steps - 1:
            d = (z[0] - tx) ** 2 + (z[1] - ty) ** 2
            if d < best_d:
                best[:] = z
                best_d, best_t, best_kind, best_rd = d, t, END_HORIZON, min_rd
    end_state[:] = best[0:4]
    _terminal_sensitivity(best, u, hx, hy, m, g, tx, ty, best_kind, sens)
    return best_kind, best_t, best_rd


@jit
def constant_tension_cost(xi0: np.ndarray, u: float, hx: float, hy: float, tx: float,
                          ty: float, m: float, g: float, y_ground: float, horizon: float,
                          dt: float) -> tuple[float, float, float]:
    """``(J, dJ/du, min_rdot)`` of the one-variable problem, ``J = |pf - p_t|^2``."""
    end = np.empty(4)
    sens = np.empty((3, 5))
    _, _, rd = flight_endpoint(xi0, u, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end, sens)
    rx, ry = end[0] - tx, end[1] - ty
    return rx * rx + ry * ry, 2.0 * (rx * sens[0, 4] + ry * sens[1, 4]), rd


@jit
def optimal_constant_tension(xi0: np.ndarray, hx: float, hy: float, tx: float, ty: float,
                             m: float, g: float, u_max: float, y_ground: float, horizon: float,
                             dt: float, n_scan: int, rdot_tol: float,
                             out: np.ndarray) -> int:
    """Global minimiser of the one-variable problem over ``u in [0, u_max]`` (scan + refine).

    The tensions whose flight leaves the paying-out regime before ``tf`` (``min_rdot <
    -rdot_tol`` with ``u > 0``) are excluded. A scan of ``n_scan`` points picks the best feasible
    one; Gauss-Newton steps on the terminal point (safeguarded by the neighbouring scan points,
    golden section where a step does not descend) refine it to ``|du| < 1e-13 (1 + u_max)``.

    ``out`` (size 8) receives ``u, J, x_f, y_f, tf, dpf/du (2), min_rdot``. Returns the
    end code of :func:`flight_endpoint`, or -1 when no scanned tension stays in the regime.
    """
    end = np.empty(4)
    sens = np.empty((3, 5))
    best_u, best_j, best_i = -1.0, math.inf, -1
    us = np.empty(n_scan)
    feas = np.zeros(n_scan, dtype=np.bool_)
    for i in range(n_scan):
        u = u_max * i / (n_scan - 1)
        us[i] = u
        _, _, rd = flight_endpoint(xi0, u, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end,
                                   sens)
        if u > 0.0 and rd < -rdot_tol:
            continue
        feas[i] = True
        j = (end[0] - tx) ** 2 + (end[1] - ty) ** 2
        if j < best_j:
            best_j, best_u, best_i = j, u, i
    if best_i < 0:
        return -1
    lo = us[best_i - 1] if best_i > 0 and feas[best_i - 1] else best_u
    hi = us[best_i + 1] if best_i < n_scan - 1 and feas[best_i + 1] else best_u
    u = best_u
    j = best_j
    tol = 1e-13 * (1.0 + u_max)
    gr = 0.5 * (math.sqrt(5.0) - 1.0)
    for _ in range(100):
        flight_endpoint(xi0, u, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end, sens)
        rx, ry = end[0] - tx, end[1] - ty
        sx, sy = sens[0, 4], sens[1, 4]
        ss = sx * sx + sy * sy
        step = -(rx * sx + ry * sy) / ss if ss > 0.0 else 0.0
        cand = min(max(u + step, lo), hi)
        if abs(cand - u) < tol:
            break
        _, _, rd = flight_endpoint(xi0, cand, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end,
                                   sens)
        jc = (end[0] - tx) ** 2 + (end[1] - ty) ** 2
        if jc <= j and not (cand > 0.0 and rd < -rdot_tol):
            if cand > u:
                lo = u
            else:
                hi = u
            u, j = cand, jc
            continue
        # no descent: shrink the bracket towards u by a golden-section step on the larger side
        if cand > u:
            hi = cand
        else:
            lo = cand
        if hi - lo < tol:
            break
        trial = u + gr * (hi - u) if hi - u > u - lo else u - gr * (u - lo)
        _, _, rd = flight_endpoint(xi0, trial, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end,
                                   sens)
        jt = (end[0] - tx) ** 2 + (end[1] - ty) ** 2
        if jt < j and not (trial > 0.0 and rd < -rdot_tol):
            if trial > u:
                lo = u
            else:
                hi = u
            u, j = trial, jt
        elif trial > u:
            hi = trial
        else:
            lo = trial
        if hi - lo < tol:
            break
    code, tf, rd = flight_endpoint(xi0, u, hx, hy, tx, ty, m, g, y_ground, horizon, dt, end,
                                   sens)
    out[0] = u
    out[1] = (end[0] - tx) ** 2 + (end[1] - ty) ** 2
    out[2] = end[0]
    out[3] = end[1]
    out[4] = tf
    out[5] = sens[0, 4]
    out[6] = sens[1, 4]
    out[7] = rd
    return code
