"""Phase controllers of the planar casting manipulator: swing (startup, maintenance), throw, steer.

Every controller has one interface, ``step(time, state, measurement) -> command``:

- ``state`` is the measured joint state ``(q1, q2, q3, q1d, q2d, q3d)`` (encoders);
- ``measurement`` is the latest :class:`TargetMeasurement` (vision), or ``None``;
- the command is a :class:`JointCommand` (``tau1``, ``f3``) for the swing and the link hold, and a
  :class:`SteeringCommand` (tether ``tension`` in ``[0, u_max]`` or ``brake``) for a steering law.

Steering laws (this module: :class:`BrakingTimeController`; later the variational and the
resolving ones) only decide the tether; ``tau1`` during the flight always comes from
:class:`LinkHold`, which keeps ``q1`` at its throwing value (Sec. II-B, last paragraph).

The swing law itself is the numba kernel :func:`swing_law` so that the simulator can run the
startup in a compiled loop; :class:`SwingController` is the same law behind the common interface.

Swing-up design (the paper omits it). With ``q2, q3`` linearised, the absolute tether angle
``theta = q1 + q2`` obeys ``theta'' = -beta sin(theta) + kappa q2''`` near ``q2 = 0``,
``kappa = m3 a1 q3 cos(q2) / b21 > 0``, so the pendulum energy ``E = theta'^2 / 2 + beta (1 -
cos theta)`` changes at the rate ``kappa theta' q2''``. The reference
``q2ref = -q2_max * sat((E* - E) / (band E*)) * tanh(theta' / rate_scale)`` flips the tether
angle against the swing at each turning point, where ``theta''`` has the sign opposite to
``theta``; integrating by parts over the flip, ``dE = -kappa int theta'' q2' dt > 0``: each
half swing adds about ``2 kappa beta Theta q2_max``. From rest (``theta' = 0``) a resonant seed
``q2ref = q2_max sin(sqrt(beta) t)`` starts the swing until ``E >= seed E*``. At ``E >= E*`` the
reference is ``0`` (the paper's maintenance: ``q2 -> 0``, ``q3 -> q3bar``), the zero dynamics
Eq. 3 then conserves the energy (a centre; see docs/planar-manipulator.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from castopt.analytic.ballistic import braking_time_kernel, landing_x_kernel
from castopt.core import planar_manipulator as kern
from castopt.core.jit import jit

# indices into the swing configuration vector (see swing_config)
KP2, KV2, KP3, KV3, Q3BAR, BETA, E_STAR, Q2_MAX, RATE, BAND, SEED, F3_MAX = range(12)
PHASE_PUMP, PHASE_MAINTAIN, PHASE_FLIGHT, PHASE_BRAKED = 0, 1, 2, 3
PHASE_NAMES = ("startup", "maintenance", "flight", "braked")


@dataclass(frozen=True)
class TargetMeasurement:
    """One vision measurement of the target position ``(x, y)`` taken at ``stamp`` [s]."""

    position: tuple[float, float]
    stamp: float


@dataclass(frozen=True)
class JointCommand:
    """Link torque ``tau1`` [N m] and tether tension ``f3`` [N] (``f3 >= 0``)."""

    tau1: float
    f3: float


@dataclass(frozen=True)
class SteeringCommand:
    """A steering decision: a tether tension [N] in ``[0, u_max]``, or the brake (locks ``q3``).

    ``hold_until`` [s] lets a law say that the command stays as it is until that time unless a new
    measurement arrives; the simulator then runs those periods without calling ``step`` (the
    result is the same as calling it every period). The default ``-inf`` asks to be called at
    the next period.
    """

    tension: float = 0.0
    brake: bool = False
    hold_until: float = -math.inf


_BRAKE = SteeringCommand(0.0, True, math.inf)


@jit
def pendulum_energy(x: np.ndarray, beta: float) -> float:
    """``E = theta'^2 / 2 + beta (1 - cos theta)``, tether angle ``theta = q1 + q2`` [1/s^2]."""
    w = x[3] + x[4]
    return 0.5 * w * w + beta * (1.0 - math.cos(x[0] + x[1]))


@jit
def swing_law(x: np.ndarray, t: float, pumping: bool, P: np.ndarray,
              cfg: np.ndarray) -> tuple[float, float, float, float]:
    """One evaluation of the swing law: ``(tau1, f3_saturated, f3_requested, q2ref)``.

    Output tracking ``q2 -> q2ref``, ``q3 -> q3bar`` by PD through the linearising law; ``f3`` is
    saturated to ``[0, f3_max]`` (the caller logs every saturation).
    """
    q2ref = 0.0
    if pumping:
        E = pendulum_energy(x, cfg[BETA])
        sat = (cfg[E_STAR] - E) / (cfg[BAND] * cfg[E_STAR])
        sat = min(1.0, max(0.0, sat))
        if E < cfg[SEED] * cfg[E_STAR]:
            s = math.sin(math.sqrt(cfg[BETA]) * t)
        else:
            s = math.tanh((x[3] + x[4]) / cfg[RATE])
        q2ref = -cfg[Q2_MAX] * sat * s
    u2 = cfg[KP2] * (q2ref - x[1]) - cfg[KV2] * x[4]
    u3 = cfg[KP3] * (cfg[Q3BAR] - x[2]) - cfg[KV3] * x[5]
    tau1, f3 = kern.linearising_law(x, u2, u3, P)
    return tau1, min(cfg[F3_MAX], max(0.0, f3)), f3, q2ref


@jit
def throw_ready(x: np.ndarray, P: np.ndarray, tx: float, ty: float, margin: float,
                settle_q2: float) -> bool:
    """Throwing condition: swing settled, moving towards the target, landing past it by ``margin``,
    and a braking time exists before landing."""
    if abs(x[1]) > settle_q2:
        return False
    xe, ye, vx, vy = kern.kinematics(x, P)
    if vx <= 0.0 or ye < 0.0:
        return False
    if landing_x_kernel(xe, ye, vx, vy, P[kern.GRAV], 0.0) < tx + margin:
        return False
    hx, hy = kern.departure_point(x[0], P)
    R = math.hypot(hx - tx, hy - ty)
    tb = braking_time_kernel(xe, ye, vx, vy, hx, hy, R, P[kern.GRAV])
    return not math.isnan(tb)


class SwingController:
    """Startup (energy pumping) and maintenance (``q2 -> 0``, ``q3 -> q3bar``) behind ``step``.

    Parameters
    ----------
    P
        Model parameter vector.
    cfg
        Swing configuration vector (:func:`castopt.sim.planar_cast.swing_config`).
    """

    def __init__(self, P: np.ndarray, cfg: np.ndarray) -> None:
        self.P = np.ascontiguousarray(P, dtype=float)
        self.cfg = np.ascontiguousarray(cfg, dtype=float)
        self.pumping = True
        self.saturations = 0

    @property
    def phase(self) -> int:
        """:data:`PHASE_PUMP` or :data:`PHASE_MAINTAIN`."""
        return PHASE_PUMP if self.pumping else PHASE_MAINTAIN

    def step(self, time: float, state: np.ndarray,
             measurement: TargetMeasurement | None = None) -> JointCommand:
        """The joint command for this control period (``measurement`` is not used)."""
        x = np.ascontiguousarray(state, dtype=float)
        if self.pumping and pendulum_energy(x, self.cfg[BETA]) >= self.cfg[E_STAR]:
            self.pumping = False
        tau1, f3, f3_req, _ = swing_law(x, time, self.pumping, self.P, self.cfg)
        if f3 != f3_req:
            self.saturations += 1
        return JointCommand(float(tau1), float(f3))


class LinkHold:
    """Computed-torque hold of ``q1`` at ``q1_hold`` during the flight (free or braked tether).

    ``q1'' = -kp1 (q1 - q1_hold) - kv1 q1d`` is realised exactly by the model, given the tether
    tension of the same period (free tether) or the brake (locked tether).
    """

    def __init__(self, P: np.ndarray, q1_hold: float, kp1: float, kv1: float) -> None:
        self.P = np.ascontiguousarray(P, dtype=float)
        self.q1_hold = float(q1_hold)
        self.kp1 = float(kp1)
        self.kv1 = float(kv1)

    def torque(self, state: np.ndarray, f3: float, braked: bool) -> float:
        """``tau1`` for the next control period."""
        x = np.ascontiguousarray(state, dtype=float)
        a = -self.kp1 * (x[0] - self.q1_hold) - self.kv1 * x[3]
        if braked:
            return float(kern.link_hold_torque_braked(x, a, self.P))
        return float(kern.link_hold_torque(x, a, f3, self.P))


@dataclass
class BrakingTimeController:
    """Impulse-based steering (Sec. II-B-1): free unwinding, then the brake at the braking time.

    Whenever the target estimate changes, the braking time ``t_b`` (Eq. 8, corrected; smallest
    positive root of the ballistic quartic about ``H``) is recomputed from the current measured
    state; the brake is engaged at the control instant nearest ``t_b`` and stays engaged. Between
    measurements the command is constant until ``t_b`` (``hold_until``).

    Parameters
    ----------
    P
        Model parameter vector.
    dt
        Control period [s].
    """

    P: np.ndarray
    dt: float
    brake_at: float = math.nan
    braked: bool = False
    last_stamp: float = -math.inf
    status: str = "waiting"
    history: list[tuple[float, float, str]] = field(default_factory=list)

    def step(self, time: float, state: np.ndarray,
             measurement: TargetMeasurement | None) -> SteeringCommand:
        """Tension 0 until the braking time, then the brake."""
        if self.braked:
            return _BRAKE
        if measurement is not None and measurement.stamp != self.last_stamp:
            self.last_stamp = measurement.stamp
            x = np.ascontiguousarray(state, dtype=float)
            xe, ye, vx, vy = kern.kinematics(x, self.P)
            hx, hy = kern.departure_point(x[0], self.P)
            tx, ty = measurement.position
            R = math.hypot(hx - tx, hy - ty)
            tb = braking_time_kernel(xe, ye, vx, vy, hx, hy, R, self.P[kern.GRAV])
            if math.isnan(tb):
                self.status = "no_braking_time"
                self.brake_at = math.nan
            else:
                self.status = "scheduled"
                self.brake_at = time + tb
            self.history.append((time, self.brake_at, self.status))
        if math.isfinite(self.brake_at) and self.brake_at - time < 0.5 * self.dt:
            self.braked = True
            self.status = "braked"
            return _BRAKE
        return SteeringCommand(0.0, False, self.brake_at if math.isfinite(self.brake_at)
                               else math.inf)


class StaticTarget:
    """A target that does not move, seen by a camera every ``period`` seconds."""

    def __init__(self, position: tuple[float, float], period: float) -> None:
        self.position = (float(position[0]), float(position[1]))
        self.period = float(period)
        self._last: TargetMeasurement | None = None

    def true_position(self, time: float) -> tuple[float, float]:
        """Where the target is at ``time``."""
        return self.position

    def next_frame(self, time: float) -> float:
        """Time of the first frame after ``time``."""
        return (math.floor(time / self.period + 1e-9) + 1) * self.period

    def measure(self, time: float) -> TargetMeasurement:
        """The latest frame's measurement at ``time`` (frames at multiples of ``period``)."""
        stamp = math.floor(time / self.period + 1e-9) * self.period
        last = self._last
        if last is not None and last.stamp == stamp:
            return last
        self._last = TargetMeasurement(self.true_position(stamp), stamp)
        return self._last


class SteppedTarget(StaticTarget):
    """A target jumping from ``position`` to ``moved_to`` at ``t_move`` (Fig. 15, trajectory B)."""

    def __init__(self, position: tuple[float, float], moved_to: tuple[float, float],
                 t_move: float, period: float) -> None:
        super().__init__(position, period)
        self.moved_to = (float(moved_to[0]), float(moved_to[1]))
        self.t_move = float(t_move)

    def true_position(self, time: float) -> tuple[float, float]:
        """Where the target is at ``time``."""
        return self.moved_to if time >= self.t_move else self.position


def make_braking_time_controller(P: np.ndarray, dt: float, values: dict) -> BrakingTimeController:
    """Factory of the impulse-based (braking-time) steering law."""
    return BrakingTimeController(np.ascontiguousarray(P, dtype=float), dt)


#: Steering laws by CLI name: ``factory(P, dt, problem_values) -> object with step(t, x, meas)``.
#: Later laws (``variational``, ``resolve``) register here.
STEERING_LAWS = {"impulse": make_braking_time_controller}


def _online_law(name: str):  # noqa: ANN202 - registry factory
    def factory(P: np.ndarray, dt: float, values: dict):  # noqa: ANN202
        from castopt.online.controllers import make_controller

        return make_controller(name, P, dt, values)

    return factory


STEERING_LAWS.update({"variational": _online_law("variational"),
                      "resolve": _online_law("resolve")})


def make_static_target(values: dict) -> StaticTarget:
    """Factory of the static target of ``[task]``."""
    task = values["task"]
    return StaticTarget((task["target_x"], task["target_y"]), task["vision_period"])


#: Target motions by CLI name: ``factory(problem_values) -> object with measure(t)`` and
#: ``true_position(t)``. Later motions register here.
TARGET_MOTIONS = {"static": make_static_target}


def _moving_target(kind: str):  # noqa: ANN202 - registry factory
    def factory(values: dict):  # noqa: ANN202
        from castopt.sim.closed_loop import make_camera_factory

        return make_camera_factory(kind)(values)

    return factory


TARGET_MOTIONS.update({k: _moving_target(k) for k in ("constant_velocity", "random_walk", "step")})
