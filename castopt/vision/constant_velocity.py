"""Constant-velocity Kalman filter of the target position on the plane.

State ``(x, y, vx, vy)``; the motion model is a constant velocity disturbed by white acceleration
of spectral density ``accel_psd`` (m^2 s^-3) per axis; a measurement is the position with
standard deviation ``position_sigma`` (m) per axis.  The control loop needs the target *now*, not
at the last frame (62.5 ms old at 16 fps): :meth:`ConstantVelocityFilter.predict` extrapolates the
estimate to any later time without changing the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from castopt.errors import ParameterError


@dataclass(frozen=True)
class Prediction:
    """Filter estimate at one time.

    Attributes
    ----------
    t
        Time, seconds.
    position, velocity
        ``(x, y)`` metres and ``(vx, vy)`` m/s.
    position_sigma
        Standard deviation of the position estimate per axis (square root of the mean of the
        two position variances), metres.
    """

    t: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    position_sigma: float


class ConstantVelocityFilter:
    """Track position and velocity of the target from timestamped position fixes.

    Parameters
    ----------
    accel_psd
        White-acceleration spectral density per axis, m^2/s^3, > 0. A target whose speed changes
        by ~0.5 m/s over ~0.5 s has accelerations ~1 m/s^2: the default 1.0 suits that.
    position_sigma
        Measurement standard deviation per axis, metres, > 0.
    initial_speed_sigma
        Prior standard deviation of the velocity at the first fix, m/s, > 0.
    gate_sigma
        Fixes further than this many standard deviations from the prediction are rejected
        (``update`` returns False); ``None`` accepts every fix.
    """

    def __init__(self, accel_psd: float = 1.0, position_sigma: float = 1e-3,
                 initial_speed_sigma: float = 1.0, gate_sigma: float | None = None) -> None:
        for name, value in (("accel_psd", accel_psd), ("position_sigma", position_sigma),
                            ("initial_speed_sigma", initial_speed_sigma)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"filter.{name}", f"got {value!r}, expected a number > 0")
        if gate_sigma is not None and not gate_sigma > 0:
            raise ParameterError("filter.gate_sigma", f"got {gate_sigma!r}, expected > 0 or None")
        self.accel_psd = float(accel_psd)
        self.position_sigma = float(position_sigma)
        self.initial_speed_sigma = float(initial_speed_sigma)
        self.gate_sigma = gate_sigma
        self.reset()

    def reset(self) -> None:
        """Forget every fix."""
        self.t: float | None = None
        # the two axes are independent (diagonal Q and R, diagonal prior): one 2-state filter
        # per axis, (position, velocity) with covariance (p_pp, p_pv, p_vv), in plain floats
        self._s = [[0.0, 0.0], [0.0, 0.0]]
        self._c = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]

    @property
    def x(self) -> np.ndarray:
        """State estimate ``(x, y, vx, vy)`` at the last fix."""
        (px, vx), (py, vy) = self._s
        return np.array([px, py, vx, vy])

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the covariance's usual name
        """Covariance of :attr:`x` (4 x 4)."""
        out = np.zeros((4, 4))
        for a, (cpp, cpv, cvv) in enumerate(self._c):
            out[a, a], out[a, a + 2], out[a + 2, a], out[a + 2, a + 2] = cpp, cpv, cpv, cvv
        return out

    @property
    def initialised(self) -> bool:
        """True after the first accepted fix."""
        return self.t is not None

    def _propagate_axis(self, a: int, dt: float) -> tuple[float, float, float, float, float]:
        """Axis ``a`` propagated by ``dt``: ``(p, v, c_pp, c_pv, c_vv)``."""
        p, v = self._s[a]
        cpp, cpv, cvv = self._c[a]
        q = self.accel_psd
        return (p + v * dt, v,
                cpp + 2.0 * dt * cpv + dt * dt * cvv + q * dt ** 3 / 3.0,
                cpv + dt * cvv + q * dt * dt / 2.0,
                cvv + q * dt)

    def update(self, t: float, position: tuple[float, float]) -> bool:
        """Incorporate a position fix taken at time ``t``.

        Returns
        -------
        bool
            False when the fix was rejected by the gate (the state is unchanged).

        Raises
        ------
        ParameterError
            ``t`` earlier than the last fix, or a non-finite input.
        """
        try:
            zx, zy = float(position[0]), float(position[1])
            ok = len(position) == 2 and math.isfinite(zx) and math.isfinite(zy)
        except (TypeError, ValueError, IndexError):
            ok = False
        if not ok:
            raise ParameterError("position", f"expected a finite (x, y) in m, got {position!r}")
        if not math.isfinite(t):
            raise ParameterError("t", f"expected a finite time in s, got {t!r}")
        r2 = self.position_sigma ** 2
        if self.t is None:
            self.t = float(t)
            s2 = self.initial_speed_sigma ** 2
            self._s = [[zx, 0.0], [zy, 0.0]]
            self._c = [[r2, 0.0, s2], [r2, 0.0, s2]]
            return True
        if t < self.t:
            raise ParameterError("t", f"{t!r} s is before the last fix at {self.t!r} s")
        dt = float(t) - self.t
        pred = [self._propagate_axis(0, dt), self._propagate_axis(1, dt)]
        innov = (zx - pred[0][0], zy - pred[1][0])
        S = (pred[0][2] + r2, pred[1][2] + r2)
        if self.gate_sigma is not None:
            d2 = innov[0] ** 2 / S[0] + innov[1] ** 2 / S[1]
            if d2 > self.gate_sigma ** 2:
                return False
        for a in (0, 1):
            p, v, cpp, cpv, cvv = pred[a]
            kp, kv = cpp / S[a], cpv / S[a]
            self._s[a] = [p + kp * innov[a], v + kv * innov[a]]
            # Joseph form (I - K H) P (I - K H)^T + K R K^T, written out for H = (1, 0)
            npp = (1.0 - kp) ** 2 * cpp + kp * kp * r2
            npv = (1.0 - kp) * (cpv - kv * cpp) + kp * kv * r2
            nvv = cvv - 2.0 * kv * cpv + kv * kv * cpp + kv * kv * r2
            self._c[a] = [npp, npv, nvv]
        self.t = float(t)
        return True

    def observe(self, result: object) -> bool:
        """Update from a :class:`~castopt.vision.track.TrackResult`; non-OK results are skipped."""
        if not getattr(result, "ok", False):
            return False
        return self.update(result.timestamp, result.position)

    def predict(self, t: float) -> Prediction:
        """Estimate at a time ``t`` at or after the last fix, without changing the filter.

        Raises
        ------
        ParameterError
            Before the first fix, or ``t`` earlier than the last fix.
        """
        if self.t is None:
            raise ParameterError("filter", "no fix yet: call update() with a position first")
        if not math.isfinite(t) or t < self.t:
            raise ParameterError("t", f"expected a time >= the last fix {self.t!r} s, got {t!r}")
        dt = float(t) - self.t
        px, vx, cxx, _, _ = self._propagate_axis(0, dt)
        py, vy, cyy, _, _ = self._propagate_axis(1, dt)
        sigma = math.sqrt(0.5 * (cxx + cyy))
        return Prediction(float(t), (px, py), (vx, vy), sigma)
