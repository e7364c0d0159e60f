"""Constant-velocity Kalman filter of the DAVIDE target in 3D.

State ``(p, v)`` per axis (``x``, ``y``, ``z`` independent): a constant velocity disturbed by white
acceleration of spectral density ``accel_psd`` [m^2/s^3]; a fix is the position with standard
deviation ``position_sigma`` [m] per axis. The filter is updated at each stereo frame's *stamp*
(when the frames were taken, 20 ms before the measurement is available) and
:meth:`TargetFilter3D.predict` extrapolates to any later time (the controller's arrival time)
without changing it. The planar filter of :mod:`castopt.vision.constant_velocity` is the same
per axis; this one has the third axis and the velocity covariance the predicted aim needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from castopt.errors import ParameterError


@dataclass(frozen=True)
class Prediction3D:
    """Filter estimate at one time: position and velocity ``(3,)`` and the standard deviation
    of the position per axis (root mean of the three variances) [m]."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    position_sigma: float


class TargetFilter3D:
    """Track a target's 3D position and velocity from time-stamped position fixes.

    Parameters
    ----------
    accel_psd
        White-acceleration spectral density per axis [m^2/s^3], > 0.
    position_sigma
        Measurement standard deviation per axis [m], > 0.
    initial_speed_sigma
        Prior standard deviation of each velocity component at the first fix [m/s], > 0.
    """

    def __init__(self, accel_psd: float = 1e-5, position_sigma: float = 0.005,
                 initial_speed_sigma: float = 0.3) -> None:
        for name, value in (("accel_psd", accel_psd), ("position_sigma", position_sigma),
                            ("initial_speed_sigma", initial_speed_sigma)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"filter.{name}", f"got {value!r}, expected a finite "
                                     "number > 0")
        self.accel_psd = float(accel_psd)
        self.position_sigma = float(position_sigma)
        self.initial_speed_sigma = float(initial_speed_sigma)
        self.reset()

    def reset(self) -> None:
        """Forget every fix."""
        self.t: float | None = None
        self.fixes = 0
        self._p = np.zeros(3)
        self._v = np.zeros(3)
        # per-axis covariance (c_pp, c_pv, c_vv), identical for the three axes (same noise,
        # same prior, same times)
        self._c = (0.0, 0.0, 0.0)

    @property
    def initialised(self) -> bool:
        """True after the first fix."""
        return self.t is not None

    def _propagated(self, dt: float) -> tuple[float, float, float]:
        cpp, cpv, cvv = self._c
        q = self.accel_psd
        return (cpp + 2.0 * dt * cpv + dt * dt * cvv + q * dt ** 3 / 3.0,
                cpv + dt * cvv + q * dt * dt / 2.0, cvv + q * dt)

    def update(self, t: float, position: np.ndarray) -> None:
        """Incorporate the fix ``position`` ``(3,)`` taken at ``t``.

        Raises
        ------
        ParameterError
            A non-finite input, or ``t`` before the last fix.
        """
        z = np.asarray(position, dtype=float).reshape(-1)
        if z.size != 3 or not np.all(np.isfinite(z)):
            raise ParameterError("position", f"expected a finite (x, y, z) in m, got "
                                 f"{position!r}")
        if not (isinstance(t, int | float) and math.isfinite(t)):
            raise ParameterError("t", f"expected a finite time in s, got {t!r}")
        r2 = self.position_sigma ** 2
        self.fixes += 1
        if self.t is None:
            self.t = float(t)
            self._p = z.copy()
            self._v = np.zeros(3)
            self._c = (r2, 0.0, self.initial_speed_sigma ** 2)
            return
        if t < self.t:
            raise ParameterError("t", f"{t!r} s is before the last fix at {self.t!r} s")
        dt = float(t) - self.t
        cpp, cpv, cvv = self._propagated(dt)
        p = self._p + dt * self._v
        s = cpp + r2
        kp, kv = cpp / s, cpv / s
        innov = z - p
        self._p = p + kp * innov
        self._v = self._v + kv * innov
        # Joseph form for H = (1, 0)
        npp = (1.0 - kp) ** 2 * cpp + kp * kp * r2
        npv = (1.0 - kp) * (cpv - kv * cpp) + kp * kv * r2
        nvv = cvv - 2.0 * kv * cpv + kv * kv * cpp + kv * kv * r2
        self._c = (npp, npv, nvv)
        self.t = float(t)

    def predict(self, t: float) -> Prediction3D:
        """Estimate at ``t`` (at or after the last fix), without changing the filter.

        Raises
        ------
        ParameterError
            Before the first fix, or ``t`` before the last fix.
        """
        if self.t is None:
            raise ParameterError("filter", "no fix yet: call update() with a position first")
        if not (math.isfinite(t) and t >= self.t):
            raise ParameterError("t", f"expected a time >= the last fix {self.t!r} s, got {t!r}")
        dt = float(t) - self.t
        cpp, _, _ = self._propagated(dt)
        return Prediction3D(float(t), self._p + dt * self._v, self._v.copy(), math.sqrt(cpp))
