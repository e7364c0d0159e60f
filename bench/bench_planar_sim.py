"""Planar manipulator simulation speed: real-time factor of a full cast, against the loops a user
would write without castopt's kernels.

- castopt: :class:`castopt.sim.closed_loop.ClosedLoop` with the impulse controller (compiled
  swing loop, Python steering loop calling compiled kernels), Table II parameters, target at
  1.8 m; kernels loaded before timing; one sample per full cast (startup -> throw -> braking
  -> target height).
- baseline "CasADi RK4": the same swing law written in Python on the model's CasADi Functions
  (``linearising_law``), the plant advanced by a CasADi Function of one control period (RK4, the
  same two substeps) called from Python every 0.5 ms.
- baseline "solve_ivp": the same law, the plant advanced by ``scipy.integrate.solve_ivp`` (RK45,
  rtol 1e-9, atol 1e-12) over each control period with the CasADi ``forward_dynamics`` as the
  right-hand side.

The baselines are timed over the first ``T_BASE`` seconds of the startup (they are too slow for a
whole cast); the castopt swing over the same span is timed too, and the three end states are
compared (they run the same law on the same model, so they must agree).
"""

from __future__ import annotations

import math
import os
import time

import casadi as ca
import numpy as np
from _common import distribution, write_results
from scipy.integrate import solve_ivp

from castopt.models import planar_swing as pc
from castopt.models.planar_manipulator import PlanarManipulatorParams, functions, rest_state
from castopt.models.planar_swing import SwingConfig as Cfg
from castopt.online.controllers import ImpulseController
from castopt.problems import load_problem_file
from castopt.sim.closed_loop import ClosedLoop, warm_up
from castopt.sim.target import Camera, TargetMotion

T_BASE = 0.5  # s of simulated startup for the baselines


def python_swing_law(f: dict, P: np.ndarray, cfg: np.ndarray, x: np.ndarray, t: float,
                     pumping: bool) -> tuple[float, float]:
    """The swing law of :func:`castopt.models.planar_swing.swing_law`, in Python on CasADi."""
    w = x[3] + x[4]
    q2ref = 0.0
    if pumping:
        E = 0.5 * w * w + cfg[Cfg.BETA] * (1 - math.cos(x[0] + x[1]))
        sat = min(1.0, max(0.0, (cfg[Cfg.E_STAR] - E) / (cfg[Cfg.BAND] * cfg[Cfg.E_STAR])))
        s = (math.sin(math.sqrt(cfg[Cfg.BETA]) * t) if E < cfg[Cfg.SEED] * cfg[Cfg.E_STAR]
             else math.tanh(w / cfg[Cfg.RATE]))
        q2ref = -cfg[Cfg.Q2_MAX] * sat * s
    u2 = cfg[Cfg.KP2] * (q2ref - x[1]) - cfg[Cfg.KV2] * x[4]
    u3 = cfg[Cfg.KP3] * (cfg[Cfg.Q3BAR] - x[2]) - cfg[Cfg.KV3] * x[5]
    tau1, f3 = np.array(f["linearising_law"](x[:3], x[3:], [u2, u3], P)).ravel()
    return float(tau1), min(cfg[Cfg.F3_MAX], max(0.0, float(f3)))


def casadi_period(dt: float, substeps: int) -> ca.Function:
    """One control period of RK4 on the CasADi model, inputs held: ``F(x, tau1, f3, p)``."""
    f = functions()["forward_dynamics"]
    x = ca.SX.sym("x", 6)
    tau1, f3 = ca.SX.sym("tau1"), ca.SX.sym("f3")
    p = ca.SX.sym("p", 9)

    def rhs(z: ca.SX) -> ca.SX:
        return ca.vertcat(z[3:], f(z[:3], z[3:], ca.vertcat(tau1, 0, -f3), p))

    h = dt / substeps
    z = x
    for _ in range(substeps):
        k1 = rhs(z)
        k2 = rhs(z + h / 2 * k1)
        k3 = rhs(z + h / 2 * k2)
        k4 = rhs(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("period", [x, tau1, f3, p], [z])


def run_baseline(kind: str, P: np.ndarray, cfg: np.ndarray, dt: float, substeps: int,
                 steps: int) -> tuple[np.ndarray, float]:
    """Startup from rest for ``steps`` periods; returns (end state, wall seconds)."""
    f = functions()
    F = casadi_period(dt, substeps)
    fd = f["forward_dynamics"]
    x = rest_state(PlanarManipulatorParams())
    t0 = time.perf_counter()
    pumping = True
    for k in range(steps):
        t = k * dt
        E = 0.5 * (x[3] + x[4]) ** 2 + cfg[Cfg.BETA] * (1 - math.cos(x[0] + x[1]))
        if pumping and E >= cfg[Cfg.E_STAR]:
            pumping = False
        tau1, f3 = python_swing_law(f, P, cfg, x, t, pumping)
        if kind == "casadi":
            x = np.array(F(x, tau1, f3, P)).ravel()
        else:
            def rhs(_t: float, z: np.ndarray, tau1: float = tau1, f3: float = f3) -> np.ndarray:
                return np.concatenate([z[3:], np.array(fd(z[:3], z[3:], [tau1, 0.0, -f3],
                                                          P)).ravel()])

            x = solve_ivp(rhs, (0.0, dt), x, method="RK45", rtol=1e-9, atol=1e-12).y[:, -1]
    return x, time.perf_counter() - t0


def main(quick: bool = False) -> None:
    """Time the casts and the baselines; write bench/results/planar_sim.{md,json}."""
    values = load_problem_file("planar_manipulator").values
    params = PlanarManipulatorParams.from_mapping(values["model"])
    P = params.as_array()
    dt, substeps = values["sim"]["dt"], values["sim"]["substeps"]
    _, e_star = pc.energy_for_target(params, values["task"]["target_x"],
                                     values["throw"]["margin"], values["swing"]["amplitude_max"])
    cfg = pc.swing_config(params, values["swing"], e_star)
    t_load = time.perf_counter()
    warm_up()
    load = time.perf_counter() - t_load

    repeat = 5 if quick else 30
    rtf, rtf_cpu, wall, sim_t, misses = [], [], [], [], []
    load_avg = os.getloadavg()
    for _ in range(repeat):
        task = values["task"]
        motion = TargetMotion((task["target_x"], task["target_y"]))
        law = ImpulseController(P, dt, values["steering"]["u_max"])
        cam = Camera(motion, task["vision_period"], delay=0.0, sigma=0.0)
        r = ClosedLoop(values, law, motion, cam).run()
        rtf.append(r.summary["real_time_factor"])
        rtf_cpu.append(r.summary["real_time_factor_cpu"])
        wall.append(r.summary["wall_time"])
        sim_t.append(r.summary["simulated_time"])
        misses.append(r.summary["miss"])
    cast = distribution(rtf)
    cast_cpu = distribution(rtf_cpu)

    steps = int(round(T_BASE / dt))
    n = steps
    logs = [np.full(n, np.nan), np.full((n, 6), np.nan), np.full((n, pc.LOG_SIZE), np.nan),
            np.zeros(n, dtype=np.int64)]
    swing_walls = []
    for _ in range(repeat):
        x_fast = rest_state(params)
        t0 = time.perf_counter()
        pc.run_swing(x_fast, P, cfg, dt, substeps, steps * dt, 1.8, 0.0, 0.2, 0.03, *logs)
        swing_walls.append(time.perf_counter() - t0)
    swing_rtf = distribution([T_BASE / w for w in swing_walls])
    base_rows = {}
    for kind in ("casadi", "solve_ivp"):
        reps = 1 if (quick or kind == "solve_ivp") else 3
        samples, x_end = [], None
        for _ in range(reps):
            x_end, w = run_baseline(kind, P, cfg, dt, substeps, steps)
            samples.append(T_BASE / w)
        base_rows[kind] = (distribution(samples), float(np.max(np.abs(x_end - x_fast))))

    rows = [
        ["castopt full cast (startup, throw, brake)", f"{np.median(sim_t):.3f}", cast["median"],
         cast["p10"], cast["p90"], 1.0, "-"],
        ["castopt full cast, CPU time of the process", f"{np.median(sim_t):.3f}",
         cast_cpu["median"], cast_cpu["p10"], cast_cpu["p90"], 1.0, "-"],
        [f"castopt swing loop, first {T_BASE} s", T_BASE, swing_rtf["median"], swing_rtf["p10"],
         swing_rtf["p90"], 1.0, 0.0],
    ]
    for kind, label in (("casadi", "CasADi RK4 Function per period + Python law"),
                        ("solve_ivp", "solve_ivp RK45 per period on CasADi RHS + Python law")):
        d, dev = base_rows[kind]
        rows.append([f"baseline: {label}, first {T_BASE} s", T_BASE, d["median"], d["p10"],
                     d["p90"], swing_rtf["median"] / d["median"], dev])
    figures = {
        "cast_real_time_factor": {**cast, "unit": "simulated s per wall s"},
        "cast_real_time_factor_cpu": {**cast_cpu, "unit": "simulated s per CPU s"},
        "cast_wall_time": {**distribution(wall), "unit": "s"},
        "load_average_1_5_15_min": {"value": list(load_avg), "unit": "runnable processes"},
        "cast_simulated_time": {"value": float(np.median(sim_t)), "unit": "s"},
        "cast_miss": {"value": float(np.median(misses)), "unit": "m"},
        "kernel_load_time": {"value": load, "unit": "s"},
        "swing_real_time_factor": {**swing_rtf, "unit": "simulated s per wall s"},
        **{f"baseline_{k}_real_time_factor": {**d, "unit": "simulated s per wall s"}
           for k, (d, _) in base_rows.items()},
        **{f"speedup_vs_{k}": {"value": swing_rtf["median"] / d["median"], "unit": "x"}
           for k, (d, _) in base_rows.items()},
        **{f"end_state_deviation_{k}": {"value": dev, "unit": "max abs over (q, qd)"}
           for k, (_, dev) in base_rows.items()},
    }
    notes = f"""
Real-time factor = simulated time / wall time (median, p10, p90 over {repeat} casts; the
baselines over the first {T_BASE} s of the startup, {'1' if quick else '3'} run(s) for CasADi and
1 for solve_ivp). Control period {dt * 1e3:.1f} ms, RK4 with {substeps} substeps (castopt and
the CasADi baseline); solve_ivp RK45 rtol 1e-9. Speed-up = castopt swing loop / baseline over the
same span. End-state deviation: max |x_castopt - x_baseline| after {T_BASE} s (same law, same
model). Kernel loading (numba cache) of {load:.2f} s is excluded from every timing. The machine
is shared ({os.cpu_count()} cores, load average {load_avg[0]:.1f} / {load_avg[1]:.1f} /
{load_avg[2]:.1f} when the casts started): the wall-clock factor falls with the load, the
CPU-time factor (simulated time / CPU seconds of this process) does not.
"""
    write_results("planar_sim", "Planar manipulator simulation: real-time factor",
                  ["run", "simulated s", "RTF median", "RTF p10", "RTF p90", "speed-up",
                   "end-state dev"], rows, figures, notes)
    print(f"cast RTF median {cast['median']:.0f}x (p10 {cast['p10']:.0f}x), CPU-time RTF "
          f"{cast_cpu['median']:.0f}x, load {load_avg[0]:.1f}; "
          + ", ".join(f"{k}: {swing_rtf['median'] / d['median']:.0f}x slower"
                      for k, (d, _) in base_rows.items()))


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__, quick=False)
