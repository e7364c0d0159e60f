"""The experiment of Sec. IV-C, reproduced in simulation for each controller.

The paper: the target is detected 1.81 m from the base, the end-effector is thrown (t0 = 8.461 s)
while the target moves towards the base at 0.5 m/s; new measurements arrive at 8.710, 8.967 and
9.255 s (about every 0.25 s) during a flight that ends at 9.6105 s (about 1.15 s). Here: the same
target start and speed (the motion starts at the throw), a camera whose measurements reach the
controller every ``period`` (0.25 s by default; 62.5 ms is the camera's own rate) with
``delay`` and 4 mm noise, and each of the three controllers on the same throw.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from castopt.sim.closed_loop import Camera, ClosedLoop, ClosedLoopResult, TargetMotion, startup

CONTROLLERS = ("impulse", "variational", "resolve")


def sec4c_experiment(overrides: dict[str, str] | None = None,
                     controllers: tuple[str, ...] = CONTROLLERS, start_x: float = 1.81,
                     speed: float = 0.5, period: float = 0.25, delay: float = 0.02,
                     sigma: float = 0.004, seed: int = 0) -> dict[str, ClosedLoopResult]:
    """Run the Sec. IV-C experiment once per controller (the same throw and noise stream).

    Returns ``{controller: ClosedLoopResult}``; each summary has what the controller did
    (``decisions``: time, target used, tension or braking time, status).
    """
    from castopt.models.planar_manipulator import PlanarManipulatorParams
    from castopt.online.controllers import make_controller
    from castopt.problems import load_problem_file

    pf = load_problem_file("planar_manipulator", overrides or {})
    v = pf.values
    P = PlanarManipulatorParams.from_mapping(v["model"]).as_array()
    target = (float(start_x), float(v["task"]["target_y"]))
    st = startup(v, target, P)
    out: dict[str, ClosedLoopResult] = {}
    for name in controllers:
        motion = TargetMotion(target, "constant_velocity", speed=speed)
        cam = Camera(motion, period=period, delay=delay, sigma=sigma, seed=seed)
        ctrl = make_controller(name, P, float(v["sim"]["dt"]), v)
        res = ClosedLoop(v, ctrl, motion, cam).run(st)
        res.summary["decisions_list"] = [
            {"t": round(d.time, 4), "target_x": round(d.target[0], 4),
             "tension_N": None if not np.isfinite(d.tension) else round(d.tension, 4),
             "status": d.status, **({"brake_at": round(d.extra[0], 4)} if name == "impulse"
                                    and d.extra else {})} for d in res.decisions]
        out[name] = res
    return out


def summary_table(results: dict[str, ClosedLoopResult]) -> list[dict[str, Any]]:
    """One row per controller: miss, caught, flight time, braking/tension, slack events."""
    rows = []
    for name, r in results.items():
        s = r.summary
        rows.append({"controller": name, "miss_m": round(s["miss"], 4), "caught": s["caught"],
                     "flight_s": round(s["flight_time"], 4), "braked": s["braked"],
                     "tension_tv_N": round(s["tension_total_variation"], 3),
                     "max_tension_N": round(s["max_tension"], 3),
                     "slack_events": s["slack_events"], "decisions": s["decisions"]})
    return rows
