"""``castopt simulate SYSTEM …``: run one closed-loop simulation and report its outcome.

``castopt simulate planar --target X [--controller predictive] [--target-motion static]
[--direction towards|away] [--out DIR]`` runs startup -> throw -> steering of the planar
manipulator on the one closed loop (:class:`castopt.sim.closed_loop.ClosedLoop`;
``problems/planar_manipulator.toml``, ``--set`` overrides any of its parameters) and prints the
miss distance, whether the target was caught, the throw plan and the reachable interval at the
throw, the phase times, the wall time and the real-time factor. With ``--out`` it writes the log
(``closed_loop.npz``) and the figures ``fig15.png``/``fig16.png`` (impulse) or
``fig17.png``/``fig18.png`` (continuous controllers).

``castopt simulate davide --target X Y Z ...``: the DAVIDE 3D closed loop
(:mod:`castopt.commands.simulate_davide`).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from castopt.params import parse_overrides

#: Largest target speed of ``--target-motion constant_velocity`` [m/s] (the paper's 0.5 m/s).
MAX_TARGET_SPEED = 0.5
CONTROLLERS = ("impulse", "variational", "predictive", "resolve")
MOTIONS = ("static", "constant_velocity", "random_walk", "step")
DIRECTIONS = ("towards", "away")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``simulate`` and its systems."""
    from castopt.cli import group_parser

    parser = sub.add_parser("simulate", help="run one closed-loop simulation",
                            parents=[group_parser()])
    systems = parser.add_subparsers(dest="system", metavar="SYSTEM")
    systems.required = True
    planar = systems.add_parser(
        "planar", parents=[common],
        help="planar casting manipulator: startup swing, throw, steering to a target")
    planar.add_argument("--target", type=float, default=None, metavar="X",
                        help="target x [m] (default: task.target_x of the problem file)")
    planar.add_argument("--target-y", type=float, default=None, metavar="Y",
                        help="target height [m] (default: task.target_y, the ground)")
    planar.add_argument("--controller", choices=CONTROLLERS, default="impulse",
                        help="steering law during the flight (default: impulse = braking time; "
                        "predictive = receding-horizon tension towards the predicted target)")
    planar.add_argument("--target-motion", choices=MOTIONS, default="static",
                        help="how the target moves after the throw (default: static)")
    planar.add_argument("--direction", choices=DIRECTIONS, default=None,
                        help="constant_velocity: towards or away from the base (default "
                        "towards)")
    planar.add_argument("--problem", default="planar_manipulator",
                        help="problem file (name under problems/ or path)")
    planar.add_argument("--out", default=None, help="write closed_loop.npz and the figures "
                        "here (fig15/16 for impulse, fig17/18 otherwise)")
    planar.add_argument("--speed", type=float, default=None,
                        help="target speed [m/s] of constant_velocity (<= 0.5; default 0.5)")
    planar.add_argument("--noise", type=float, default=0.004,
                        help="camera noise sigma [m] (not with --vision)")
    planar.add_argument("--delay", type=float, default=0.02, help="camera delay [s] (<= 1)")
    planar.add_argument("--vision", action="store_true",
                        help="measure the target with the vision tracker on rendered frames")
    planar.add_argument("--catch-radius", type=float, default=None,
                        help="catch radius [m] (default steering.catch_radius)")
    planar.set_defaults(func=run_planar, text=text_planar)
    from castopt.commands import simulate_davide

    simulate_davide.register(systems, common)


def _check_options(args: argparse.Namespace) -> None:
    """Ranges, and options that do not apply to the chosen motion/measurement refused."""
    from castopt.commands._util import check_range
    from castopt.errors import ParameterError

    check_range("--target", args.target, unit="m")
    check_range("--target-y", args.target_y, unit="m")
    check_range("--speed", args.speed, 0.0, MAX_TARGET_SPEED, unit="m/s")
    check_range("--noise", args.noise, 0.0, 0.5, unit="m")
    check_range("--delay", args.delay, 0.0, 1.0, unit="s")
    check_range("--catch-radius", args.catch_radius, 0.0, 1.0, lower_open=True, unit="m")
    if args.target_motion != "constant_velocity":
        for opt, val in (("--speed", args.speed), ("--direction", args.direction)):
            if val is not None:
                raise ParameterError(opt, f"applies to --target-motion constant_velocity only "
                                     f"(got --target-motion {args.target_motion})")
    if args.vision and args.noise != 0.004:
        raise ParameterError("--noise", "does not apply with --vision (the tracker measures "
                             "the rendered frames)")


def run_planar(args: argparse.Namespace) -> dict[str, Any]:
    """Simulate one planar cast and return its summary."""
    from castopt.commands._progress import bar
    from castopt.commands._util import load_problem, output_dir
    from castopt.models.planar_manipulator import PlanarManipulatorParams
    from castopt.online.controllers import make_controller
    from castopt.sim.closed_loop import ClosedLoop
    from castopt.sim.target import DIRECTIONS as DIRS
    from castopt.sim.target import Camera, TargetMotion

    _check_options(args)
    overrides = parse_overrides(args.set)
    if args.target is not None:
        overrides["task.target_x"] = str(args.target)
    if args.target_y is not None:
        overrides["task.target_y"] = str(args.target_y)
    if args.catch_radius is not None:
        overrides["steering.catch_radius"] = repr(float(args.catch_radius))
    pf = load_problem(args.problem, overrides, "planar_manipulator")
    if args.out is not None:
        output_dir(args.out)
    v = pf.values
    P = PlanarManipulatorParams.from_mapping(v["model"]).as_array()
    task = v["task"]
    speed = MAX_TARGET_SPEED if args.speed is None else float(args.speed)
    direction = DIRS[args.direction or "towards"]
    motion = TargetMotion((task["target_x"], task["target_y"]), args.target_motion,
                          speed=speed, direction=direction)
    cam = Camera(motion, task["vision_period"], args.delay, args.noise, vision=args.vision)
    with bar(args, f"simulate planar ({args.controller})"):
        table = None
        if args.controller in ("variational", "predictive"):
            from castopt.sim.tables import default_table

            table = default_table(v)
        ctrl = make_controller(args.controller, P, float(v["sim"]["dt"]), v, table=table)
        res = ClosedLoop(v, ctrl, motion, cam).run()
    summary = dict(res.summary)
    summary["problem_digest"] = pf.digest()
    summary["decisions_list"] = [
        {"t": d.time, "target": list(d.target), "tension": d.tension, "status": d.status_text,
         # the predictive controller's estimate: target velocity [m/s] and the standard
         # deviation of the predicted aim [m]
         **({"velocity_estimate": d.extra[4], "aim_sigma": d.extra[5]}
            if args.controller == "predictive" and len(d.extra) >= 6 else {})}
        for d in res.decisions]
    if args.out:
        out = Path(args.out)
        words = getattr(args, "invocation", sys.argv[1:])
        summary["command"] = " ".join(shlex.quote(a) for a in ["castopt", *words])
        res.summary = summary
        written = {"log": str(res.save(out / "closed_loop.npz"))}
        from castopt.figures.save import save_figure

        if args.controller == "impulse":
            from castopt.figures import fig15, fig16

            figs = (("fig15", fig15.draw([res], ["A"])), ("fig16", fig16.draw([res], ["A"])))
        else:
            from castopt.figures import fig17, fig18

            figs = (("fig17", fig17.draw({args.controller: res})),
                    ("fig18", fig18.draw(res, f"({args.controller})")))
        for name, fig in figs:
            written[name] = str(save_figure(fig, out / f"{name}.png", name=name,
                                            overrides=overrides, command=summary["command"]))
        summary["written"] = written
    keys = ("miss", "caught", "controller", "motion", "target_speed", "target_direction",
            "t_throw", "t_end", "flight_time", "tension_total_variation", "slack_events",
            "decisions", "real_time_factor")
    head = {k: summary[k] for k in keys if k in summary}
    return {**head, **{k: val for k, val in summary.items() if k not in head}}


#: How a simulated cast ended (``end`` of the summary).
ENDS = {"target_height": "the mass came down to the target's height",
        "ground": "the mass reached the ground",
        "running": "the flight was still running at its time limit"}


def text_planar(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable outcome of a cast: caught or not, the miss, the throw and the flight;
    ``verbose`` adds the throw plan, the tether and the controller's timing."""
    from castopt.commands._text import Table, scaled, written

    out: dict[str, Any] = {"caught": r["caught"], "miss [mm]": scaled(r["miss"], 1e3)}
    if not r.get("thrown", True):
        out["thrown"] = False
        out["message"] = r.get("message", "")
        return out
    out["catch radius [mm]"] = scaled(r["catch_radius"], 1e3)
    out["controller"] = f"{r['controller']} ({r['controller_status']})"
    out["target motion"] = r["motion"]
    out["target start [m]"] = r["target_start"]
    if r["motion"] == "constant_velocity":
        out["target speed [m/s]"] = r["target_speed"]
        out["target direction"] = r["target_direction"]
    out["throw at [s]"] = r["t_throw"]
    out["flight time [s]"] = r["flight_time"]
    out["end"] = ENDS.get(r["end"], r["end"])
    out["decisions"] = r["decisions"]
    out["real-time factor (simulated / wall time) [-]"] = r["real_time_factor"]
    if verbose:
        throw = r["throw"]
        state = throw["state"]
        out["crossing point [m]"] = r["crossing_point"]
        out["target at the end [m]"] = r["target_at_end"]
        out["closest approach [mm]"] = scaled(r["min_distance"], 1e3)
        out["startup (swing) ended at [s]"] = r["t_startup_end"]
        out["end at [s]"] = r["t_end"]
        out["braked"] = r["braked"]
        out["brake at [s]"] = r["t_brake"]
        out["tether ran out at [s]"] = r["t_tether_out"]
        out["throw"] = {
            "aim x [m]": throw["aim_x"],
            "joints q1, q2 [rad], q3 [m]": state["q"],
            "joint rates [rad/s, rad/s, m/s]": state["qd"],
            "end-effector position [m]": state["ee"][:2],
            "end-effector velocity [m/s]": state["ee"][2:],
            "tether departure point H [m]": state["H"],
            "free-flight landing x [m]": throw["landing_point_free_flight"],
            "free-flight time [s]": throw["free_flight_time"],
            "reachable landing x [m]": throw["reachable_interval"],
            "braking plan": (f"{throw['braking_plan']['message']}"
                             if throw["braking_plan"]["reachable"] else
                             f"not reachable: {throw['braking_plan']['message']}"),
            "closest landing to a target moving towards / static / away [mm]": [
                scaled(throw["best_catch_of_extreme_targets"][k], 1e3)
                for k in ("towards", "static", "away")]}
        out["tether"] = {
            "taut while braked": r["tether_taut"],
            "smallest force while braked [N]": r["min_brake_force"],
            "smallest force [N]": r["min_tether_force"],
            "largest commanded tension [N]": r["max_tension"],
            "tension total variation [N]": r["tension_total_variation"],
            "slack events": r["slack_events"],
            "periods with the tension clipped": r["tension_clipped_periods"],
            "saturations during the swing": r["f3_saturations_swing"]}
        out["largest |tau1| [N m]"] = r["max_abs_tau1"]
        compute = r["decision_compute_s"]
        out["controller"] = {
            "name (status)": out["controller"], "table": r["controller_table"],
            "calls": r["controller_calls"], "time [s]": r["controller_time"],
            "per decision, median [us]": scaled(compute["median"], 1e6),
            "per decision, p99 [us]": scaled(compute["p99"], 1e6),
            "non-finite holds": r["nan_holds"]}
        out["simulated time [s]"] = r["simulated_time"]
        out["wall time [s]"] = r["wall_time"]
        out["CPU time [s]"] = r["cpu_time"]
        out["throw analysis time [s]"] = r["throw_analysis_time"]
        out["real-time factor (simulated / CPU time) [-]"] = r["real_time_factor_cpu"]
        decisions = r.get("decisions_list") or []
        if decisions:
            out["decision log"] = Table(
                ("t [s]", "measured target [m]", "tension [N]", "status"),
                [(d["t"], d["target"], d["tension"], d["status"]) for d in decisions])
        out["problem digest"] = r["problem_digest"]
    written(r, out)
    return out
