"""One simulated cast of the planar manipulator: startup -> throw -> steering, on one plant.

The plant is Eq. 1 (derived model, :mod:`castopt.core.planar_manipulator`) integrated by classical
RK4 with ``substeps`` steps per control period ``dt`` (0.5 ms by default), the commands held over
the period. The brake locks ``q3`` through an impulse on joint 3 (:func:`~castopt.core.
planar_manipulator.brake_impulse`) and from then on the plant runs in its braked mode, where the
tether force is the constraint force. The startup runs in a compiled loop (:func:`run_swing`, the
same law as :class:`~castopt.sim.planar_control.SwingController`); the flight calls the steering
controller's ``step(time, state, measurement)`` every period.

Never a negative tether force: the swing law's ``f3`` is saturated to ``[0, f3_max]``, a steering
tension to ``[0, u_max]``; each saturation is counted, and a negative *constraint* force while
braked (the tether would go slack) is reported in the summary.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from castopt.analytic.ballistic import landing_x_kernel, solve_braking
from castopt.core import planar_manipulator as kern
from castopt.core.jit import jit
from castopt.errors import ParameterError
from castopt.models.planar_manipulator import SCHEMA, PlanarManipulatorParams, rest_state
from castopt.sim import planar_control as ctl

SCHEMA_SWING_DEFAULTS = {k: f.default for k, f in SCHEMA.sections["swing"].items()}


class SteeringLaw(Protocol):
    """What a steering controller provides (the braking-time law, later variational/resolve)."""

    def step(self, time: float, state: np.ndarray,
             measurement: ctl.TargetMeasurement | None) -> ctl.SteeringCommand:
        """Tension or brake for the next control period."""
        ...


def swing_config(params: PlanarManipulatorParams, swing: dict[str, Any],
                 energy_target: float) -> np.ndarray:
    """The configuration vector of :func:`~castopt.sim.planar_control.swing_law`."""
    cfg = np.zeros(12)
    cfg[ctl.KP2], cfg[ctl.KV2] = swing["kp2"], swing["kv2"]
    cfg[ctl.KP3], cfg[ctl.KV3] = swing["kp3"], swing["kv3"]
    cfg[ctl.Q3BAR], cfg[ctl.BETA] = params.q3bar, params.beta
    cfg[ctl.E_STAR], cfg[ctl.Q2_MAX] = energy_target, swing["pump_q2_max"]
    cfg[ctl.RATE], cfg[ctl.BAND] = swing["pump_rate_scale"], swing["pump_energy_band"]
    cfg[ctl.SEED], cfg[ctl.F3_MAX] = swing["seed_energy"], swing["f3_max"]
    return cfg


def best_landing(params: PlanarManipulatorParams, amplitude: float, n: int = 200) -> float:
    """Farthest landing x of a rigid swing (``q2 = 0``, ``q3 = q3bar``) of ``amplitude`` [rad],
    over the release angle, with the swing moving towards +x."""
    L = params.a1 + params.q3bar
    th = np.linspace(0.0, amplitude, n, endpoint=False)
    w = np.sqrt(np.maximum(0.0, 2.0 * params.beta * (np.cos(th) - math.cos(amplitude))))
    x = params.x_base + L * np.sin(th)
    y = params.y_base - L * np.cos(th)
    vx, vy = L * w * np.cos(th), L * w * np.sin(th)
    t = (vy + np.sqrt(vy * vy + 2.0 * params.g * y)) / params.g
    return float(np.max(x + vx * t))


def energy_for_target(params: PlanarManipulatorParams, target_x: float, margin: float,
                      amplitude_max: float) -> tuple[float, float]:
    """Swing amplitude and pendulum energy whose best release lands ``2 margin`` past the target.

    Raises
    ------
    ParameterError
        ``task.target_x`` beyond reach of a swing of ``swing.amplitude_max``.
    """
    goal = target_x + 2.0 * margin
    reach = best_landing(params, amplitude_max)
    if reach < goal:
        raise ParameterError(
            "task.target_x",
            f"{target_x} m is beyond reach: a swing of amplitude_max = {amplitude_max} rad "
            f"throws at most to x = {reach:.3f} m, and the throw needs {goal:.3f} m "
            f"(target + 2 * throw.margin)")
    lo, hi = 1e-3, amplitude_max
    for _ in range(26):
        mid = 0.5 * (lo + hi)
        if best_landing(params, mid) < goal:
            lo = mid
        else:
            hi = mid
    return hi, params.beta * (1.0 - math.cos(hi))


def check_target(params: PlanarManipulatorParams, target: tuple[float, float],
                 q3_max: float) -> None:
    """Reject a target below the ground, inside the swing circle or beyond the tether length."""
    tx, ty = target
    if not (math.isfinite(tx) and math.isfinite(ty)):
        raise ParameterError("task.target_x", "target must be finite")
    if ty < 0.0:
        raise ParameterError("task.target_y", f"target below the ground: {ty} m, expected >= 0")
    L = params.a1 + params.q3bar
    d = math.hypot(tx - params.x_base, ty - params.y_base)
    if tx <= params.x_base or d <= L + 1e-9:
        raise ParameterError(
            "task.target_x",
            f"target ({tx}, {ty}) must lie on the +x side beyond the swing radius {L:.3f} m "
            f"from the base (distance {d:.3f} m)")
    # farthest tether length needed: from H at any link angle, at most d + a1
    if d - params.a1 > q3_max:
        raise ParameterError(
            "task.target_x",
            f"target beyond reach of the tether: needs at least {d - params.a1:.3f} m, "
            f"steering.q3_max = {q3_max} m")


@jit
def run_swing(x: np.ndarray, P: np.ndarray, cfg: np.ndarray, dt: float, substeps: int,
              t_max: float, tx: float, ty: float, margin: float, settle_q2: float,
              log_t: np.ndarray, log_x: np.ndarray, log_u: np.ndarray,
              log_phase: np.ndarray) -> tuple[int, float, int]:
    """Startup and maintenance until the throwing condition; ``x`` is advanced in place.

    Logs per control period: time, state, ``(tau1, f3, f3_requested, q2ref)`` and the phase.
    Returns ``(steps, time at which pumping ended, number of f3 saturations)``; ``steps`` is
    negative when ``t_max`` passed without a throw.
    """
    work = np.empty((5, 6))
    pumping = True
    t_pump_end = math.nan
    sat = 0
    h = dt / substeps
    n = 0
    nmax = min(log_t.shape[0], int(t_max / dt + 0.5) + 1)
    t = 0.0
    while n < nmax:
        t = n * dt
        if pumping and ctl.pendulum_energy(x, cfg[ctl.BETA]) >= cfg[ctl.E_STAR]:
            pumping = False
            t_pump_end = t
        if (not pumping) and ctl.throw_ready(x, P, tx, ty, margin, settle_q2):
            return n, t_pump_end, sat
        tau1, f3, f3_req, q2ref = ctl.swing_law(x, t, pumping, P, cfg)
        if f3 != f3_req:
            sat += 1
        log_t[n] = t
        for i in range(6):
            log_x[n, i] = x[i]
        log_u[n, 0], log_u[n, 1], log_u[n, 2], log_u[n, 3] = tau1, f3, f3_req, q2ref
        log_u[n, 4] = math.nan
        log_phase[n] = 0 if pumping else 1
        kern.rk4_advance(x, tau1, f3, False, P, h, substeps, work)
        n += 1
    return -n, t_pump_end, sat


@jit
def flight_run(x: np.ndarray, P: np.ndarray, ctrl: np.ndarray, work: np.ndarray,
               log_x: np.ndarray, log_u: np.ndarray, n: int, n_end: int,
               y_target: float) -> tuple[int, int]:
    """Flight periods ``n .. n_end - 1`` with one steering command: link hold, log, plant.

    ``ctrl = (braked, f3, q1_hold, kp1, kv1, h, substeps, x_t measured, y_t measured, prev x_e,
    prev y_e, f3 commanded)``. Per period it logs the state and ``(tau1, f3, f3 commanded, 0,
    braking gap)`` (``f3`` is the brake's constraint force when braked), then stops early at the
    first period whose start has the end-effector past ``y_target`` descending (code 1) or on the
    ground (code 2). Returns ``(index of the last logged period + 1, code)``; ``ctrl[9:11]`` keep
    the last end-effector position.
    """
    braked = ctrl[0] != 0.0
    h, sub = ctrl[5], int(ctrl[6])
    while n < n_end:
        f3 = ctrl[1]
        a = -ctrl[3] * (x[0] - ctrl[2]) - ctrl[4] * x[3]
        if braked:
            tau1 = kern.link_hold_torque_braked(x, a, P)
            f3 = kern.braked_dynamics(x, tau1, P)[2]
        else:
            tau1 = kern.link_hold_torque(x, a, f3, P)
        xe, ye, _, _ = kern.kinematics(x, P)
        hx, hy = kern.departure_point(x[0], P)
        for i in range(6):
            log_x[n, i] = x[i]
        log_u[n, 0] = tau1
        log_u[n, 1] = f3
        log_u[n, 2] = ctrl[11]
        log_u[n, 3] = 0.0
        log_u[n, 4] = math.hypot(xe - hx, ye - hy) - math.hypot(hx - ctrl[7], hy - ctrl[8])
        if ctrl[10] > y_target >= ye:
            return n + 1, 1
        if ye <= 0.0:
            return n + 1, 2
        ctrl[9], ctrl[10] = xe, ye
        kern.rk4_advance(x, tau1, f3, braked, P, h, sub, work)
        n += 1
    return n, 0


@dataclass
class CastResult:
    """Outcome and log of one cast.

    ``summary`` holds the numbers of the command's report; ``log`` the per-period arrays
    (``t, x, tau1, f3, f3_requested, q2ref, phase, brake, ee, H, braking_gap``).
    """

    summary: dict[str, Any]
    log: dict[str, np.ndarray] = field(repr=False)

    def save(self, path: str | Path) -> Path:
        """Write the log and the summary (as JSON text) to an ``.npz`` file."""
        import json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, summary=json.dumps(self.summary, default=str), **self.log)
        return path


def warm_up() -> float:
    """Load (or compile) every kernel of the cast once; returns the seconds it took.

    Kept out of the simulation's wall time so that the real-time factor measures the simulation.
    """
    t0 = _time.perf_counter()
    params = PlanarManipulatorParams()
    P = params.as_array()
    cfg = swing_config(params, dict(SCHEMA_SWING_DEFAULTS), 1.0)
    x = rest_state(params)
    z = np.zeros(1)
    run_swing(x, P, cfg, 1e-4, 1, 1e-4, 1.8, 0.0, 0.25, 0.03, z, np.zeros((1, 6)), np.zeros((1, 5)),
              np.zeros(1, dtype=np.int64))
    work = np.empty((5, 6))
    for braked in (0.0, 1.0):
        ctrl = np.array([braked, 0.0, 0.0, 1.0, 1.0, 1e-4, 1.0, 1.8, 0.0, 0.0, 0.0, 0.0])
        flight_run(x, P, ctrl, work, np.zeros((1, 6)), np.zeros((1, 5)), 0, 1, 0.0)
    kern.brake_impulse(x.copy(), P)
    ctl.BrakingTimeController(P, 1e-3).step(0.0, x, ctl.TargetMeasurement((1.8, 0.0), 0.0))
    return _time.perf_counter() - t0


def simulate_cast(values: dict[str, dict[str, Any]],
                  steering: SteeringLaw | None = None,
                  target_source: Any = None) -> CastResult:
    """Run startup -> throw -> steering for validated problem ``values`` (``planar_manipulator``).

    Parameters
    ----------
    values
        ``{section: {field: value}}`` of a :data:`~castopt.models.planar_manipulator.SCHEMA` file.
    steering
        The steering law; default :class:`~castopt.sim.planar_control.BrakingTimeController`.
    target_source
        Object with ``measure(time) -> TargetMeasurement`` and ``true_position(time)``; default a
        :class:`~castopt.sim.planar_control.StaticTarget` at ``task.target_x, task.target_y``.

    Raises
    ------
    ParameterError
        Bad parameters or an unreachable target.
    """
    jit_load = warm_up()
    cpu0 = _time.process_time()
    wall0 = _time.perf_counter()
    params = PlanarManipulatorParams.from_mapping(values["model"])
    swing, steer, task, sim = values["swing"], values["steering"], values["task"], values["sim"]
    target = (float(task["target_x"]), float(task["target_y"]))
    check_target(params, target, steer["q3_max"])
    margin = float(values["throw"]["margin"])
    amplitude, e_star = energy_for_target(params, target[0], margin, swing["amplitude_max"])
    P = params.as_array()
    cfg = swing_config(params, swing, e_star)
    dt, substeps, t_max = float(sim["dt"]), int(sim["substeps"]), float(sim["t_max"])
    nmax = int(round(t_max / dt)) + 1
    # rows [0, n) are written before they are read; no need to initialise them
    log_t = np.empty(nmax)
    log_x = np.empty((nmax, 6))
    log_u = np.empty((nmax, 5))
    log_phase = np.empty(nmax, dtype=np.int64)
    log_brake = np.zeros(nmax, dtype=np.int8)
    x = rest_state(params)
    n_swing, t_pump_end, sat_swing = run_swing(
        x, P, cfg, dt, substeps, t_max, target[0], target[1], margin, swing["settle_q2"],
        log_t, log_x, log_u, log_phase)
    summary: dict[str, Any] = {
        "target": list(target),
        "swing_amplitude_goal_rad": amplitude,
        "swing_energy_goal": e_star,
        "beta": params.beta,
        "f3_saturations_swing": int(sat_swing),
        "kernel_load_time": jit_load,
        "_cpu0": cpu0,
    }
    if n_swing < 0:
        summary.update(thrown=False, caught=False, miss=math.inf,
                       message=f"no throw within t_max = {t_max} s")
        return _finish(summary, wall0, -n_swing * dt, log_t, log_x, log_u, log_phase, log_brake,
                       -n_swing, P)
    t_throw = n_swing * dt
    xe, ye, vx, vy = kern.kinematics(x, P)
    hx, hy = kern.departure_point(x[0], P)
    summary.update(
        thrown=True, t_startup_end=t_pump_end, t_throw=t_throw,
        throw_state={"q": x[:3].tolist(), "qd": x[3:].tolist(), "ee": [xe, ye, vx, vy],
                     "H": [hx, hy]},
        landing_point_at_throw=landing_x_kernel(xe, ye, vx, vy, params.g, 0.0),
    )
    plan = solve_braking([xe, ye, vx, vy], (hx, hy), target, params.g)
    summary["braking_plan_at_throw"] = {"reachable": plan.reachable, "t_b": plan.t_b,
                                        "message": plan.message}
    steering = steering or ctl.BrakingTimeController(P, dt)
    source = target_source or ctl.StaticTarget(target, task["vision_period"])
    hold = ctl.LinkHold(P, x[0], steer["kp1"], steer["kv1"])
    u_max = float(steer["u_max"])
    work = np.empty((5, 6))
    h = dt / substeps
    braked = False
    n = n_swing
    sat_steer = 0
    min_brake_force = math.inf
    brake_impulse = math.nan
    t_brake = math.nan
    crossing: dict[str, Any] | None = None
    min_dist = math.inf
    ctrl = np.array([0.0, 0.0, hold.q1_hold, hold.kp1, hold.kv1, h, substeps, 0.0, 0.0,
                     math.nan, math.nan, 0.0])
    next_frame = getattr(source, "next_frame", None)
    n_flight = n
    n_brake = nmax
    calls = 0
    code = 0
    while n < nmax:
        t = n * dt
        meas = source.measure(t)
        cmd = steering.step(t, x, meas)
        calls += 1
        if cmd.brake and not braked:
            if x[5] < 0.0:
                summary["brake_warning"] = "brake engaged while reeling in (q3d < 0)"
            brake_impulse = float(kern.brake_impulse(x, P))
            braked = True
            t_brake = t
            n_brake = n
            ctrl[0] = 1.0
        # periods this command covers: until the law's hold_until or the next frame
        n_end = n + 1
        if next_frame is not None and cmd.hold_until > t + dt:
            j_frame = math.ceil(next_frame(t) / dt - 1e-9)
            j_hold = (math.floor((cmd.hold_until - 0.5 * dt) / dt) + 1
                      if math.isfinite(cmd.hold_until) else nmax)
            n_end = max(n + 1, min(j_frame, j_hold, nmax))
        f3_cmd = float(cmd.tension)
        if not braked and not 0.0 <= f3_cmd <= u_max:
            sat_steer += n_end - n
        ctrl[1] = 0.0 if braked else min(u_max, max(0.0, f3_cmd))
        ctrl[11] = f3_cmd
        ctrl[7], ctrl[8] = meas.position
        n, code = flight_run(x, P, ctrl, work, log_x, log_u, n, n_end,
                             source.true_position(t)[1])
        if code:
            break
    log_t[n_flight:n] = np.arange(n_flight, n) * dt
    log_phase[n_flight:n] = ctl.PHASE_FLIGHT
    log_phase[n_brake:n] = ctl.PHASE_BRAKED
    log_brake[n_brake:n] = 1
    if n_brake < n:
        min_brake_force = float(np.min(log_u[n_brake:n, 1]))
    ee = end_effector_positions(log_x[n_flight:n], P)
    true = np.array([source.true_position(i * dt) for i in range(n_flight, n)])
    if len(ee):
        min_dist = float(np.min(np.hypot(*(ee - true).T)))
    if code == 1:
        (px, py), (xe, ye) = ee[-2], ee[-1]
        ptx, pty = true[-1]
        s = (py - pty) / (py - ye)
        cx = px + s * (xe - px)
        crossing = {"t": (n - 2 + s) * dt, "point": [cx, pty], "miss": abs(cx - ptx),
                    "braked": braked}
    elif code == 2:
        crossing = {"t": (n - 1) * dt, "point": ee[-1].tolist(),
                    "miss": float(np.hypot(*(ee[-1] - true[-1]))), "braked": braked}
    summary["steering_calls"] = calls
    catch = float(steer["catch_radius"])
    miss = crossing["miss"] if crossing else math.inf
    f3_all = log_u[:n, 1]
    summary.update(
        t_brake=t_brake,
        brake_tension_impulse=brake_impulse,
        steering_status=getattr(steering, "status", ""),
        target_height_crossing=crossing,
        miss=miss,
        min_distance=min_dist,
        caught=bool(miss <= catch),
        catch_radius=catch,
        f3_saturations_steering=sat_steer,
        min_brake_force=min_brake_force,
        tether_taut=bool(min_brake_force >= 0.0) if braked else True,
        min_tether_force=float(np.nanmin(f3_all)),
        max_abs_tau1=float(np.nanmax(np.abs(log_u[:n, 0]))),
    )
    summary["t_end"] = crossing["t"] if crossing else n * dt
    return _finish(summary, wall0, summary["t_end"], log_t, log_x, log_u, log_phase, log_brake,
                   n, P)


def end_effector_states(xs: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 6-7 over rows of states: ``(x_e, y_e, xd_e, yd_e)`` and the departure points ``H``."""
    q1, q12, q3 = xs[:, 0], xs[:, 0] + xs[:, 1], xs[:, 2]
    w1, w12, w3 = xs[:, 3], xs[:, 3] + xs[:, 4], xs[:, 5]
    a1 = P[kern.A1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    H = np.column_stack([P[kern.XB] + a1 * s1, P[kern.YB] - a1 * c1])
    ee = np.column_stack([H[:, 0] + q3 * s12, H[:, 1] - q3 * c12,
                          a1 * c1 * w1 + q3 * c12 * w12 + s12 * w3,
                          a1 * s1 * w1 + q3 * s12 * w12 - c12 * w3])
    return ee, H


def end_effector_positions(xs: np.ndarray, P: np.ndarray) -> np.ndarray:
    """End-effector positions (Eq. 6) over rows of states."""
    return end_effector_states(xs, P)[0][:, :2]


def _finish(summary: dict[str, Any], wall0: float, t_sim: float, log_t: np.ndarray,
            log_x: np.ndarray, log_u: np.ndarray, log_phase: np.ndarray, log_brake: np.ndarray,
            n: int, P: np.ndarray) -> CastResult:
    wall = _time.perf_counter() - wall0
    cpu = _time.process_time() - summary.pop("_cpu0")
    summary["simulated_time"] = t_sim
    summary["wall_time"] = wall
    summary["real_time_factor"] = t_sim / wall if wall > 0 else math.inf
    # CPU time of this process: the same figure on a machine shared with other work
    summary["cpu_time"] = cpu
    summary["real_time_factor_cpu"] = t_sim / cpu if cpu > 0 else math.inf
    xs = log_x[:n]
    ee, H = end_effector_states(xs, P)
    log = {"t": log_t[:n], "x": xs, "tau1": log_u[:n, 0], "f3": log_u[:n, 1],
           "f3_requested": log_u[:n, 2], "q2ref": log_u[:n, 3], "phase": log_phase[:n],
           "brake": log_brake[:n], "braking_gap": log_u[:n, 4], "ee": ee, "H": H, "P": P}
    return CastResult(summary, log)


#: How far (m) and how long after the throw (s) the target of cast B moves towards the base.
MOVE_CLOSER = 0.2
MOVE_DELAY = 0.1


def impulse_casts(overrides: dict[str, str] | None = None,
                  quick: bool = False) -> list[CastResult]:
    """The casts of Figs. 15-16: A, static target; B (unless ``quick``), the same throw with the
    target moved ``MOVE_CLOSER`` towards the base ``MOVE_DELAY`` after the throw."""
    from castopt.problems import load_problem_file

    pf = load_problem_file("planar_manipulator", overrides or {})
    a = simulate_cast(pf.values)
    if quick or not a.summary.get("thrown"):
        return [a]
    task = pf.values["task"]
    p0 = (task["target_x"], task["target_y"])
    source = ctl.SteppedTarget(p0, (p0[0] - MOVE_CLOSER, p0[1]),
                               a.summary["t_throw"] + MOVE_DELAY, task["vision_period"])
    b = simulate_cast(pf.values, target_source=source)
    b.summary["target_moved_to"] = list(source.moved_to)
    b.summary["target_moved_at"] = source.t_move
    return [a, b]
