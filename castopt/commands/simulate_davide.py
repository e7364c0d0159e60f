"""``castopt simulate davide``: one cast of DAVIDE towards a (moving) target seen in stereo.

``castopt simulate davide --target X Y Z [--target-velocity VX VY VZ] [--wind FX FY]
[--controller closed_loop|open_loop|resolve] [--noise M] [--mass-error E] [--attach-error E]
[--pre-frames K] [--render] [--out DIR] --json`` runs the 3D closed loop of
:class:`castopt.sim.davide_loop.DavideLoop` (``problems/davide_3d.toml``, ``--set`` overrides it;
the DAVIDE table must match it) and prints whether the target was caught, the miss, the
decisions and the real-time factor. With ``--out`` it writes the log (``davide_loop.npz``) and
the figure ``davide_loop.png``.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from castopt.params import parse_overrides

CONTROLLERS = ("closed_loop", "open_loop", "resolve")
#: Largest target speed [m/s] (the camera's target accepts up to 2 m/s; issue 16: 0.5 m/s).
MAX_SPEED = 2.0


def register(systems: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``simulate davide``."""
    p = systems.add_parser(
        "davide", parents=[common],
        help="DAVIDE in 3D: stereo camera, throw, closed-loop steering to a moving target")
    p.add_argument("--target", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="target position at the throw [m] (axes of the davide_3d model, z up)")
    p.add_argument("--target-velocity", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                   metavar=("VX", "VY", "VZ"), help="target velocity [m/s] (default static)")
    p.add_argument("--wind", type=float, nargs=2, default=(0.0, 0.0), metavar=("FX", "FY"),
                   help="horizontal disturbance force on the end-effector [N]")
    p.add_argument("--controller", choices=CONTROLLERS, default="closed_loop",
                   help="closed_loop (re-planned at every measurement, default), open_loop "
                   "(the nominal of the throw, never updated) or resolve (the minimum-time NLP "
                   "re-solved by IPOPT at every measurement)")
    p.add_argument("--noise", type=float, default=0.004,
                   help="camera noise: 3D error of the stereo estimate, m RMS per axis")
    p.add_argument("--mass-error", type=float, default=0.0,
                   help="relative error of the plant's mass (e.g. 0.05)")
    p.add_argument("--attach-error", type=float, default=0.0,
                   help="attachment points off by up to this (relative to their radius), "
                   "drawn uniformly per coordinate from --seed")
    p.add_argument("--pre-frames", type=int, default=8,
                   help="stereo frames seen before the throw (62.5 ms each)")
    p.add_argument("--dropout", type=float, default=0.0,
                   help="probability that a frame is lost")
    p.add_argument("--seed", type=int, default=0, help="seed of the frames and errors")
    p.add_argument("--render", action="store_true",
                   help="render the stereo frames and detect the ball in them (slow) instead "
                   "of the render-free estimate")
    p.add_argument("--problem", default="davide_3d",
                   help="problem file (name under problems/ or path)")
    p.add_argument("--table", default=None,
                   help="DAVIDE lookup table (default lut/davide.h5)")
    p.add_argument("--out", default=None, help="write davide_loop.npz and davide_loop.png here")
    p.set_defaults(func=run_davide, text=text_davide)


def _check(args: argparse.Namespace) -> None:
    from castopt.commands._util import check_range
    from castopt.errors import ParameterError

    for v in args.target:
        check_range("--target", v, -50.0, 50.0, unit="m")
    for v in args.target_velocity:
        check_range("--target-velocity", v, -MAX_SPEED, MAX_SPEED, unit="m/s")
    speed = math.sqrt(sum(v * v for v in args.target_velocity))
    if speed > MAX_SPEED:
        raise ParameterError("--target-velocity", f"speed {speed:.3g} m/s out of range [0, "
                             f"{MAX_SPEED}] m/s")
    for v in args.wind:
        check_range("--wind", v, -10.0, 10.0, unit="N")
    check_range("--noise", args.noise, 0.0, 0.1, unit="m")
    check_range("--mass-error", args.mass_error, -0.2, 0.2)
    check_range("--attach-error", args.attach_error, 0.0, 0.2)
    check_range("--dropout", args.dropout, 0.0, 1.0)
    if not 1 <= args.pre_frames <= 64:
        raise ParameterError("--pre-frames", f"got {args.pre_frames}, expected an integer in "
                             "[1, 64]")
    if args.seed < 0:
        raise ParameterError("--seed", f"must be >= 0, got {args.seed}")


def run_davide(args: argparse.Namespace) -> dict[str, Any]:
    """Simulate one DAVIDE cast and return its summary."""
    import numpy as np

    from castopt.commands._progress import bar
    from castopt.commands._util import load_problem, output_dir
    from castopt.models.davide_ocp import DavideMinTime
    from castopt.online.davide_controller import make_controller
    from castopt.online.davide_plan import TableSeed
    from castopt.sim.davide_loop import DavideLoop, DavideScenario

    _check(args)
    overrides = parse_overrides(args.set)
    pf = load_problem(args.problem, overrides, "davide_3d")
    if args.out is not None:
        output_dir(args.out)
    rng = np.random.default_rng(args.seed)
    attach_error = rng.uniform(-args.attach_error, args.attach_error, (3, 3))
    scenario = DavideScenario(tuple(args.target), tuple(args.target_velocity), args.noise,
                              args.mass_error, attach_error, tuple(args.wind), args.seed,
                              args.dropout)
    with bar(args, f"simulate davide ({args.controller})"):
        seed = TableSeed(DavideMinTime.from_file(pf), args.table)
        ctrl = make_controller(args.controller, seed)
        res = DavideLoop(ctrl, scenario, pre_frames=args.pre_frames, render=args.render).run()
    summary = dict(res.summary)
    summary["problem_digest"] = pf.digest()
    summary["table"] = seed.source
    summary["decisions_list"] = [d.as_dict() for d in res.decisions]
    if args.out:
        out = Path(args.out)
        words = getattr(args, "invocation", sys.argv[1:])
        summary["command"] = " ".join(shlex.quote(a) for a in ["castopt", *words])
        res.summary = summary
        from castopt.figures import davide_loop
        from castopt.figures.save import save_figure

        written = {"log": str(res.save(out / "davide_loop.npz"))}
        fig = davide_loop.draw({args.controller: res})
        written["figure"] = str(save_figure(fig, out / "davide_loop.png", name="davide_loop",
                                            overrides=overrides, command=summary["command"]))
        summary["written"] = written
    keys = ("caught", "miss", "decisions", "real_time_factor", "controller", "arrival_time",
            "nominal_tf")
    head = {k: summary[k] for k in keys}
    return {**head, **{k: v for k, v in summary.items() if k not in head}}


def text_davide(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable outcome: caught or not, the miss, the arrival, the decisions;
    ``verbose`` adds the throw, the model estimate and the timings."""
    from castopt.commands._text import scaled, written

    out: dict[str, Any] = {"caught": r["caught"], "miss [mm]": scaled(r["miss"], 1e3),
                           "catch radius [mm]": scaled(r["catch_radius"], 1e3),
                           "controller": f"{r['controller']} ({r['controller_status']})",
                           "throwing angle [rad]": r["throw"]["alpha0"],
                           "arrival [s]": r["arrival_time"],
                           "nominal arrival [s]": r["nominal_tf"],
                           "decisions": r["decisions"],
                           "decision compute median [ms]": scaled(
                               r["decision_compute_s"]["median"], 1e3),
                           "real-time factor (simulated / wall time) [-]":
                               r["real_time_factor"]}
    if verbose:
        out["target at the throw [m]"] = r["scenario"]["target"]
        out["target velocity [m/s]"] = r["scenario"]["velocity"]
        out["aim at the throw [m]"] = r["throw"]["aim"]
        out["relative speed at the miss [m/s]"] = r["relative_speed_at_miss"]
        out["distance at the end [mm]"] = scaled(r["distance_at_end"], 1e3)
        out["decision statuses"] = r["statuses"]
        out["disturbance force estimate [N]"] = r["force_estimate"]
        out["decision compute p99 [ms]"] = scaled(r["decision_compute_s"]["p99"], 1e3)
        out["throw decision [ms]"] = scaled(r["throw_decision_compute_s"], 1e3)
        out["real-time factor without the stereo estimator [-]"] = \
            r["real_time_factor_without_vision"]
        out["measurements ok / not ok"] = [r["measurements"]["ok"], r["measurements"]["not_ok"]]
    written(r, out)
    return out
