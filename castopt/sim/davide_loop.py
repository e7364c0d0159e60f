"""The 3D closed loop of DAVIDE: target, stereo camera, controller, plant, catch criterion.

One :class:`DavideLoop` run is one cast (behind ``castopt simulate davide``, the Monte Carlo of
:mod:`castopt.sim.davide_montecarlo`, the figure and notebook 07). Timeline (the throw at
``t = 0``):

1. **Observation.** The target moves at its constant velocity all along; the stereo camera
   (:class:`~castopt.sim.davide_target.StereoCamera`: 62.5 ms frames, each available 20 ms after
   it is taken) sees it for ``pre_frames`` frames before the throw, frames ``-pre_frames .. -1``
   (taken at ``k 62.5 ms``). The controller's filter takes each one when it becomes available.
2. **Throw decision** at the last of them, ``t_d = -62.5 + 20 = -42.5 ms``: the controller plans
   the flight (aim = the filter's prediction at the arrival, nominal from the table, throwing
   angle free) and chooses the throwing angle ``alpha0``. The platform is at ``alpha0`` at the
   throw, turning at ``omega0`` (its phase is set during the spin-up, not simulated); the
   end-effector leaves from ``xi0(alpha0)`` and the platform stays at ``alpha0`` during the
   flight (the model's convention).
3. **Flight.** The plant (:mod:`castopt.core.davide_plant`: the true mass and attachment points,
   the wind) is integrated at ``dt = 1 ms`` under the controller's commands (held per period,
   clipped to ``[0, u_max]`` by the plant). At the first period after a frame's measurement is
   available (frames ``0, 1, ...``) the controller decides on it with the measured end-effector
   state (exact: the end-effector state is measured, e.g. from the cable encoders). The cast
   ends at the arrival of the controller's current plan (exactly: the last period is cut there)
   or at ``t_max``.

**Catch criterion**: ``miss`` is the closest distance between the end-effector and the target
over the samples (every millisecond) at which the end-effector's speed relative to the target
is at most ``relative_speed`` (0.5 m/s); ``caught`` is ``miss <= catch_radius`` (5 cm). A cast
that never comes within that relative speed has ``miss = inf``.
"""

from __future__ import annotations

import json
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.core import davide_plant as dp
from castopt.errors import ParameterError
from castopt.models.davide import attachment_points, throw_state
from castopt.models.davide_ocp import bearing
from castopt.sim.davide_target import FRAME_BATCH, DavideTarget, StereoCamera
from castopt.vision.stereo import FRAME_PERIOD, StereoRig, default_rig

#: Catch radius [m] and the largest relative speed of a catch [m/s] (issue 16).
CATCH_RADIUS = 0.05
RELATIVE_SPEED = 0.5


@dataclass(frozen=True)
class DavideScenario:
    """The world of one cast.

    Parameters
    ----------
    target
        Target position at the throw ``(x, y, z)`` [m].
    velocity
        Target velocity ``(vx, vy, vz)`` [m/s] (constant; ``|v| <= 2``).
    noise_m
        Camera noise: the 3D error of the triangulated target [m RMS per axis], in [0, 0.1].
    mass_error
        Relative error of the plant's mass (see :func:`castopt.core.davide_plant.plant_params`).
    attach_error
        ``(3, 3)`` relative errors of the attachment points, or ``None``.
    wind
        Horizontal disturbance force ``(F_x, F_y)`` [N].
    seed
        Seed of the camera's frames.
    dropout
        Probability that a frame is lost.
    """

    target: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_m: float = 0.004
    mass_error: float = 0.0
    attach_error: tuple[tuple[float, ...], ...] | None = None
    wind: tuple[float, float] = (0.0, 0.0)
    seed: int = 0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for name, size in (("target", 3), ("velocity", 3), ("wind", 2)):
            v = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if v.size != size or not np.all(np.isfinite(v)):
                raise ParameterError(name, f"expected {size} finite numbers, got "
                                     f"{getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(a) for a in v))
        if not (math.isfinite(self.noise_m) and 0.0 <= self.noise_m <= 0.1):
            raise ParameterError("noise_m", f"got {self.noise_m!r}, expected a noise in "
                                 "[0, 0.1] m")
        if float(np.hypot(*self.target[:2])) <= 1e-6:
            raise ParameterError("target", "on the rotation axis: it lies in the platform "
                                 "plane for every throwing angle")
        if self.attach_error is not None:
            a = np.asarray(self.attach_error, dtype=float)
            if a.shape != (3, 3):
                raise ParameterError("attach_error", f"expected (3, 3), got {a.shape}")
            object.__setattr__(self, "attach_error", tuple(tuple(float(v) for v in r)
                                                           for r in a))

    @property
    def speed(self) -> float:
        """Target speed [m/s]."""
        return float(np.linalg.norm(self.velocity))

    def as_dict(self) -> dict[str, Any]:
        """JSON-able description."""
        return {"target": list(self.target), "velocity": list(self.velocity),
                "speed": self.speed, "noise_m": self.noise_m, "mass_error": self.mass_error,
                "attach_error": None if self.attach_error is None
                else [list(r) for r in self.attach_error],
                "wind": list(self.wind), "seed": self.seed, "dropout": self.dropout}


@dataclass
class DavideLoopResult:
    """Summary numbers, the per-period log, the decisions."""

    summary: dict[str, Any]
    log: dict[str, np.ndarray] = field(repr=False)
    decisions: list[Any] = field(default_factory=list, repr=False)

    def save(self, path: str | Path) -> Path:
        """Write the log, the decisions and the summary (JSON) to ``.npz``."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(p, summary=json.dumps(self.summary, default=str),
                            decisions=json.dumps([d.as_dict() for d in self.decisions],
                                                 default=str), **self.log)
        return p


_WARM = [False]


def warm_up(controller: Any) -> None:
    """Load the loop's kernels once per process (kept out of the timings): the plant, the
    correction, the SQP of the nominal."""
    if _WARM[0]:
        return
    from castopt.core.davide_replan import interval_sensitivity, replan, tail_end, tail_states

    g = controller.geom
    att = np.vstack([np.asarray(a, float) for a in attachment_points(0.3, g.b)])
    params = dp.plant_params(att, g.m, g.g, g.u_max)
    x = throw_state(0.3, g)
    dp.plant_run(x, np.zeros((2, 3)), 1e-3, params, 1)
    w = np.ones(2)
    z = np.r_[np.full(6, 5.0), 0.05]
    replan(z, np.ones(7), np.r_[np.zeros(6), 1e-4], np.r_[np.full(6, 10.0), 1.0],
           np.r_[x[:3] + 0.01, x[3:]], w, 1, x, att, g.m, g.g, np.zeros(3), 1e8, 1e-8, 2, 5)
    tail_end(z, w, 1, x, att, g.m, g.g, np.zeros(3), np.zeros((6, 7)), False)
    tail_states(z, w, 1, x, att, g.m, g.g, np.zeros(3))
    interval_sensitivity(x, np.zeros((4, 3)), 1e-3, params, np.arange(3, dtype=np.int64),
                         1e-6, 2)
    _WARM[0] = True


class DavideLoop:
    """One cast of DAVIDE towards a (moving) target seen by the stereo camera.

    Parameters
    ----------
    controller
        A controller of :mod:`castopt.online.davide_controller` (new: one per cast).
    scenario
        The target, the camera noise, the model errors and the wind.
    pre_frames
        Frames seen before the throw (>= 1).
    dt
        Control period and plant step [s].
    catch_radius, relative_speed
        The catch criterion [m, m/s].
    t_max
        Longest simulated flight [s].
    render
        Render the stereo frames and detect the ball in them (80 ms a frame pair) instead of
        the render-free shortcut (the same estimator; ``docs/stereo.md``).
    rig
        The stereo rig (default: :func:`~castopt.vision.stereo.default_rig` turned to the
        target's bearing at the throw).
    frame_batch
        Render-free frames the camera measures together (the ``batch`` of
        :class:`~castopt.sim.davide_target.StereoCamera`; 1: one at a time, the same
        measurements).
    """

    def __init__(self, controller: Any, scenario: DavideScenario, *, pre_frames: int = 8,
                 dt: float = 1e-3, catch_radius: float = CATCH_RADIUS,
                 relative_speed: float = RELATIVE_SPEED, t_max: float = 3.0,
                 render: bool = False, rig: StereoRig | None = None,
                 frame_batch: int = FRAME_BATCH) -> None:
        if getattr(controller, "history", None):
            raise ParameterError("controller", "this controller has already steered a cast "
                                 "(its filter and plan carry over): make a new one per cast")
        if not isinstance(scenario, DavideScenario):
            raise ParameterError("scenario", f"expected a DavideScenario, got "
                                 f"{type(scenario).__name__}")
        if not (isinstance(pre_frames, int) and 1 <= pre_frames <= 64):
            raise ParameterError("pre_frames", f"got {pre_frames!r}, expected an integer in "
                                 "[1, 64]")
        for name, v, lo, hi in (("dt", dt, 1e-5, 0.01), ("catch_radius", catch_radius, 1e-4, 1.0),
                                ("relative_speed", relative_speed, 0.0, 10.0),
                                ("t_max", t_max, 0.1, 30.0)):
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ParameterError(name, f"got {v!r}, expected a number in [{lo:g}, {hi:g}]")
        self.controller = controller
        self.scenario = scenario
        self.pre_frames = pre_frames
        self.dt = float(dt)
        self.catch_radius = float(catch_radius)
        self.relative_speed = float(relative_speed)
        self.t_max = float(t_max)
        sc = scenario
        lead = pre_frames * FRAME_PERIOD + 1.0  # moving since well before the first frame
        start = np.asarray(sc.target) - lead * np.asarray(sc.velocity)
        self.target = DavideTarget(tuple(start), sc.velocity, t0=-lead,
                                   max_speed=max(0.5, sc.speed))
        self.rig = rig if rig is not None else default_rig(bearing(np.asarray(sc.target)))
        self.camera = StereoCamera(self.target, rig=self.rig, noise_m=sc.noise_m,
                                   noise_at=sc.target,
                                   render=render, dropout=sc.dropout, seed=sc.seed,
                                   batch=frame_batch)

    def run(self) -> DavideLoopResult:
        """Simulate the cast (kernel loading is done first and kept out of the wall time)."""
        warm_up(self.controller)
        ctrl, cam, sc, dt = self.controller, self.camera, self.scenario, self.dt
        period, delay = cam.period, cam.delay
        clock = _time.perf_counter
        wall0 = clock()
        cpu0 = _time.thread_time()
        spent = {"camera": 0.0, "throw_decision": 0.0, "decisions": 0.0, "commands": 0.0,
                 "plant": 0.0}
        meas_log: list[tuple[float, float, float, float, float, str]] = []

        def measure(t: float, k: int | None = None) -> Any:
            c0 = clock()
            m = cam.frame(k) if k is not None else cam.measure(t)
            spent["camera"] += clock() - c0
            meas_log.append((t, m.stamp, *m.as_array(), m.status.value))
            return m

        # 1-2: observation and throw decision
        for k in range(-self.pre_frames, 0):
            t_av = k * period + delay
            m = measure(t_av, k)
            c0 = clock()
            ctrl.observe(t_av, m)
            spent["decisions"] += clock() - c0
        t_decide = -period + delay
        c0 = clock()
        alpha0 = ctrl.plan_throw(t_decide)
        spent["throw_decision"] = clock() - c0
        geom = ctrl.geom
        attach = np.vstack([np.asarray(a, float) for a in attachment_points(alpha0, geom.b)])
        params = dp.plant_params(attach, geom.m, geom.g, geom.u_max, mass_error=sc.mass_error,
                                 attach_error=None if sc.attach_error is None
                                 else np.asarray(sc.attach_error), wind=sc.wind)
        x = np.asarray(throw_state(alpha0, geom), dtype=float)
        # 3: flight
        n_max = int(math.ceil(self.t_max / dt)) + 2
        xs = np.empty((n_max + 1, 6))
        us = np.empty((n_max, 3))
        ts = np.empty(n_max + 1)
        xs[0], ts[0] = x, 0.0
        j = 0          # periods done
        t = 0.0
        k_frame = 0    # next frame to decide on
        while True:
            arrival = ctrl.plan.arrival
            t_meas = math.ceil((k_frame * period + delay) / dt - 1e-9) * dt
            t_stop = min(t_meas, arrival, self.t_max)
            n = max(0, int(math.floor((t_stop - t) / dt + 1e-9)))
            n = min(n, n_max - j)
            if n:
                c0 = clock()
                u = ctrl.commands(t, dt, n)
                c1 = clock()
                seg = dp.plant_run(x, u, dt, params, 1)
                spent["commands"] += c1 - c0
                spent["plant"] += clock() - c1
                us[j:j + n] = u
                xs[j + 1:j + n + 1] = seg[1:]
                ts[j + 1:j + n + 1] = t + dt * np.arange(1, n + 1)
                j += n
                t = float(ts[j])
                x = seg[-1].copy()
            if t >= self.t_max - 1e-12 or j >= n_max:
                break
            if arrival - t < dt - 1e-12 and arrival <= t_meas + 1e-12:
                rest = arrival - t
                if rest > 1e-12:  # the last, partial period ends exactly at the arrival
                    u = ctrl.commands(t, rest, 1)
                    dp.plant_advance(x, u[0], rest, params, 1, x)
                    us[j] = u[0]
                    j += 1
                    t = arrival
                    xs[j], ts[j] = x, t
                break
            if t >= t_meas - 1e-12:
                m = measure(t)
                c0 = clock()
                ctrl.decide(t, x, m)
                spent["decisions"] += clock() - c0
                k_frame = cam.frame_index(t) + 1
        wall = clock() - wall0
        spent["cpu"] = _time.thread_time() - cpu0
        return self._result(ts[:j + 1], xs[:j + 1], us[:j], meas_log, wall, t_decide, params,
                            spent)

    def _result(self, ts: np.ndarray, xs: np.ndarray, us: np.ndarray, meas_log: list,
                wall: float, t_decide: float, params: np.ndarray,
                spent: dict[str, float]) -> DavideLoopResult:
        ctrl, sc = self.controller, self.scenario
        true_p = self.target.positions(ts)
        true_v = self.target.velocities(ts)
        dist = np.linalg.norm(xs[:, :3] - true_p, axis=1)
        rel = np.linalg.norm(xs[:, 3:] - true_v, axis=1)
        ok = rel <= self.relative_speed
        miss = float(np.min(dist[ok])) if np.any(ok) else math.inf
        i_miss = int(np.flatnonzero(ok)[np.argmin(dist[ok])]) if np.any(ok) else -1
        hist = list(ctrl.history)
        after = [d for d in hist if d.time >= 0.0]
        comp = np.array([d.compute_s for d in after if d.compute_s > 0.0])
        cpu = np.array([d.compute_cpu_s for d in after if d.compute_s > 0.0])
        statuses: dict[str, int] = {}
        for d in after:
            statuses[d.status_text] = statuses.get(d.status_text, 0) + 1
        t_first = -self.pre_frames * self.camera.period + self.camera.delay
        t_sim = float(ts[-1]) - t_first
        n_ok = sum(1 for r in meas_log if r[-1] == "ok")
        nominal = ctrl.nominal
        fin = np.isfinite(us)
        summary = {
            "controller": ctrl.name, "caught": bool(miss <= self.catch_radius), "miss": miss,
            "decisions": len(after), "real_time_factor": t_sim / wall if wall > 0 else math.inf,
            "arrival_time": float(ts[-1]),
            "nominal_tf": nominal.arrival if nominal is not None else math.nan,
            "miss_time": float(ts[i_miss]) if i_miss >= 0 else math.nan,
            "distance_at_end": float(dist[-1]), "relative_speed_at_end": float(rel[-1]),
            "relative_speed_at_miss": float(rel[i_miss]) if i_miss >= 0 else math.nan,
            "catch_radius": self.catch_radius, "relative_speed_limit": self.relative_speed,
            "ended": "arrival" if ts[-1] < self.t_max - 1e-9 else "t_max",
            "throw": {"decision_time": t_decide, "alpha0": ctrl.alpha0, **ctrl.throw_info},
            "scenario": sc.as_dict(),
            "measurements": {"frames": len(meas_log), "ok": n_ok, "not_ok": len(meas_log) - n_ok,
                             "pre_throw": self.pre_frames},
            "statuses": statuses, "controller_status": ctrl.status_text,
            "failures": ctrl.failures, "holds": ctrl.holds, "lost": ctrl.lost,
            "force_estimate": list(map(float, ctrl.force)),
            "decision_compute_s": {
                "median": float(np.median(comp)) if comp.size else math.nan,
                "p99": float(np.percentile(comp, 99)) if comp.size else math.nan,
                "max": float(np.max(comp)) if comp.size else math.nan},
            "decision_cpu_s": {
                "median": float(np.median(cpu)) if cpu.size else math.nan,
                "p99": float(np.percentile(cpu, 99)) if cpu.size else math.nan,
                "max": float(np.max(cpu)) if cpu.size else math.nan},
            "throw_decision_compute_s": hist[0].compute_s if hist else math.nan,
            "tensions_finite": bool(np.all(fin)),
            "tensions_in_bounds": bool(np.all((us >= 0.0) & (us <= ctrl.u_max))) if us.size
            else True,
            "simulated_time": t_sim, "wall_time": wall, "dt": self.dt,
            "wall_time_by_part": spent,
            "real_time_factor_without_vision": (t_sim / (wall - spent["camera"])
                                                if wall > spent["camera"] else math.inf),
            "real_time_factor_cpu": t_sim / spent["cpu"] if spent["cpu"] > 0 else math.inf,
        }
        log = {"t": ts, "x": xs, "u": us, "target": true_p, "target_velocity": true_v,
               "distance": dist, "relative_speed": rel, "params": params,
               "measurements": np.array([r[:5] for r in meas_log], dtype=float).reshape(-1, 5),
               "measurement_status": np.array([r[5] for r in meas_log])}
        return DavideLoopResult(summary, log, hist)
