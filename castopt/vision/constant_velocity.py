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
        self.x = np.zeros(4)
        self.P = np.zeros((4, 4))

    @property
    def initialised(self) -> bool:
        """True after the first accepted fix."""
        return self.t is not None

    def _propagate(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.accel_psd
        Q1 = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = Q1
        Q[np.ix_([1, 3], [1, 3])] = Q1
        return F @ self.x, F @ self.P @ F.T + Q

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
        z = np.asarray(position, dtype=float)
        if z.shape != (2,) or not np.all(np.isfinite(z)):
            raise ParameterError("position", f"expected a finite (x, y) in m, got {position!r}")
        if not math.isfinite(t):
            raise ParameterError("t", f"expected a finite time in s, got {t!r}")
        r2 = self.position_sigma ** 2
        if self.t is None:
            self.t = float(t)
            self.x = np.array([z[0], z[1], 0.0, 0.0])
            s2 = self.initial_speed_sigma ** 2
            self.P = np.diag([r2, r2, s2, s2])
            return True
        if t < self.t:
            raise ParameterError("t", f"{t!r} s is before the last fix at {self.t!r} s")
        x, P = self._propagate(float(t) - self.t)
        Hm = np.zeros((2, 4))
        Hm[0, 0] = Hm[1, 1] = 1.0
        S = Hm @ P @ Hm.T + r2 * np.eye(2)
        innov = z - Hm @ x
        if self.gate_sigma is not None:
            d2 = float(innov @ np.linalg.solve(S, innov))
            if d2 > self.gate_sigma ** 2:
                return False
        K = P @ Hm.T @ np.linalg.inv(S)
        self.x = x + K @ innov
        IKH = np.eye(4) - K @ Hm
        self.P = IKH @ P @ IKH.T + K @ (r2 * np.eye(2)) @ K.T
        self.t = float(t)
        return True

    def observe(self, result: object) -> bool:
        """Update from a :class:`~castopt.vision.track.TrackResult`; non-OK results are skipped."""
        if not getattr(result, "ok", False):
            return False
        return self.update(result.timestamp, result.position)

    def predict(self, t: float) -> Prediction:
        """Estimate at time ``t >= `` the last fix, without changing the filter.

        Raises
        ------
        ParameterError
            Before the first fix, or ``t`` earlier than the last fix.
        """
        if self.t is None:
            raise ParameterError("filter", "no fix yet: call update() with a position first")
        if not math.isfinite(t) or t < self.t:
            raise ParameterError("t", f"expected a time >= the last fix {self.t!r} s, got {t!r}")
        x, P = self._propagate(float(t) - self.t)
        sigma = math.sqrt(0.5 * (P[0, 0] + P[1, 1]))
        return Prediction(float(t), (float(x[0]), float(x[1])), (float(x[2]), float(x[3])), sigma)
