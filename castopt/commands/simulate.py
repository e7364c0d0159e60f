"""``castopt simulate SYSTEM …``: run one closed-loop simulation and report its outcome.

``castopt simulate planar --target X [--controller impulse] [--target-motion static] [--out DIR]``
runs startup -> throw -> steering of the planar manipulator (``problems/planar_manipulator.toml``,
``--set`` overrides any of its parameters) and prints the miss distance, whether the target was
caught, the smallest tether force, the phase times, the wall time and the real-time factor. With
``--out`` it writes the log (``cast.npz``) and the figures ``fig15.png``/``fig16.png``.
Steering laws and target motions are looked up in
:data:`castopt.sim.planar_control.STEERING_LAWS` and
:data:`castopt.sim.planar_control.TARGET_MOTIONS`.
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


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``simulate`` and its systems."""
    from castopt.cli import group_parser
    from castopt.sim.planar_control import STEERING_LAWS, TARGET_MOTIONS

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
    planar.add_argument("--controller", choices=sorted(STEERING_LAWS), default="impulse",
                        help="steering law during the flight (default: impulse = braking time)")
    planar.add_argument("--target-motion", choices=sorted(TARGET_MOTIONS), default="static",
                        help="how the target moves (default: static)")
    planar.add_argument("--problem", default="planar_manipulator",
                        help="problem file (name under problems/ or path)")
    planar.add_argument("--out", default=None, help="write cast.npz, fig15.png, fig16.png here "
                        "(closed loop: closed_loop.npz, fig17.png, fig18.png)")
    planar.add_argument("--speed", type=float, default=0.5,
                        help="target speed [m/s] of constant_velocity (<= 0.5)")
    planar.add_argument("--noise", type=float, default=0.004, help="camera noise sigma [m]")
    planar.add_argument("--delay", type=float, default=0.02, help="camera delay [s]")
    planar.add_argument("--vision", action="store_true",
                        help="measure the target with the vision tracker on rendered frames")
    planar.add_argument("--catch-radius", type=float, default=None,
                        help="catch radius [m] (default steering.catch_radius)")
    planar.set_defaults(func=run_planar)


def run_planar(args: argparse.Namespace) -> dict[str, Any]:
    """Simulate one planar cast and return its summary."""
    from castopt.commands._util import check_range, load_problem, output_dir
    from castopt.sim.planar_cast import simulate_cast
    from castopt.sim.planar_control import STEERING_LAWS, TARGET_MOTIONS

    check_range("--target", args.target, unit="m")
    check_range("--target-y", args.target_y, unit="m")
    check_range("--speed", args.speed, 0.0, MAX_TARGET_SPEED, unit="m/s")
    check_range("--noise", args.noise, 0.0, unit="m")
    check_range("--delay", args.delay, 0.0, unit="s")
    check_range("--catch-radius", args.catch_radius, 0.0, lower_open=True, unit="m")
    overrides = parse_overrides(args.set)
    if args.target is not None:
        overrides["task.target_x"] = str(args.target)
    if args.target_y is not None:
        overrides["task.target_y"] = str(args.target_y)
    if args.catch_radius is not None:  # the criterion of every path (impulse and closed loop)
        overrides["steering.catch_radius"] = repr(float(args.catch_radius))
    pf = load_problem(args.problem, overrides, "planar_manipulator")
    if args.out is not None:
        output_dir(args.out)
    from castopt.models.planar_manipulator import PlanarManipulatorParams

    P = PlanarManipulatorParams.from_mapping(pf.values["model"]).as_array()
    if args.controller != "impulse" or args.target_motion != "static" or args.vision:
        from castopt.sim.closed_loop import run_command

        return run_command(args, pf, overrides, P)
    steering = STEERING_LAWS[args.controller](P, pf.values["sim"]["dt"], pf.values)
    source = TARGET_MOTIONS[args.target_motion](pf.values)
    result = simulate_cast(pf.values, steering=steering, target_source=source)
    summary = dict(result.summary)
    summary["controller"] = args.controller
    summary["target_motion"] = args.target_motion
    summary["problem_digest"] = pf.digest()
    if args.out is not None:
        out = Path(args.out)
        summary["command"] = " ".join(shlex.quote(a) for a in ["castopt", *sys.argv[1:]])
        result.summary = summary
        written = {"log": str(result.save(out / "cast.npz"))}
        from castopt.figures import fig15, fig16
        from castopt.figures.save import save_figure

        for name, mod in (("fig15", fig15), ("fig16", fig16)):
            fig = mod.draw([result], labels=["A"])
            written[name] = str(save_figure(fig, out / f"{name}.png", name=name,
                                            overrides=overrides))
        summary["written"] = written
    keys = ("miss", "caught", "min_tether_force", "min_brake_force", "tether_taut",
            "t_startup_end", "t_throw", "t_brake", "t_end", "wall_time", "real_time_factor")
    head = {k: summary[k] for k in keys if k in summary}
    return {**head, **{k: v for k, v in summary.items() if k not in head}}
