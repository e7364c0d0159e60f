"""Ballistic flight after the throw: landing point, braking time (Eq. 8), swing after braking.

All three are the analytic pieces of the impulse-based steering law (Sec. II-B-1):

- :func:`landing_point` -- where a free flight (``f3 = 0``) reaches the ground. The printed formula
  halves the range; the flight time to ``y = y_ground`` is ``(yd + sqrt(yd^2 + 2 g (y - y_ground)))
  / g``, so ``x_land = x + xd (yd + sqrt(yd^2 + 2 g (y - y_ground))) / g`` (ERRATA B1).
- :func:`braking_time` -- the first instant the distance from the departure point ``H`` equals the
  target distance ``R = |H - p_t|`` (ERRATA B2: the centre is ``H``, not the release point). Along
  the arc ``p(t) = p0 + v t - g t^2 e_y / 2`` with ``D = p0 - H`` this is the quartic
  ``(g^2/4) t^4 - g vy t^3 + (vx^2 + vy^2 - g Dy) t^2 + 2 (D.v) t + (|D|^2 - R^2) = 0``, solved in
  closed form (Ferrari, resolvent cubic by Cardano/Viete) and polished by two Newton steps. The
  root taken is the *smallest positive real root*: the quartic is ``< 0`` at ``t = 0`` when
  ``|D| < R`` and ``-> +inf``, so that root exists and is the first time the tether would have to
  be as long as the target distance -- later roots are re-entries after the arc crossed the circle.
  No root is reported (never a guess) when ``|D| >= R`` (the tether is already that long) or when
  the root comes after the landing time (the flight lands short of the target circle).
- :func:`circle_swing` -- after braking, the tether length is fixed and the mass swings on a
  circle about ``H`` (radial velocity removed by the brake impulse); integrates that pendulum and
  reports where it passes the target height and the miss distance.

The numba kernels (``*_kernel``) take plain floats; the functions without the suffix validate
their input and are the public API.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from castopt.core.jit import jit
from castopt.errors import CastoptError, ParameterError
from castopt.params import finite_vector


class BrakingError(CastoptError, ValueError):
    """No braking time exists for this throw and target (the reason is in the message)."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


# ----------------------------------------------------------------------------- kernels
@jit
def flight_time_kernel(y: float, vy: float, g: float, y_ground: float) -> float:
    """Time until ``y(t) = y_ground`` on the descending branch (``nan`` if below the ground)."""
    h = y - y_ground
    if h < 0.0:
        return math.nan
    return (vy + math.sqrt(vy * vy + 2.0 * g * h)) / g


@jit
def landing_x_kernel(x: float, y: float, vx: float, vy: float, g: float, y_ground: float) -> float:
    """x of the free-flight landing point (ERRATA B1)."""
    return x + vx * flight_time_kernel(y, vy, g, y_ground)


@jit
def _cubic_largest_real(a: float, b: float, c: float) -> float:
    """Largest real root of ``m^3 + a m^2 + b m + c``."""
    p = b - a * a / 3.0
    q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c
    disc = q * q / 4.0 + p * p * p / 27.0
    if disc > 0.0:
        s = math.sqrt(disc)
        u = -q / 2.0 + s
        v = -q / 2.0 - s
        t = math.copysign(abs(u) ** (1.0 / 3.0), u) + math.copysign(abs(v) ** (1.0 / 3.0), v)
    elif p == 0.0:
        t = 0.0
    else:
        r = math.sqrt(-p / 3.0)
        arg = max(-1.0, min(1.0, (3.0 * q) / (2.0 * p * r)))
        t = 2.0 * r * math.cos(math.acos(arg) / 3.0)  # k = 0: the largest of the three
    return t - a / 3.0


@jit
def _quartic(t: float, a: float, b: float, c: float, d: float, e: float) -> float:
    return (((a * t + b) * t + c) * t + d) * t + e


@jit
def _polish(t: float, a: float, b: float, c: float, d: float, e: float) -> float:
    for _ in range(2):
        f = _quartic(t, a, b, c, d, e)
        df = ((4.0 * a * t + 3.0 * b) * t + 2.0 * c) * t + d
        if df == 0.0:
            break
        t -= f / df
    return t


@jit
def quartic_real_roots(a: float, b: float, c: float, d: float, e: float,
                       out: np.ndarray) -> int:
    """Real roots of ``a t^4 + b t^3 + c t^2 + d t + e`` (``a != 0``) in closed form.

    Written to ``out[:n]``; returns ``n``.
    """
    A, Bq, Cq, Dq = b / a, c / a, d / a, e / a
    p = Bq - 3.0 * A * A / 8.0
    q = Cq - A * Bq / 2.0 + A * A * A / 8.0
    r = Dq - A * Cq / 4.0 + A * A * Bq / 16.0 - 3.0 * A ** 4 / 256.0
    shift = -A / 4.0
    n = 0
    scale = 1.0 + abs(p) + abs(r)
    if abs(q) <= 1e-14 * scale:
        # biquadratic y^4 + p y^2 + r = 0
        disc = p * p - 4.0 * r
        if disc >= 0.0:
            sd = math.sqrt(disc)
            for z in ((-p + sd) / 2.0, (-p - sd) / 2.0):
                if z >= 0.0:
                    s = math.sqrt(z)
                    out[n] = s + shift
                    out[n + 1] = -s + shift
                    n += 2
    else:
        # (y^2 + p/2 + m)^2 = 2 m (y - q/(4m))^2 with m > 0 a root of the resolvent cubic
        m = _cubic_largest_real(p, p * p / 4.0 - r, -q * q / 8.0)
        if m <= 0.0:
            m = 1e-300
        s = math.sqrt(2.0 * m)
        for sign in (1.0, -1.0):
            # y^2 - sign s y + (p/2 + m + sign s q / (4 m)) = 0
            bb = -sign * s
            cc = p / 2.0 + m + sign * s * q / (4.0 * m)
            disc = bb * bb - 4.0 * cc
            if disc >= 0.0:
                sd = math.sqrt(disc)
                out[n] = (-bb + sd) / 2.0 + shift
                out[n + 1] = (-bb - sd) / 2.0 + shift
                n += 2
    for i in range(n):
        out[i] = _polish(out[i], a, b, c, d, e)
    return n


@jit
def braking_time_kernel(x: float, y: float, vx: float, vy: float, hx: float, hy: float,
                        R: float, g: float) -> float:
    """Smallest positive root of the braking quartic (ERRATA B2); ``nan`` when ``|D| >= R``."""
    Dx, Dy = x - hx, y - hy
    e = Dx * Dx + Dy * Dy - R * R
    if e >= 0.0:
        return math.nan
    roots = np.empty(4)
    n = quartic_real_roots(0.25 * g * g, -g * vy, vx * vx + vy * vy - g * Dy,
                           2.0 * (Dx * vx + Dy * vy), e, roots)
    best = math.inf
    for i in range(n):
        if 0.0 < roots[i] < best:
            best = roots[i]
    return best if best < math.inf else math.nan


# ----------------------------------------------------------------------------- public API
def _state(state: object, field: str = "state") -> np.ndarray:
    s = np.asarray(state, dtype=float)
    if s.shape[-1] != 4:
        raise ParameterError(field, f"expected (x, y, xd, yd), got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ParameterError(field, "must be finite (no NaN or inf)")
    return s


def _point(v: object, field: str) -> np.ndarray:
    return finite_vector(v, 2, field, "x, y")


def _positive(value: float, field: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(field, f"must be > 0, got {value!r}")
    return float(value)


def flight_time(state: object, g: float = 9.81, y_ground: float = 0.0) -> np.ndarray | float:
    """Time of free flight until the ground (vectorised over leading axes of ``state``).

    Raises
    ------
    ParameterError
        A state below the ground, non-finite entries, ``g <= 0``.
    """
    s = _state(state)
    g = _positive(g, "g")
    if np.any(s[..., 1] < y_ground):
        raise ParameterError("state.y", f"must be >= the ground height {y_ground} m")
    t = (s[..., 3] + np.sqrt(s[..., 3] ** 2 + 2.0 * g * (s[..., 1] - y_ground))) / g
    return float(t) if np.ndim(t) == 0 else t


def landing_point(state: object, g: float = 9.81, y_ground: float = 0.0) -> np.ndarray | float:
    """x where a free flight from ``state = (x, y, xd, yd)`` reaches ``y = y_ground`` (ERRATA B1).

    ``x_land = x + xd (yd + sqrt(yd^2 + 2 g (y - y_ground))) / g``; vectorised over leading axes.
    """
    s = _state(state)
    x_land = s[..., 0] + s[..., 2] * flight_time(s, g, y_ground)
    return float(x_land) if np.ndim(x_land) == 0 else x_land


@dataclass(frozen=True)
class BrakingSolution:
    """Result of :func:`solve_braking`.

    Attributes
    ----------
    reachable
        True when a braking time exists before landing.
    t_b
        Time from ``state`` to braking [s] (``nan`` when not reachable).
    reason
        ``"ok"``, ``"tether_already_longer"`` (``|p0 - H| >= R``) or ``"lands_first"``.
    message
        A sentence for the user.
    t_land
        Free-flight time to the ground [s].
    point
        End-effector position at ``t_b`` (``nan`` when not reachable).
    distance
        ``R = |H - p_t|``, the tether length at braking [m].
    """

    reachable: bool
    t_b: float
    reason: str
    message: str
    t_land: float
    point: tuple[float, float]
    distance: float


def solve_braking(state: object, H: object, target: object, g: float = 9.81,
                  y_ground: float = 0.0) -> BrakingSolution:
    """Braking time of Eq. 8 (corrected, ERRATA B2) with its status; no root is not an exception.

    Parameters
    ----------
    state
        End-effector ``(x, y, xd, yd)`` now (e.g. at release).
    H
        Tether departure point ``(x_H, y_H)`` (fixed during the flight: q1 is held).
    target
        Target position ``(x_t, y_t)``.
    """
    s = _state(state)
    if s.ndim != 1:
        raise ParameterError("state", "one state (x, y, xd, yd) expected")
    Hx, Hy = (float(v) for v in _point(H, "H"))
    tx, ty = (float(v) for v in _point(target, "target"))
    g = _positive(g, "g")
    if s[1] < y_ground:
        raise ParameterError("state.y", f"must be >= the ground height {y_ground} m, got {s[1]}")
    R = math.hypot(Hx - tx, Hy - ty)
    t_land = float(flight_time_kernel(s[1], s[3], g, y_ground))
    d0 = math.hypot(s[0] - Hx, s[1] - Hy)
    if d0 >= R:
        return BrakingSolution(False, math.nan, "tether_already_longer",
                               f"no braking time: the tether is already {d0:.4g} m long, not "
                               f"shorter than the target distance {R:.4g} m from H",
                               t_land, (math.nan, math.nan), R)
    t_b = float(braking_time_kernel(s[0], s[1], s[2], s[3], Hx, Hy, R, g))
    if not math.isfinite(t_b) or t_b > t_land:
        return BrakingSolution(False, math.nan, "lands_first",
                               f"no braking time before landing: the flight lands at x = "
                               f"{s[0] + s[2] * t_land:.4g} m after {t_land:.4g} s without the "
                               f"distance from H reaching {R:.4g} m (target unreachable by this "
                               "throw)", t_land, (math.nan, math.nan), R)
    px = s[0] + s[2] * t_b
    py = s[1] + s[3] * t_b - 0.5 * g * t_b * t_b
    return BrakingSolution(True, t_b, "ok", f"brake after {t_b:.6g} s", t_land, (px, py), R)


def braking_time(state: object, H: object, target: object, g: float = 9.81,
                 y_ground: float = 0.0) -> float:
    """Braking time [s] from ``state``; raises :class:`BrakingError` when there is none.

    See :func:`solve_braking` for the parameters and the choice of root.
    """
    sol = solve_braking(state, H, target, g, y_ground)
    if not sol.reachable:
        raise BrakingError(sol.reason, sol.message)
    return sol.t_b


@dataclass(frozen=True)
class CircleSwing:
    """Result of :func:`circle_swing`.

    Attributes
    ----------
    crossed
        True when the swing passes the target height within ``t_max``.
    t
        Time after braking when the target height is passed [s].
    point
        Position there.
    miss
        Distance from the target there [m] (``inf`` if not crossed).
    min_tension_per_mass
        Smallest ``tension / m`` along the swing [N/kg]; negative means the tether would go slack.
    """

    crossed: bool
    t: float
    point: tuple[float, float]
    miss: float
    min_tension_per_mass: float


def circle_swing(state: object, H: object, target: object, g: float = 9.81,
                 length: float | None = None, t_max: float = 5.0) -> CircleSwing:
    """Swing on the circle about ``H`` after the brake locks the tether at ``state``.

    The brake removes the radial velocity; the tangential one is kept. The pendulum
    ``theta'' = -(g / L) sin(theta)`` (``theta`` from the downward vertical) is integrated
    (DOP853, rtol 1e-12) until the mass passes the target height; the miss is the distance to the
    target there.

    Parameters
    ----------
    state
        ``(x, y, xd, yd)`` at the braking instant.
    H, target
        Departure point and target position.
    length
        Tether length; defaults to ``|p - H|``.
    """
    s = _state(state)
    Hx, Hy = (float(v) for v in _point(H, "H"))
    tx, ty = (float(v) for v in _point(target, "target"))
    g = _positive(g, "g")
    rx, ry = s[0] - Hx, s[1] - Hy
    L = math.hypot(rx, ry) if length is None else _positive(length, "length")
    theta0 = math.atan2(rx, -ry)
    # tangential unit vector d/dtheta of (sin, -cos) is (cos, sin)
    w0 = (s[2] * math.cos(theta0) + s[3] * math.sin(theta0)) / L

    def f(_t: float, z: np.ndarray) -> list[float]:
        return [z[1], -(g / L) * math.sin(z[0])]

    def height(_t: float, z: np.ndarray) -> float:
        return (Hy - L * math.cos(z[0])) - ty

    y0 = Hy - L * math.cos(theta0)
    height.terminal = True
    height.direction = -1.0 if y0 > ty else 1.0
    sol = solve_ivp(f, (0.0, t_max), [theta0, w0], method="DOP853", rtol=1e-12, atol=1e-12,
                    events=height, dense_output=True)
    ts = np.linspace(0.0, sol.t[-1], 400)
    th, w = sol.sol(ts)
    tension = L * w * w + g * np.cos(th)
    if sol.t_events[0].size == 0:
        return CircleSwing(False, math.nan, (math.nan, math.nan), math.inf, float(tension.min()))
    tc = float(sol.t_events[0][0])
    thc = float(sol.y_events[0][0][0])
    px, py = Hx + L * math.sin(thc), Hy - L * math.cos(thc)
    return CircleSwing(True, tc, (px, py), math.hypot(px - tx, py - ty), float(tension.min()))
