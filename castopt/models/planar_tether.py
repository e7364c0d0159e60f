"""The tethered point-mass flight of Sec. II-B (Eq. 9, corrected: ERRATA B3).

After the throw the end-effector is a point mass ``m`` flying under gravity, pulled by the tether
with tension ``u in [0, u_max]`` towards the fixed point ``H`` where the tether leaves the link
(``q1`` is held at the throwing angle, so ``H`` does not move)::

    p'' = -g e_y - (u / m) (p - H) / |p - H|,    state xi = (x, y, xd, yd).

The vector form holds above and below ``H``; the printed atan form equals ``sign(y - y_H)`` times
this force and is singular at ``y = y_H``.

The model holds only while the tether is **taut and paying out**: its length is the distance
``r = |p - H|`` and ``r`` never shrinks (``rdot >= 0``) -- a shrinking distance would need the reel
to wind in, and a tether slackened while ``u = 0`` cannot pull until it is taut again.
:func:`check_regime` finds where a sampled trajectory leaves that regime (and whether it goes
into the ground); :func:`simulate_flight` integrates a piecewise-constant tension and reports it.

The throw state comes either directly (``xi0``, ``H``) or from the manipulator's joint state at
release by Eqs. 6-7 (:func:`throw_state_from_joints`), so every caller uses the same function.
CasADi expressions (:func:`flight_dynamics`) serve the optimal-control problems; numba kernels of
the same model are in :mod:`castopt.core.planar_tether`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from castopt.core import planar_tether as kernels
from castopt.errors import ParameterError
from castopt.params import finite_vector

try:  # Eqs. 6-7 from the planar manipulator's numba kernels when that module is installed
    from castopt.core.planar_manipulator import departure_point as _pm_departure_point
    from castopt.core.planar_manipulator import kinematics as _pm_kinematics
except ImportError:  # pragma: no cover - the local evaluation below is then used
    _pm_kinematics = None
    _pm_departure_point = None


# ----------------------------------------------------------------------------- validation
def check_state(xi: object, field: str = "state") -> np.ndarray:
    """Return ``xi`` as a float array of 4 finite numbers or raise :class:`ParameterError`."""
    return finite_vector(xi, 4, field, "x, y, xd, yd")


def check_point(p: object, field: str) -> np.ndarray:
    """Return ``p`` as two finite floats or raise :class:`ParameterError`."""
    return finite_vector(p, 2, field, "x, y")


@dataclass(frozen=True)
class TetherModel:
    """Parameters of the flight model.

    Parameters
    ----------
    m
        End-effector mass [kg], > 0 (Table II: m3 = 0.084 kg).
    g
        Gravity [m/s^2], > 0.
    y_ground
        Ground height [m].

    Raises
    ------
    ParameterError
        Non-finite or non-positive ``m`` or ``g``.
    """

    m: float = 0.084
    g: float = 9.81
    y_ground: float = 0.0

    def __post_init__(self) -> None:
        for name in ("m", "g"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
                raise ParameterError(f"model.{name}", f"must be a finite number > 0, got {v!r}")
        if not math.isfinite(self.y_ground):
            raise ParameterError("model.y_ground", f"must be finite, got {self.y_ground!r}")

    def check_departure(self, H: object, field: str = "H") -> np.ndarray:
        """Validate the departure point: finite and strictly above the ground."""
        h = check_point(H, field)
        if h[1] <= self.y_ground:
            raise ParameterError(f"{field}.y", f"the departure point is inside the ground: "
                                 f"y = {float(h[1])!r} m, expected > y_ground = {self.y_ground} m")
        return h

    def check_start(self, xi: object, H: object, field: str = "state",
                    rdot_tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """Validate a start state against ``H``: finite, above the ground, off ``H``, paying out."""
        s = check_state(xi, field)
        h = self.check_departure(H)
        if s[1] < self.y_ground:
            raise ParameterError(f"{field}.y", "the mass starts below the ground: y = "
                                 f"{float(s[1])!r} m, expected >= {self.y_ground} m")
        r = math.hypot(s[0] - h[0], s[1] - h[1])
        if r < 1e-6:
            raise ParameterError(field, f"the mass is at the departure point H (distance {r:.3g} "
                                 "m): the tether direction is undefined; expected distance > 0")
        rdot = ((s[0] - h[0]) * s[2] + (s[1] - h[1]) * s[3]) / r
        if rdot < -rdot_tol:
            raise ParameterError(field, f"the tether is not paying out at the start (d|p - H|/dt"
                                 f" = {rdot:.4g} m/s < 0): the taut-tether model does not apply;"
                                 " expected a start with d|p - H|/dt >= 0")
        return s, h

    def energy(self, xi: np.ndarray) -> np.ndarray:
        """Mechanical energy ``m |v|^2 / 2 + m g y`` of one state or an array of states."""
        x = np.asarray(xi, dtype=float)
        return 0.5 * self.m * (x[..., 2] ** 2 + x[..., 3] ** 2) + self.m * self.g * x[..., 1]


# ----------------------------------------------------------------------------- dynamics
def tether_acceleration(p: ca.SX, u: ca.SX, H: ca.SX, m: float, g: float) -> ca.SX:
    """CasADi expression of ``p''`` (vector form, valid above and below ``H``)."""
    d = p - H
    r = ca.sqrt(ca.dot(d, d))
    return ca.vertcat(0.0, -g) - (u / m) * d / r


def flight_dynamics(m: float, g: float) -> ca.Function:
    """``f(xi, u, H) -> xi_dot`` as a CasADi SX Function."""
    xi = ca.SX.sym("xi", 4)
    u = ca.SX.sym("u")
    H = ca.SX.sym("H", 2)
    acc = tether_acceleration(xi[0:2], u, H, m, g)
    return ca.Function("planar_tether", [xi, u, H], [ca.vertcat(xi[2], xi[3], acc)],
                       ["xi", "u", "H"], ["xi_dot"])


def acceleration(xi: object, u: float, H: object, model: TetherModel) -> np.ndarray:
    """Numerical acceleration ``p''`` at one state (numba kernel)."""
    s = check_state(xi)
    h = check_point(H, "H")
    return np.array(kernels.acceleration(s[0], s[1], float(u), h[0], h[1], model.m, model.g))


# ----------------------------------------------------------------------------- throw state
def throw_state_from_joints(q: object, qd: object, x_base: float = 0.0, y_base: float = 1.695,
                            a1: float = 0.342) -> tuple[np.ndarray, np.ndarray]:
    """End-effector state ``xi0`` and departure point ``H`` at release from the joint state.

    Eqs. 6-7: ``p = base + a1 (S1, -C1) + q3 (S12, -C12)``, ``v = J(q) qd`` (first two rows);
    ``H = base + a1 (S1, -C1)``. Uses the planar manipulator's kernels
    (:mod:`castopt.core.planar_manipulator`) when available, else the same formulas here.

    Parameters
    ----------
    q, qd
        ``(q1, q2, q3)`` [rad, rad, m] and their rates at release.
    x_base, y_base, a1
        Base position and link length [m] (Table II).
    """
    qa = finite_vector(q, 3, "throw.q", "joint values")
    qda = finite_vector(qd, 3, "throw.qd", "joint rates")
    if qa[2] <= 0.0:
        raise ParameterError("throw.q3", f"tether length must be > 0 m, got {qa[2]!r}")
    for name, v in (("x_base", x_base), ("y_base", y_base), ("a1", a1)):
        if not math.isfinite(v):
            raise ParameterError(f"throw.{name}", f"must be finite, got {v!r}")
    if _pm_kinematics is not None:
        P = np.array([x_base, y_base, a1, 0.0, 0.0, 0.0, 1.0, 0.0, 9.81])
        xi = np.array(_pm_kinematics(np.concatenate([qa, qda]), P), dtype=float)
        H = np.array(_pm_departure_point(float(qa[0]), P), dtype=float)
        return xi, H
    return _throw_state_local(qa, qda, x_base, y_base, a1)


def _throw_state_local(q: np.ndarray, qd: np.ndarray, x_base: float, y_base: float,
                       a1: float) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 6-7 evaluated directly (fallback of :func:`throw_state_from_joints`)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    H = np.array([x_base + a1 * s1, y_base - a1 * c1])
    p = H + q[2] * np.array([s12, -c12])
    vx = (a1 * c1 + q[2] * c12) * qd[0] + q[2] * c12 * qd[1] + s12 * qd[2]
    vy = (a1 * s1 + q[2] * s12) * qd[0] + q[2] * s12 * qd[1] - c12 * qd[2]
    return np.array([p[0], p[1], vx, vy]), H


# ----------------------------------------------------------------------------- regime
@dataclass(frozen=True)
class RegimeReport:
    """Whether a sampled trajectory stays taut, paying out and above the ground.

    Attributes
    ----------
    valid
        True when no sample violates the regime (within the tolerances).
    reason
        ``"ok"``, ``"reeling_in"`` (the distance to ``H`` shrinks while ``u > 0``), ``"slack"``
        (``u > 0`` while the distance is below the tether already paid out) or ``"ground"``.
    t
        Time of the first violation (``nan`` when valid).
    min_rdot
        Smallest pay-out speed ``d|p - H|/dt`` over the samples with ``u > 0`` [m/s].
    max_slack
        Largest ``L - |p - H|`` while ``u > 0``, with ``L`` the longest distance so far [m].
    message
        A sentence for the user.
    """

    valid: bool
    reason: str
    t: float
    min_rdot: float
    max_slack: float
    message: str

    def as_dict(self) -> dict[str, object]:
        """Plain values (for JSON)."""
        return {"valid": self.valid, "reason": self.reason, "t": self.t,
                "min_rdot": self.min_rdot, "max_slack": self.max_slack,
                "message": self.message}


def check_regime(t: np.ndarray, x: np.ndarray, u: np.ndarray, H: object,
                 y_ground: float = 0.0, rdot_tol: float = 1e-6,
                 slack_tol: float = 1e-6) -> RegimeReport:
    """Find the first sample where a trajectory leaves the taut, paying-out regime.

    Parameters
    ----------
    t, x
        Sample times ``(n,)`` and states ``(n, 4)``.
    u
        Tension at each sample ``(n,)`` (the value acting just after it).
    H
        Departure point.
    y_ground, rdot_tol, slack_tol
        Ground height and tolerances [m/s], [m].
    """
    h = check_point(H, "H")
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float).reshape(-1)
    d = x[:, 0:2] - h
    r = np.hypot(d[:, 0], d[:, 1])
    rdot = np.einsum("ij,ij->i", d, x[:, 2:4]) / r
    slack = np.maximum.accumulate(r) - r
    pulling = u > 0.0
    min_rdot = float(np.min(rdot[pulling], initial=math.inf))
    max_slack = float(np.max(slack[pulling], initial=0.0))
    bad_in = np.flatnonzero(pulling & (rdot < -rdot_tol))
    bad_slack = np.flatnonzero(pulling & (slack > slack_tol))
    bad_ground = np.flatnonzero(x[:, 1] < y_ground - 1e-9)
    first = [(int(b[0]), name) for b, name in ((bad_in, "reeling_in"), (bad_slack, "slack"),
                                               (bad_ground, "ground")) if b.size]
    if not first:
        return RegimeReport(True, "ok", math.nan, min_rdot, max_slack,
                            "the tether stays taut and paying out")
    i, reason = min(first)
    text = {
        "reeling_in": f"the distance to H shrinks (d|p - H|/dt = {rdot[i]:.4g} m/s) while the "
                      f"tension is {u[i]:.4g} N: the reel would have to wind in",
        "slack": f"the tether is slack by {slack[i]:.4g} m while the tension is {u[i]:.4g} N",
        "ground": f"the mass is below the ground (y = {x[i, 1]:.4g} m)",
    }[reason]
    return RegimeReport(False, reason, float(t[i]), min_rdot, max_slack,
                        f"leaves the taut, paying-out regime at t = {t[i]:.6g} s: {text}")


@dataclass(frozen=True)
class FlightTrajectory:
    """A simulated flight: samples, tension and its regime report."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    regime: RegimeReport
    landed: bool


def simulate_flight(xi0: object, H: object, t_knots: object, u_values: object,
                    model: TetherModel, u_max: float | None = None, dt: float = 1e-3,
                    rdot_tol: float = 1e-6) -> FlightTrajectory:
    """Integrate a piecewise-constant tension (RK4, steps <= ``dt``) until the ground or the end.

    ``u_values[i]`` acts on ``[t_knots[i], t_knots[i + 1])``. The regime is checked on every
    sample and reported (the integration does not stop at a violation; the report says where the
    model stopped being valid).
    """
    s, h = model.check_start(xi0, H, "xi0", rdot_tol)
    tk = np.asarray(t_knots, dtype=float).reshape(-1)
    uv = np.asarray(u_values, dtype=float).reshape(-1)
    if tk.size != uv.size + 1 or np.any(np.diff(tk) < 0) or not np.all(np.isfinite(tk)):
        raise ParameterError("t_knots", "expected len(u_values) + 1 non-decreasing finite times")
    if not np.all(np.isfinite(uv)) or np.any(uv < 0):
        raise ParameterError("u_values", "tensions must be finite and >= 0")
    if u_max is not None and np.any(uv > u_max * (1 + 1e-12)):
        raise ParameterError("u_values", f"tensions must be <= u_max = {u_max} N")
    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError("dt", f"must be > 0, got {dt!r}")
    n = int(np.sum(np.maximum(1, np.ceil(np.diff(tk) / dt - 1e-9)))) + 2
    out_t = np.empty(n)
    out_x = np.empty((n, 4))
    out_u = np.empty(n)
    k = kernels.simulate(s, tk, uv, h[0], h[1], model.m, model.g, model.y_ground, dt,
                         out_t, out_x, out_u)
    t, x, u = out_t[:k].copy(), out_x[:k].copy(), out_u[:k].copy()
    landed = bool(abs(x[-1, 1] - model.y_ground) < 1e-9 and t[-1] < tk[-1] - 1e-12)
    return FlightTrajectory(t, x, u, check_regime(t, x, u, h, model.y_ground, rdot_tol), landed)


__all__ = ["FlightTrajectory", "RegimeReport", "TetherModel", "acceleration", "check_point",
           "check_regime", "check_state", "flight_dynamics", "simulate_flight",
           "tether_acceleration", "throw_state_from_joints"]
