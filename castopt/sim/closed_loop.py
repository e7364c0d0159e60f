"""The real-time closed loop: plant, target motion, camera, steering controller, catch.

One :class:`ClosedLoop` run is one cast of the planar manipulator (:mod:`castopt.sim.planar_cast`
kernels): the startup swing aimed at the target's position when the robot starts, the throw,
then the flight under the steering controller, which runs every control period (0.5 ms) on the
encoder state and the latest camera measurement. The camera takes a frame every
``vision_period`` (62.5 ms); a measurement becomes available ``delay`` after its frame and is the
true position plus Gaussian noise of ``sigma`` (4 mm) per axis, or the position the vision
tracker finds in a rendered frame (``vision=True``, :mod:`castopt.vision`). Target motions start at
the throw: ``static``, ``constant_velocity`` (towards the base, ``speed`` up to 0.5 m/s, or any
ground direction), ``random_walk`` (velocity random walk, speed capped), ``step`` (jump after the
throw). The cast ends when the end-effector reaches the target height descending or the
ground; the target is caught when that point is within ``catch_radius`` (5 cm) of the target.

Every signal is logged per control period (``t``, joint state, ``tau1``, tether force, commanded
tension, brake, end-effector, ``H``, true target, latest measurement) and per controller decision.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from castopt.core import planar_manipulator as kern
from castopt.errors import ParameterError
from castopt.models.planar_manipulator import PlanarManipulatorParams, rest_state
from castopt.sim import planar_cast as pc
from castopt.sim import planar_control as ctl

MOTIONS = ("static", "constant_velocity", "random_walk", "step")


def startup(values: dict[str, dict[str, Any]], target: tuple[float, float],
            P: np.ndarray | None = None) -> dict[str, Any] | None:
    """Startup swing aimed at ``target`` until the throwing condition (compiled loop).

    Returns ``{x, t_throw, xi, H, n, t_pump_end, saturations, logs}`` or None without a throw.
    """
    params = PlanarManipulatorParams.from_mapping(values["model"])
    swing, steer, sim = values["swing"], values["steering"], values["sim"]
    pc.check_target(params, target, steer["q3_max"])
    margin = float(values["throw"]["margin"])
    amplitude, e_star = pc.energy_for_target(params, target[0], margin, swing["amplitude_max"])
    P = params.as_array() if P is None else np.ascontiguousarray(P, dtype=float)
    cfg = pc.swing_config(params, swing, e_star)
    dt, substeps, t_max = float(sim["dt"]), int(sim["substeps"]), float(sim["t_max"])
    nmax = int(round(t_max / dt)) + 1
    log_t, log_x = np.empty(nmax), np.empty((nmax, 6))
    log_u, log_phase = np.empty((nmax, 5)), np.empty(nmax, dtype=np.int64)
    x = rest_state(params)
    n, t_pump_end, sat = pc.run_swing(x, P, cfg, dt, substeps, t_max, target[0], target[1],
                                      margin, swing["settle_q2"], log_t, log_x, log_u,
                                      log_phase)
    if n < 0:
        return None
    xe, ye, vx, vy = kern.kinematics(x, P)
    hx, hy = kern.departure_point(x[0], P)
    return {"x": x, "t_throw": n * dt, "n": n, "xi": np.array([xe, ye, vx, vy]),
            "H": np.array([hx, hy]), "t_pump_end": t_pump_end, "saturations": int(sat),
            "amplitude": amplitude, "log_t": log_t, "log_x": log_x, "log_u": log_u,
            "log_phase": log_phase, "nmax": nmax}


@dataclass
class TargetMotion:
    """Target on the ground (or at a height) moving from the throw on.

    Parameters
    ----------
    start
        Position before the throw [m].
    kind
        One of :data:`MOTIONS`.
    speed, direction
        Speed [m/s] (<= ``max_speed``) and unit direction for ``constant_velocity``
        (default ``(-1, 0)``: towards the base).
    step
        Displacement of ``step`` [m] and ``step_delay`` after the throw [s].
    walk_sigma
        Velocity random-walk intensity [m/s / sqrt(s)] of ``random_walk``; ``seed`` its stream.
    max_speed
        Speed cap [m/s].
    """

    start: tuple[float, float]
    kind: str = "static"
    speed: float = 0.5
    direction: tuple[float, float] = (-1.0, 0.0)
    step: tuple[float, float] = (-0.2, 0.0)
    step_delay: float = 0.1
    walk_sigma: float = 1.0
    max_speed: float = 0.5
    seed: int = 0
    t0: float = math.nan
    _walk: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in MOTIONS:
            raise ParameterError("--target-motion", f"unknown motion {self.kind!r}; expected "
                                 f"one of {MOTIONS}")
        if not (math.isfinite(self.speed) and 0.0 <= self.speed <= self.max_speed + 1e-12):
            raise ParameterError("target.speed", f"{self.speed} m/s, expected in "
                                 f"[0, {self.max_speed}]")
        n = math.hypot(*self.direction)
        if not n > 0:
            raise ParameterError("target.direction", "must be a non-zero vector")
        self.direction = (self.direction[0] / n, self.direction[1] / n)

    def begin(self, t0: float) -> None:
        """The throw happened at ``t0``: the motion starts."""
        self.t0 = float(t0)
        if self.kind == "random_walk":
            rng = np.random.default_rng(self.seed)
            dt = 0.005
            n = 1000  # 5 s of motion
            v = np.zeros(n + 1)
            p = np.zeros(n + 1)
            for i in range(n):
                v[i + 1] = np.clip(v[i] + self.walk_sigma * math.sqrt(dt) * rng.standard_normal(),
                                   -self.max_speed, self.max_speed)
                p[i + 1] = p[i] + 0.5 * (v[i] + v[i + 1]) * dt
            self._walk = p

    def position(self, time: float) -> tuple[float, float]:
        """Where the target is at ``time``."""
        x, y = self.start
        if not math.isfinite(self.t0) or time <= self.t0 or self.kind == "static":
            return (x, y)
        s = time - self.t0
        if self.kind == "constant_velocity":
            return (x + self.speed * self.direction[0] * s, y + self.speed * self.direction[1] * s)
        if self.kind == "step":
            return (x + self.step[0], y + self.step[1]) if s >= self.step_delay else (x, y)
        p = self._walk
        k = min(p.size - 1, s / 0.005)
        i = int(k)
        j = min(i + 1, p.size - 1)
        return (x + p[i] + (k - i) * (p[j] - p[i]), y)


class Camera:
    """Frames every ``period``; a measurement is available ``delay`` after its frame.

    ``sigma`` [m] Gaussian noise per axis, or ``vision=True``: the frame is rendered and the
    tracker of :mod:`castopt.vision` measures it (``sigma`` then ignored). ``dropout`` is the
    probability that a frame gives no position (a NaN measurement).
    """

    def __init__(self, motion: TargetMotion, period: float = 0.0625, delay: float = 0.02,
                 sigma: float = 0.004, seed: int = 0, vision: bool = False,
                 dropout: float = 0.0) -> None:
        for name, value, ok, expected in (
                ("camera.period", period, period > 0, "> 0 s"),
                ("camera.delay", delay, delay >= 0, ">= 0 s"),
                ("camera.sigma", sigma, sigma >= 0, ">= 0 m"),
                ("camera.dropout", dropout, 0 <= dropout <= 1, "in [0, 1]")):
            if not (math.isfinite(value) and ok):  # NaN fails every comparison: checked too
                raise ParameterError(name, f"got {value}, expected a finite value {expected}")
        self.motion = motion
        self.period, self.delay, self.sigma = float(period), float(delay), float(sigma)
        self.rng = np.random.default_rng(seed)
        self.dropout = float(dropout)
        self.vision = vision
        self._cache: dict[int, ctl.TargetMeasurement] = {}
        self._tracker = self._renderer = None
        if vision:
            from castopt.vision import Renderer, Tracker

            self._renderer = Renderer()
            self._tracker = Tracker()

    def true_position(self, time: float) -> tuple[float, float]:
        """Where the target is."""
        return self.motion.position(time)

    def _frame_index(self, time: float) -> int:
        return math.floor((time - self.delay) / self.period + 1e-9)

    def next_frame(self, time: float) -> float:
        """When the next measurement becomes available."""
        return (self._frame_index(time) + 1) * self.period + self.delay

    def measure(self, time: float) -> ctl.TargetMeasurement:
        """The latest available measurement at ``time`` (the first call starts the motion when
        nobody did: the simulator asks first at the throw)."""
        if not math.isfinite(self.motion.t0):
            self.motion.begin(time)
        k = self._frame_index(time)
        if k in self._cache:
            return self._cache[k]
        stamp = k * self.period
        p = self.motion.position(stamp)
        if self.rng.random() < self.dropout:
            pos = (math.nan, math.nan)
        elif self.vision:
            frame = self._renderer.render(p, seed=int(k) & 0x7FFFFFFF)
            res = self._tracker.process(frame, timestamp=stamp)
            pos = tuple(res.position) if res.ok else (math.nan, math.nan)
        else:
            n = self.rng.standard_normal(2) * self.sigma
            pos = (p[0] + n[0], p[1] + n[1])
        m = ctl.TargetMeasurement((float(pos[0]), float(pos[1])), stamp)
        self._cache = {k: m}
        return m


_WARM = [False]


def warm_up() -> None:
    """Load every kernel of the loop once per process (kept out of the real-time factor)."""
    if _WARM[0]:
        return
    pc.warm_up()
    from castopt.core import online as ok

    ok.flight_u(np.array([1.0, 1.0, 1.0, 0.0]), 0.1, 0.0, 1.5, 2.0, 0.0, 0.084, 9.81, 0.0, 0.1,
                0.01, np.empty(9))
    _WARM[0] = True


@dataclass
class ClosedLoopResult:
    """Summary numbers and the per-period log of one closed-loop cast."""

    summary: dict[str, Any]
    log: dict[str, np.ndarray] = field(repr=False)
    decisions: list[Any] = field(default_factory=list, repr=False)

    def save(self, path: Any) -> Any:
        """Write the log and the summary (JSON) to ``.npz``."""
        import json
        from pathlib import Path

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        dec = np.array([(d.time, d.target[0], d.target[1], d.tension, d.compute_s)
                        for d in self.decisions]).reshape(-1, 5)
        np.savez_compressed(p, summary=json.dumps(self.summary, default=str),
                            decisions=dec,
                            decision_status=np.array([d.status for d in self.decisions]),
                            **self.log)
        return p


class ClosedLoop:
    """One closed-loop cast.

    Parameters
    ----------
    values
        Validated ``planar_manipulator`` problem values.
    controller
        A steering controller (``step(time, state, measurement)``), e.g. from
        :func:`castopt.online.controllers.make_controller`.
    motion
        :class:`TargetMotion`; its ``start`` is where the robot aims its swing.
    camera
        :class:`Camera` (default: period from ``task.vision_period``, 20 ms delay, 4 mm noise).
    plant_P
        The plant's parameter vector (default: the problem's; the Monte Carlo perturbs it).
    catch_radius
        Catch criterion [m] (default ``steering.catch_radius``).
    """

    def __init__(self, values: dict[str, dict[str, Any]], controller: Any, motion: TargetMotion,
                 camera: Camera | None = None, plant_P: np.ndarray | None = None,
                 catch_radius: float | None = None) -> None:
        self.values = values
        self.controller = controller
        self.motion = motion
        self.camera = camera or Camera(motion, values["task"]["vision_period"])
        params = PlanarManipulatorParams.from_mapping(values["model"])
        self.P = params.as_array() if plant_P is None else np.asarray(plant_P, float)
        self.catch_radius = float(values["steering"]["catch_radius"] if catch_radius is None
                                  else catch_radius)
        if not (math.isfinite(self.catch_radius) and self.catch_radius > 0):
            raise ParameterError("catch_radius", f"must be > 0 m, got {self.catch_radius}")

    def run(self, start: dict[str, Any] | None = None) -> ClosedLoopResult:
        """Simulate; ``start`` may be a precomputed :func:`startup` (the same throw reused).

        Kernel loading (numba cache) is done first and kept out of the wall time.
        """
        warm_up()
        wall0 = _time.perf_counter()
        cpu0 = _time.process_time()
        v = self.values
        st = start if start is not None else startup(v, self.motion.start, self.P)
        if st is None:
            s = {"thrown": False, "caught": False, "miss": math.inf}
            return ClosedLoopResult(s, {})
        steer, sim = v["steering"], v["sim"]
        dt, substeps = float(sim["dt"]), int(sim["substeps"])
        P = self.P
        x = st["x"].copy()
        n0 = st["n"]
        t_throw = st["t_throw"]
        self.motion.begin(t_throw)
        n_flight_max = int(round(3.0 / dt))
        log_x = np.empty((n_flight_max + 1, 6))
        log_u = np.empty((n_flight_max + 1, 5))
        meas_log = np.full((n_flight_max + 1, 2), np.nan)
        hold = ctl.LinkHold(P, x[0], steer["kp1"], steer["kv1"])
        u_max = float(steer["u_max"])
        work = np.empty((5, 6))
        ctrl = np.array([0.0, 0.0, hold.q1_hold, hold.kp1, hold.kv1, dt / substeps, substeps,
                         0.0, 0.0, math.nan, math.nan, 0.0])
        braked = False
        n = 0
        n_brake = -1
        calls = 0
        code = 0
        cam = self.camera
        ctrl_time = 0.0
        while n < n_flight_max:
            t = t_throw + n * dt
            meas = cam.measure(t)
            c0 = _time.perf_counter()
            cmd = self.controller.step(t, x, meas)
            ctrl_time += _time.perf_counter() - c0
            calls += 1
            if cmd.brake and not braked:
                kern.brake_impulse(x, P)
                braked = True
                n_brake = n
                ctrl[0] = 1.0
            n_end = n + 1
            if cmd.hold_until > t + dt:
                j_frame = math.ceil((cam.next_frame(t) - t_throw) / dt - 1e-9)
                j_hold = (math.floor((cmd.hold_until - t_throw - 0.5 * dt) / dt) + 1
                          if math.isfinite(cmd.hold_until) else n_flight_max)
                n_end = max(n + 1, min(j_frame, j_hold, n_flight_max))
            f3_cmd = float(cmd.tension)
            ctrl[1] = 0.0 if braked else min(u_max, max(0.0, f3_cmd)) \
                if math.isfinite(f3_cmd) else 0.0
            ctrl[11] = f3_cmd
            tx, ty = meas.position
            ctrl[7], ctrl[8] = (tx, ty) if math.isfinite(tx) and math.isfinite(ty) else (0, 0)
            meas_log[n:n_end] = meas.position
            n, code = pc.flight_run(x, P, ctrl, work, log_x, log_u, n, n_end,
                                    self.motion.position(t)[1])
            if code:
                break
        tt = t_throw + np.arange(n) * dt
        ee, H = pc.end_effector_states(log_x[:n], P)
        true = np.array([self.motion.position(s) for s in tt])
        brake = np.zeros(n, dtype=np.int8)
        if n_brake >= 0:
            brake[n_brake:] = 1
        f3 = log_u[:n, 1]
        miss, t_end, point = math.inf, tt[-1] if n else t_throw, [math.nan, math.nan]
        if code == 1 and n >= 2:
            (px, py), (xe, ye) = ee[-2, :2], ee[-1, :2]
            ptx, pty = true[-1]
            s = (py - pty) / (py - ye)
            cx = px + s * (xe - px)
            point, miss, t_end = [cx, pty], abs(cx - ptx), tt[-2] + s * dt
        elif n:
            point = ee[-1, :2].tolist()
            miss = float(np.hypot(*(ee[-1, :2] - true[-1])))
        # slack tether: braked with a negative constraint force, or a commanded pull while the
        # tether reels in (q3d < 0) -- events counted as entries into such a state
        slack = (brake == 1) & (f3 < 0.0) | (brake == 0) & (f3 > 1e-9) & (log_x[:n, 5] < -0.01)
        slack_events = int(np.sum(slack[1:] & ~slack[:-1]) + (slack[0] if n else 0))
        applied = np.where(brake == 1, np.nan, f3)
        tv = float(np.nansum(np.abs(np.diff(applied[np.isfinite(applied)])))) if n > 1 else 0.0
        wall = _time.perf_counter() - wall0
        cpu = _time.process_time() - cpu0
        t_sim = t_end if start is None else t_end - t_throw
        summary = {
            "controller": getattr(self.controller, "name", type(self.controller).__name__),
            "motion": self.motion.kind, "target_start": list(self.motion.start),
            "thrown": True, "t_throw": t_throw, "t_end": t_end, "flight_time": t_end - t_throw,
            "miss": float(miss), "caught": bool(miss <= self.catch_radius),
            "catch_radius": self.catch_radius, "crossing_point": point,
            "target_at_end": list(true[-1]) if n else list(self.motion.start),
            "min_distance": float(np.min(np.hypot(*(ee[:, :2] - true).T))) if n else math.inf,
            "braked": braked, "t_brake": t_throw + n_brake * dt if n_brake >= 0 else math.nan,
            "tension_total_variation": tv, "slack_events": slack_events,
            "max_tension": float(np.nanmax(applied)) if np.any(np.isfinite(applied)) else 0.0,
            "controller_status": getattr(self.controller, "status", ""),
            "controller_table": getattr(self.controller, "table_source", None),
            "controller_calls": calls, "decisions": len(getattr(self.controller, "history", [])),
            "controller_time": ctrl_time, "nan_holds": getattr(self.controller, "nan_holds", 0),
            "simulated_time": t_sim, "wall_time": wall, "cpu_time": cpu,
            "real_time_factor": t_sim / wall if wall > 0 else math.inf,
            "real_time_factor_cpu": t_sim / cpu if cpu > 0 else math.inf,
            "end_code": int(code), "startup_reused": start is not None,
        }
        log = {"t": tt, "x": log_x[:n].copy(), "tau1": log_u[:n, 0].copy(), "f3": f3.copy(),
               "f3_requested": log_u[:n, 2].copy(), "brake": brake, "ee": ee, "H": H,
               "target_true": true, "target_measured": meas_log[:n].copy(),
               "braking_gap": log_u[:n, 4].copy(), "P": P,
               "startup_t": st["log_t"][:n0].copy(), "startup_x": st["log_x"][:n0].copy(),
               "startup_u": st["log_u"][:n0].copy()}
        return ClosedLoopResult(summary, log, list(getattr(self.controller, "history", [])))


def make_camera_factory(kind: str) -> Any:
    """A :data:`castopt.sim.planar_control.TARGET_MOTIONS` factory for motion ``kind``."""

    def factory(values: dict[str, Any]) -> Camera:
        task = values["task"]
        motion = TargetMotion((task["target_x"], task["target_y"]), kind)
        return Camera(motion, task["vision_period"])

    return factory


def run_command(args: Any, pf: Any, overrides: dict[str, str], P: np.ndarray) -> dict[str, Any]:
    """``castopt simulate planar`` with an online controller or a moving target."""
    import shlex
    import sys
    from pathlib import Path

    from castopt.online.controllers import make_controller

    v = pf.values
    task = v["task"]
    motion = TargetMotion((task["target_x"], task["target_y"]), args.target_motion,
                          speed=args.speed)
    cam = Camera(motion, task["vision_period"], args.delay, args.noise, vision=args.vision)
    ctrl = make_controller(args.controller, P, float(v["sim"]["dt"]), v)
    res = ClosedLoop(v, ctrl, motion, cam, catch_radius=args.catch_radius).run()
    summary = dict(res.summary)
    summary["problem_digest"] = pf.digest()
    summary["decisions_list"] = [{"t": d.time, "target": list(d.target), "tension": d.tension,
                                  "status": d.status} for d in res.decisions]
    if args.out:
        out = Path(args.out)
        summary["command"] = " ".join(shlex.quote(a) for a in ["castopt", *sys.argv[1:]])
        res.summary = summary
        written = {"log": str(res.save(out / "closed_loop.npz"))}
        from castopt.figures import fig17, fig18
        from castopt.figures.save import save_figure

        for name, fig in (("fig17", fig17.draw({args.controller: res})),
                          ("fig18", fig18.draw(res, f"({args.controller})"))):
            written[name] = str(save_figure(fig, out / f"{name}.png", name=name,
                                            overrides=overrides))
        summary["written"] = written
    keys = ("miss", "caught", "controller", "motion", "t_throw", "t_end", "flight_time",
            "tension_total_variation", "slack_events", "real_time_factor")
    head = {k: summary[k] for k in keys if k in summary}
    return {**head, **{k: val for k, val in summary.items() if k not in head}}
