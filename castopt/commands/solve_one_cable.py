"""``castopt solve one_cable``: minimum time of the 1-cable mass (Problem 2)."""

from __future__ import annotations

import argparse
from typing import Any

from castopt.commands._progress import bar
from castopt.commands._text import Table, written
from castopt.commands._util import check_option, failure_reason, load_problem
from castopt.commands.solve import out_dir, write_outputs
from castopt.errors import ParameterError
from castopt.params import parse_overrides

HELP = "1-cable minimum-time problem (Problem 2): tf, arcs, switching times, status"

#: Units of the solution's states and control (the plot's axes, the solution file).
UNITS = {"x": "m", "v": "m/s", "u": "N", "t": "s"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``solve one_cable``."""
    parser.add_argument("--problem", default="one_cable", help="problem file (name or path)")
    parser.add_argument("--x0", type=float, help="initial position [m] (default: problem file)")
    parser.add_argument("--v0", type=float, help="initial velocity [m/s] (default: problem file)")
    parser.add_argument("--xt", type=float, help="target position [m], non-zero")
    parser.add_argument("--method", choices=("analytic", "numeric"), default="numeric",
                        help="analytic (Pontryagin) or numeric (multiple shooting + refinement)")


def run(args: argparse.Namespace) -> dict[str, Any] | tuple[dict[str, Any], int, str]:
    """Solve one instance; the result, with exit code 1 and a reason unless it succeeded."""
    from castopt.models.one_cable import SCHEMA, OneCable

    for option in ("x0", "v0", "xt"):  # the file's ranges, named by the option
        check_option(f"--{option}", getattr(args, option), SCHEMA.sections["defaults"][option])
    if args.out is not None and args.method == "analytic":
        raise ParameterError("--out", "stores the numerical solution (trajectories, arcs); "
                                      "use it with --method numeric")
    pf = load_problem(args.problem, parse_overrides(args.set), "one_cable")
    folder = out_dir(args)  # before anything is computed
    d = pf.values["defaults"]
    x0 = d["x0"] if args.x0 is None else args.x0
    v0 = d["v0"] if args.v0 is None else args.v0
    xt = d["xt"] if args.xt is None else args.xt
    model = OneCable.from_file(pf)
    out: dict[str, Any] = {"problem": pf.name, "method": args.method, "x0": x0, "v0": v0,
                           "xt": xt, "m": model.m, "u_max": model.u_max}
    if args.method == "analytic":
        sol = model.analytic(x0, v0, xt)
        out.update(status="success", tf=sol.tf)
    else:
        exact = model.analytic(x0, v0, xt).tf  # closed form: a sound check before solving
        if exact > model.tf_max:
            out.update(status="unreachable", tf=exact)
            if folder is not None:  # nothing solved: the JSON says so, no solution file
                out["written"] = write_outputs(folder, "one_cable", dict(out), None, UNITS,
                                               pf.digest(), args)
            return out, 1, failure_reason(
                "unreachable", f"for x0={x0}, v0={v0}, xt={xt}",
                f"the minimum time (Pontryagin, closed form) is {exact:.6g} s, beyond "
                f"solver.tf_max = {model.tf_max} s; nothing was solved", add_cause=False)
        with bar(args, "one_cable: multiple shooting and refinement"):
            sol = model.numeric(x0, v0, xt)
        out.update(status=sol.status.value, tf=sol.tf,
                   grid_tf=sol.grid.tf, grid_status=sol.grid.status.value,
                   iterations=sol.grid.iterations + sol.refined.iterations,
                   candidates={str(k): {"status": c.status, "tf": c.tf, "stage": c.stage}
                               for k, c in sol.candidates.items()})
        if sol.message:
            out["message"] = sol.message
    out["arcs"] = [{"u": a.level, "side": a.side, "t_start": a.t_start, "t_end": a.t_end}
                   for a in sol.arcs]
    out["switching_times"] = list(sol.switching_times)
    out["crossing_times"] = list(sol.crossing_times)
    if folder is not None:
        out["written"] = write_outputs(folder, "one_cable", dict(out), sol.refined, UNITS,
                                       pf.digest(), args)
    if out["status"] != "success":
        # numeric() returns a non-success only when its best refined solution uses the most
        # crossings the search may try (a faster one with more crossings may exist)
        return out, 1, failure_reason(
            out["status"], f"for x0={x0}, v0={v0}, xt={xt}",
            f"the fastest solution found crosses x = 0 {len(sol.crossing_times)} times, the "
            f"most solver.crossings_limit = {model.crossings_limit} lets the search try; one "
            "with more crossings may be faster", add_cause=False)
    return out


def text(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable result: time, start, target and switching structure; ``verbose``
    adds the model, the solver's stages and the arcs."""
    out: dict[str, Any] = {"status": r["status"]}
    if r["status"] == "unreachable":  # nothing was solved: the closed form's time
        out["tf, closed form (beyond solver.tf_max) [s]"] = r["tf"]
    else:
        out["tf [s]"] = r["tf"]
    if r.get("message"):
        out["message"] = r["message"]
    out.update({"x0 [m]": r["x0"], "v0 [m/s]": r["v0"], "xt [m]": r["xt"]})
    if "switching_times" in r:
        out["switching times [s]"] = r["switching_times"]
        out["crossings of x = 0 [s]"] = r["crossing_times"]
    if verbose:
        out["method"] = {"analytic": "analytic (Pontryagin, closed form)",
                         "numeric": "numeric (multiple shooting, then switching-time "
                                    "refinement)"}.get(r["method"], r["method"])
        out["m [kg]"] = r["m"]
        out["u_max [N]"] = r["u_max"]
        if "grid_tf" in r:
            out["grid solution tf [s]"] = r["grid_tf"]
            out["grid solution status"] = r["grid_status"]
            out["IPOPT iterations (grid + refinement)"] = r["iterations"]
        if r.get("arcs"):
            out["arcs"] = Table(("u [N]", "from [s]", "to [s]", "side of x = 0"),
                                [(a["u"], a["t_start"], a["t_end"],
                                  "x > 0" if a["side"] > 0 else "x < 0") for a in r["arcs"]])
        if r.get("candidates"):
            # the search over the number of crossings of x = 0: the tf of a failed candidate
            # is where its solver stopped (e.g. solver.tf_max), not a solution
            out["search over the number of crossings of x = 0"] = Table(
                ("crossings", "last stage", "status", "tf [s]"),
                [(int(k), c["stage"], c["status"], c["tf"] if c["status"] == "success" else None)
                 for k, c in sorted(r["candidates"].items(), key=lambda kv: int(kv[0]))])
    written(r, out)
    return out
