"""The 3D target of the DAVIDE closed loop and the stereo camera that observes it.

:class:`DavideTarget` moves at a constant velocity (any horizontal direction, optionally a
vertical component; speed at most ``max_speed``, 0.5 m/s by default) from ``t0`` on and is at
``start`` before.  :class:`StereoCamera` takes a pair of frames every ``period`` (62.5 ms): frame
``k`` is taken at ``k period`` and its measurement becomes available ``delay`` (20 ms) later; the
measurement is that of a :class:`~castopt.vision.stereo.StereoRig` (rendered frames, contour
detection, triangulation with the calibrated cameras, or the render-free shortcut), with the
optional centroid noise given in pixels or as a 3D error in metres.

Axes: those of :mod:`castopt.models.davide` (``z`` up, origin at the platform centroid).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from castopt.errors import ParameterError
from castopt.vision.stereo import (
    FRAME_DELAY,
    FRAME_PERIOD,
    StereoMeasurement,
    StereoRig,
    StereoStatus,
    default_rig,
)

#: Default speed cap [m/s] (issue 16) and the largest cap accepted (four times it).
MAX_SPEED = 0.5
SPEED_LIMIT = 2.0
#: Render-free frames a :class:`StereoCamera` measures together: two seconds of frames.
FRAME_BATCH = 32


def _vector(name: str, value: object, expected: str) -> tuple[float, float, float]:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(name, f"got {value!r}, expected {expected}") from None
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"got {value!r}, expected {expected}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _number(name: str, value: object, lo: float, hi: float, unit: str) -> float:
    if not (isinstance(value, int | float | np.integer | np.floating)
            and math.isfinite(float(value)) and lo <= float(value) <= hi):
        raise ParameterError(name, f"got {value!r}, expected a finite number in [{lo:g}, "
                             f"{hi:g}] {unit}")
    return float(value)


@dataclass(frozen=True)
class DavideTarget:
    """A target moving at constant velocity in 3D.

    Parameters
    ----------
    start
        Position ``(x, y, z)`` [m] at and before ``t0``.
    velocity
        ``(vx, vy, vz)`` [m/s] from ``t0`` on, ``|v| <= max_speed``.
    t0
        When the motion starts [s] (the throw).
    max_speed
        Speed cap [m/s], in ``[0, SPEED_LIMIT]``.
    """

    start: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t0: float = 0.0
    max_speed: float = MAX_SPEED

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector("target.start", self.start,
                                                  "a finite (x, y, z) in m"))
        object.__setattr__(self, "velocity", _vector("target.velocity", self.velocity,
                                                     "a finite (vx, vy, vz) in m/s"))
        object.__setattr__(self, "t0", _number("target.t0", self.t0, -1e9, 1e9, "s"))
        object.__setattr__(self, "max_speed", _number("target.max_speed", self.max_speed, 0.0,
                                                      SPEED_LIMIT, "m/s"))
        speed = math.sqrt(sum(v * v for v in self.velocity))
        if speed > self.max_speed * (1.0 + 1e-12):
            raise ParameterError("target.velocity", f"speed {speed:.6g} m/s, expected at most "
                                 f"max_speed = {self.max_speed:g} m/s")

    @classmethod
    def moving(cls, start: Sequence[float], speed: float = 0.0, heading: float = 0.0,
               climb: float = 0.0, t0: float = 0.0, max_speed: float = MAX_SPEED
               ) -> DavideTarget:
        """A target moving at ``speed`` [m/s] towards ``heading`` (rad, from ``+x`` towards
        ``+y``), the velocity ``climb`` rad above the horizontal (0: horizontal, in
        ``[-pi/2, pi/2]``)."""
        speed = _number("target.speed", speed, 0.0, SPEED_LIMIT, "m/s")
        heading = _number("target.heading", heading, -1e3, 1e3, "rad")
        climb = _number("target.climb", climb, -math.pi / 2, math.pi / 2, "rad")
        v = speed * np.array([math.cos(climb) * math.cos(heading),
                              math.cos(climb) * math.sin(heading), math.sin(climb)])
        return cls(start=tuple(start), velocity=tuple(v), t0=t0, max_speed=max_speed)

    @property
    def speed(self) -> float:
        """``|velocity|`` [m/s]."""
        return math.sqrt(sum(v * v for v in self.velocity))

    def positions(self, times: object) -> np.ndarray:
        """Where the target is at each of ``times``: ``(n, 3)`` (a scalar gives ``(1, 3)``).

        Raises
        ------
        ParameterError
            A NaN or infinite time.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ParameterError("times", "expected finite times in s")
        s = np.maximum(t - self.t0, 0.0)
        return np.asarray(self.start) + s[:, None] * np.asarray(self.velocity)

    def position(self, time: float) -> np.ndarray:
        """Where the target is at ``time``: ``(3,)``."""
        return self.positions(time)[0]

    def velocities(self, times: object) -> np.ndarray:
        """Its velocity at each of ``times``: ``(n, 3)`` (zero before ``t0``)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ParameterError("times", "expected finite times in s")
        moving = (t >= self.t0).astype(float)
        return moving[:, None] * np.asarray(self.velocity)


class StereoCamera:
    """Stereo frames of a :class:`DavideTarget` every ``period``, available ``delay`` later.

    Parameters
    ----------
    target
        The target.
    rig
        The stereo rig (default: :func:`~castopt.vision.stereo.default_rig` turned to the
        bearing of ``target.start``).
    period, delay
        Frame period (> 0) and measurement delay (>= 0) [s].
    noise_m, pixel_sigma
        Centroid noise beyond the images' own, at most one of them: ``pixel_sigma`` [px per
        coordinate] or ``noise_m`` [m RMS per axis of the triangulated point at ``noise_at``],
        converted once by :meth:`StereoRig.pixel_sigma_for`. The rig's ray check
        (``max_reprojection_px``) is widened to 5 ``pixel_sigma`` if it is tighter.
    noise_at
        Where ``noise_m`` is the error (default ``target.start``; a cast gives the target's
        position at the throw: the start of a moving target is up to ~0.75 m away from where
        it is watched and caught, and the error grows with the distance from the cameras).
    noise_sigma
        Sensor noise of the rendered frames [grey levels].
    render
        ``False``: the rig's render-free shortcut (:meth:`StereoRig.observe`).
    dropout
        Probability that a frame gives no measurement (status ``target_lost``), in [0, 1].
    seed
        Seed of the frames (frame ``k`` draws from ``(seed, k)``: the same frame measures the
        same whenever it is asked for).
    batch
        Render-free frames measured together (:meth:`StereoRig.observe_many`, >= 1): asked for
        a frame ``k`` not yet measured, the camera measures frames ``k .. k + batch - 1`` in one
        go (the target's motion does not depend on what the frames are used for) and keeps the
        latest ``4 batch`` frames.  The measurements are those of one frame at a time
        (``batch = 1``: :meth:`StereoRig.observe` per frame).  Rendered frames are measured one
        at a time.
    """

    def __init__(self, target: DavideTarget, rig: StereoRig | None = None,
                 period: float = FRAME_PERIOD, delay: float = FRAME_DELAY,
                 noise_m: float | None = None, pixel_sigma: float | None = None,
                 noise_sigma: float = 2.0, render: bool = True, dropout: float = 0.0,
                 seed: int = 0, batch: int = FRAME_BATCH,
                 noise_at: Sequence[float] | None = None) -> None:
        if not isinstance(target, DavideTarget):
            raise ParameterError("target", f"expected a DavideTarget, got "
                                 f"{type(target).__name__}")
        self.target = target
        self.period = _number("camera.period", period, 1e-6, 10.0, "s")
        self.delay = _number("camera.delay", delay, 0.0, 10.0, "s")
        self.dropout = _number("camera.dropout", dropout, 0.0, 1.0, "")
        self.noise_sigma = _number("camera.noise_sigma", noise_sigma, 0.0, 50.0, "grey levels")
        if not (isinstance(seed, int | np.integer) and 0 <= int(seed) < 2 ** 62):
            raise ParameterError("camera.seed", f"got {seed!r}, expected an integer in "
                                 "[0, 2^62)")
        self.seed = int(seed)
        self.render = bool(render)
        if not (isinstance(batch, int | np.integer) and 1 <= int(batch) <= 1024):
            raise ParameterError("camera.batch", f"got {batch!r}, expected an integer in "
                                 "[1, 1024] frames")
        self.batch = 1 if self.render else int(batch)
        if rig is None:
            x, y, _ = target.start
            rig = default_rig(math.atan2(y, x))
        self.rig = rig
        if noise_m is not None and pixel_sigma is not None:
            raise ParameterError("camera.noise_m", "give noise_m or pixel_sigma, not both")
        if noise_m is not None:
            noise_m = _number("camera.noise_m", noise_m, 0.0, 1.0, "m")
            at = target.start if noise_at is None else _vector("camera.noise_at", noise_at,
                                                               "a finite (x, y, z) in m")
            self.pixel_sigma = rig.pixel_sigma_for(at, noise_m)
        else:
            self.pixel_sigma = _number("camera.pixel_sigma", 0.0 if pixel_sigma is None
                                       else pixel_sigma, 0.0, 100.0, "px")
        # the ray check must let the centroid noise through: 5 sigma (a residual is the
        # difference of two centroids' errors, about sigma per camera)
        if 5.0 * self.pixel_sigma > rig.config.max_reprojection_px:
            self.rig = rig.with_config(replace(rig.config,
                                               max_reprojection_px=5.0 * self.pixel_sigma))
        self._cache: dict[int, StereoMeasurement] = {}
        self._cache_size = 4 * self.batch

    def frame_index(self, time: float) -> int:
        """Index of the latest frame whose measurement is available at ``time``."""
        time = _number("time", time, -1e9, 1e9, "s")
        return math.floor((time - self.delay) / self.period + 1e-9)

    def next_frame(self, time: float) -> float:
        """When the next measurement after ``time`` becomes available [s]."""
        return (self.frame_index(time) + 1) * self.period + self.delay

    def frame(self, k: int) -> StereoMeasurement:
        """The measurement of frame ``k`` (taken at ``k period``)."""
        k = int(k)
        m = self._cache.get(k)
        if m is not None:
            return m
        todo = [j for j in range(k, k + self.batch) if j not in self._cache]
        for j, m in zip(todo, self._measure(todo), strict=True):
            self._cache[j] = m
        while len(self._cache) > self._cache_size:  # the oldest first (insertion order)
            del self._cache[next(iter(self._cache))]
        return self._cache[k]

    def _measure(self, frames: Sequence[int]) -> list[StereoMeasurement]:
        """The measurements of ``frames`` (indices); frame ``k`` draws from ``(seed, k)``."""
        stamps = [k * self.period for k in frames]
        seeds, kept = [], []
        out: list[StereoMeasurement | None] = []
        for i, k in enumerate(frames):
            rng = np.random.default_rng((self.seed, k + 2 ** 20))
            seeds.append(int(rng.integers(0, 2 ** 62)))
            if rng.random() < self.dropout:
                out.append(StereoMeasurement(stamps[i], None, StereoStatus.TARGET_LOST,
                                             "frame dropped", (None, None),
                                             ("target_lost", "target_lost")))
            else:
                out.append(None)
                kept.append(i)
        if not kept:
            return out  # type: ignore[return-value]
        if self.batch == 1:  # one frame at a time (rendered frames always)
            measured = [self.rig.observe(self.target.position(stamps[i]), stamp=stamps[i],
                                         seed=seeds[i], noise_sigma=self.noise_sigma,
                                         pixel_sigma=self.pixel_sigma, render=self.render)
                        for i in kept]
        else:
            measured = self.rig.observe_many(self.target.positions([stamps[i] for i in kept]),
                                             [stamps[i] for i in kept],
                                             [seeds[i] for i in kept], self.pixel_sigma)
        for i, m in zip(kept, measured, strict=True):
            out[i] = m
        return out  # type: ignore[return-value]

    def measure(self, time: float) -> StereoMeasurement:
        """The latest measurement available at ``time``."""
        return self.frame(self.frame_index(time))

