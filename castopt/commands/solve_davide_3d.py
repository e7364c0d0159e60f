"""``castopt solve davide_3d``: minimum-time steering of DAVIDE (Sec. III-B, Eq. 12)."""

from __future__ import annotations

import argparse
from typing import Any

from castopt.commands._util import check_option, check_range, failure_reason, load_problem
from castopt.commands.solve import out_dir, write_outputs
from castopt.params import parse_overrides

HELP = "DAVIDE 3D minimum time: tf, throwing angle, switching structure, status"

#: Units of the solution's states, controls and throwing angle (plot axes, solution file).
UNITS = {"x": "m", "y": "m", "z": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s",
         "u1": "N", "u2": "N", "u3": "N", "alpha0": "rad", "target": "m", "t": "s"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``solve davide_3d``."""
    parser.add_argument("--problem", default="davide_3d", help="problem file (name or path)")
    parser.add_argument("--target", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="target position [m] (default: targets.default of the file)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--throw-angle", type=float, metavar="A",
                       help="fixed absolute throwing angle alpha0 [rad]")
    group.add_argument("--optimise-throw-angle", action="store_true",
                       help="optimise alpha0 globally (default when no angle is given)")


def run(args: argparse.Namespace) -> tuple[dict[str, Any], int] | tuple[dict[str, Any], int, str]:
    """Solve one instance; return the result (``status`` says if it succeeded) and exit code."""
    import numpy as np

    from castopt.models.davide_ocp import ALPHA0_BOUND, SCHEMA, DavideMinTime

    # the file's range of a target, and the NLP's range of the throwing angle, named by option
    check_option("--target", args.target, SCHEMA.sections["targets"]["default"])
    check_range("--throw-angle", args.throw_angle, -ALPHA0_BOUND, ALPHA0_BOUND, unit="rad")
    pf = load_problem(args.problem, parse_overrides(args.set), "davide_3d")
    folder = out_dir(args)  # before anything is computed
    target = np.asarray(args.target if args.target is not None
                        else pf.values["targets"]["default"], dtype=float)
    solver = DavideMinTime.from_file(pf)
    if args.throw_angle is not None:
        res = solver.solve_at(target, args.throw_angle)
        mode = "fixed"
    else:
        res = solver.optimise(target)
        mode = "optimised"
    out: dict[str, Any] = {"problem": pf.name, "digest": pf.digest(), "target": target.tolist(),
                           "throw_angle_mode": mode, "model": pf.values["model"]}
    out.update(res.summary())
    out["throw_angle"] = res.alpha0
    out["throw_angle_relative"] = res.alpha0_relative
    if res.sweep is not None:
        out["sweep"] = {"alpha0_relative": res.sweep.relative.tolist(),
                        "tf": [None if not np.isfinite(t) else float(t) for t in res.sweep.tf],
                        "status": [s.value for s in res.sweep.status]}
        out["local_solves"] = res.candidates
    if folder is not None:  # the refined solution, else the grid one (None if neither ran)
        best = res.refined if res.refined is not None else res.grid
        out["written"] = write_outputs(folder, "davide_3d", dict(out), best, UNITS,
                                       pf.digest(), args)
    if res.success:
        return out, 0
    # DavideMinTime's messages say which stage failed and why; a bare one gets the status's cause
    return out, 1, failure_reason(res.status, f"at target {target.tolist()}", res.message,
                                  add_cause=not res.message)
