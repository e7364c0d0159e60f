"""``castopt solve planar_steering``: steer the thrown mass onto a target (Problem 10).

Prints the status, tf, the tension(s) and the terminal miss distance. An unreachable target (or
any other unsuccessful solve) exits with code 1 after printing the result, which then names the
closest reachable point.
"""

from __future__ import annotations

import argparse
from typing import Any

from castopt.commands._progress import bar
from castopt.commands._text import scaled, written
from castopt.commands._util import check_option, failure_reason, load_problem
from castopt.commands.solve import out_dir, write_outputs
from castopt.params import parse_overrides

HELP = "planar steering (Problem 10): tension profile, tf and miss for a target"

#: Units of the solution's states and tension (control, or static of the constant form).
UNITS = {"x": "m", "y": "m", "xd": "m/s", "yd": "m/s", "u": "N", "x0": "m, m, m/s, m/s",
         "H": "m", "target": "m", "t": "s"}


def _target(text: str) -> tuple[float, float | None]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X or X,Y in metres, got {text!r}") from None
    if len(values) not in (1, 2):
        raise argparse.ArgumentTypeError(f"expected X or X,Y in metres, got {text!r}")
    return values[0], (values[1] if len(values) == 2 else None)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``solve planar_steering``."""
    parser.add_argument("--problem", default="planar_steering",
                        help="problem file (name or path)")
    parser.add_argument("--target", type=_target, metavar="X[,Y]",
                        help="target x [m] (on the ground) or x,y (default: problem file)")
    parser.add_argument("--form", choices=("general", "constant"), default="general",
                        help="piecewise-constant tension on N intervals (general) or one "
                             "constant tension (constant, the online form)")


def run(args: argparse.Namespace) -> tuple[dict[str, Any], int] | tuple[dict[str, Any], int, str]:
    """Solve one target; returns ``(result, exit code)`` (1 unless the status is success)."""
    from castopt.models.planar_steering import SCHEMA, PlanarSteering

    if args.target is not None:  # the file's ranges, named by the option
        defaults = SCHEMA.sections["defaults"]
        check_option("--target", args.target[0], defaults["target_x"])
        check_option("--target", args.target[1], defaults["target_y"])
    pf = load_problem(args.problem, parse_overrides(args.set), "planar_steering")
    folder = out_dir(args)  # before anything is computed
    d = pf.values["defaults"]
    tx, ty = (d["target_x"], d["target_y"]) if args.target is None else args.target
    if ty is None:
        ty = pf.values["model"]["y_ground"]
    steering = PlanarSteering.from_file(pf)
    with bar(args, f"planar_steering ({args.form} tension)"):
        result = steering.solve((tx, ty), form=args.form)
    out: dict[str, Any] = {"problem": pf.name, "u_max_N": steering.u_max,
                           "throw_state": steering.xi0.tolist(),
                           "departure_point_H": steering.H.tolist(), **result.as_dict()}
    if folder is not None:
        out["written"] = write_outputs(folder, "planar_steering", dict(out), result.solution,
                                       UNITS, pf.digest(), args)
    if not result.success:
        # a failed NLP only relays IPOPT's outcome; unreachable / infeasible explain themselves
        return out, 1, failure_reason(result.status, f"for target ({tx}, {ty}) m",
                                      result.message, add_cause=not result.solution.success)
    return out, 0


def text(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable result: status, target, miss, tf and the tension; ``verbose`` adds
    the throw, the check of the tether regime and the NLP."""
    out: dict[str, Any] = {"status": r["status"]}
    if r.get("message"):
        out["message"] = r["message"]
    out["target [m]"] = r["target"]
    if "closest_reachable_point" in r:
        out["closest reachable point [m]"] = r["closest_reachable_point"]
    else:
        out["terminal point [m]"] = r["terminal_point"]
    out["miss [mm]"] = scaled(r["miss_m"], 1e3)
    out["tf [s]"] = r["tf_s"]
    tension = r["tension_N"]
    if isinstance(tension, list):  # general form: one tension per shooting interval
        finite = [u for u in tension if u is not None]
        out["tension range [N]"] = [min(finite), max(finite)] if finite else None
        out["tension intervals"] = len(tension)
    else:
        out["tension [N]"] = tension
    if verbose:
        out["form"] = r["form"]
        if isinstance(tension, list):
            out["tension per interval [N]"] = tension
        out["u_max [N]"] = r["u_max_N"]
        out["throw position [m]"] = r["throw_state"][:2]
        out["throw velocity [m/s]"] = r["throw_state"][2:]
        out["tether departure point H [m]"] = r["departure_point_H"]
        out["re-simulated miss [mm]"] = scaled(r["resimulated_miss_m"], 1e3)
        reg = r["regime"]
        out["tether regime (re-simulated flight)"] = {
            "valid": reg["valid"], "reason": reg["reason"], "message": reg["message"],
            "first violation at [s]": reg["t"], "slowest pay-out [m/s]": reg["min_rdot"],
            "largest slack [mm]": scaled(reg["max_slack"], 1e3)}
        nlp = r["nlp"]
        out["NLP"] = {"IPOPT status": nlp["return_status"],
                      "IPOPT iterations": nlp["iterations"],
                      "wall time [s]": nlp["wall_time_s"],
                      "largest constraint violation [-]": nlp["max_violation"],
                      "polished (path constraints dropped, then checked)": r.get("polished")}
        if "kernel" in r:
            k = r["kernel"]
            out["one-variable kernel (the NLP's start)"] = {
                "tension [N]": k["tension_N"], "miss [mm]": scaled(k["miss_m"], 1e3),
                "tf [s]": k["tf_s"], "end": k["end"]}
    written(r, out)
    return out


__all__ = ["HELP", "add_arguments", "run", "text"]
