"""``castopt solve davide_3d``: minimum-time steering of DAVIDE (Sec. III-B, Eq. 12)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from castopt.commands._progress import Bar, bar
from castopt.commands._text import Table, written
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
                       help="optimise alpha0 globally (default when no angle is given): seeded "
                            "from the DAVIDE table where the target is in its domain, else the "
                            "full global search")
    seed = parser.add_mutually_exclusive_group()
    seed.add_argument("--table", default=None, metavar="PATH",
                      help="DAVIDE table seeding the global optimum (default: lut/davide.h5; "
                           "not with --throw-angle)")
    seed.add_argument("--no-table", action="store_true",
                      help="always run the full global search (sweep, local solves)")


def _planned_solves(solver: Any, fixed: bool) -> int:
    """Solves of a run at most: a fixed angle, one grid solve and the refinement; else the sweep
    (each angle from a simulated flight, then warm-started from its neighbours twice round the
    circle in both directions), the local solves and the refinements."""
    if fixed:
        return 2
    m = solver.settings.sweep_points
    # each sweep minimum is re-solved from its own and its two neighbouring angles, and up to
    # three distinct grid optima are refined
    return m + 2 * (2 * m - 1) + 3 * solver.settings.local_starts + 3


def _count_solves(solver: Any, progress: Bar, fixed: bool) -> None:
    """Advance ``progress`` with each solve of ``solver`` (its methods wrapped on the instance),
    naming the stage and the best tf so far; a stage that needed fewer solves than planned
    (angles in the platform plane, neighbours that did not converge, fewer sweep minima) is
    counted as done when the next one starts."""
    if not progress.shown:
        return
    settings = solver.settings
    sweep_end = 1 if fixed else settings.sweep_points + 2 * (2 * settings.sweep_points - 1)
    best = [float("inf")]

    def note(stage: str) -> str:
        return stage + (f", best tf {best[0]:.5g} s" if best[0] < float("inf") else "")

    def counted(method: Any, stage: str, start: int = 0) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            progress.advance_to(start, note(stage))
            out = method(*args, **kwargs)
            sol = out[0] if isinstance(out, tuple) else out
            if getattr(sol, "success", False):
                best[0] = min(best[0], float(sol.tf))
            progress.step(1, note(stage))
            return out
        return wrapper

    solver.solve_fixed = counted(solver.solve_fixed, "grid solve" if fixed else "sweep")
    solver.solve_free = counted(solver.solve_free, "local solves (angle free)", sweep_end)
    solver.refine = counted(solver.refine, "bang-bang refinement",
                            sweep_end + (0 if fixed else 3 * settings.local_starts))


def _table(args: argparse.Namespace, solver: Any) -> tuple[Any, str]:
    """The DAVIDE table for the seeded global optimum, or None and why not.

    ``--table`` names one (an unreadable or incompatible one is an error: exit 2); by default
    the committed ``lut/davide.h5`` is used when it exists and fits the problem, and the full
    search runs otherwise, saying why.
    """
    from castopt.errors import TableError
    from castopt.lut.davide_seed import check_compatible
    from castopt.lut.spec import SPEC_DIR
    from castopt.lut.table import LookupTable

    path = args.table if args.table is not None else SPEC_DIR / "davide.h5"
    if args.table is None and not path.exists():
        return None, f"no table at {path}: full global search"
    try:
        table = LookupTable.load(path)
        check_compatible(table, solver)
    except TableError as exc:
        if args.table is not None:
            raise
        return None, f"{exc}: full global search"
    return table, ""


def run(args: argparse.Namespace) -> tuple[dict[str, Any], int] | tuple[dict[str, Any], int, str]:
    """Solve one instance; return the result (``status`` says if it succeeded) and exit code."""
    import numpy as np

    from castopt.models.davide_ocp import ALPHA0_BOUND, SCHEMA, DavideMinTime

    # the file's range of a target, and the NLP's range of the throwing angle, named by option
    check_option("--target", args.target, SCHEMA.sections["targets"]["default"])
    check_range("--throw-angle", args.throw_angle, -ALPHA0_BOUND, ALPHA0_BOUND, unit="rad")
    if args.table is not None and args.throw_angle is not None:
        from castopt.errors import ParameterError

        raise ParameterError("--table", "seeds the optimum over the throwing angle; it is not "
                                        "used with a fixed --throw-angle")
    pf = load_problem(args.problem, parse_overrides(args.set), "davide_3d")
    folder = out_dir(args)  # before anything is computed
    target = np.asarray(args.target if args.target is not None
                        else pf.values["targets"]["default"], dtype=float)
    solver = DavideMinTime.from_file(pf)
    fixed = args.throw_angle is not None
    table, table_note = (None, "") if fixed or args.no_table else _table(args, solver)
    seeded = None
    # the compiled kernels load once per process (numba's cache, 0.5-1 s; compiled on the
    # first run, ~30 s): before the clock, so that solve_time_s is the solve alone
    kernel_s = solver.load_kernels()
    if kernel_s > 5.0 and not getattr(args, "quiet", False) and sys.stderr.isatty():
        # on a terminal only: a script's stderr keeps one line per error
        print(f"castopt: compiled the numba kernels in {kernel_s:.1f} s (cached: later runs "
              "load them in about a second)", file=sys.stderr)
    with bar(args, "davide_3d", total=_planned_solves(solver, fixed), unit="solve") as progress:
        _count_solves(solver, progress, fixed)
        t0 = time.perf_counter()
        if fixed:
            res = solver.solve_at(target, args.throw_angle)
            mode = "fixed"
        elif table is not None:
            from castopt.lut.davide_seed import optimum_from_table

            seeded = optimum_from_table(solver, table, target)
            res = seeded.result
            mode = "optimised"
        else:
            res = solver.optimise(target)
            mode = "optimised"
        solve_time = time.perf_counter() - t0
    out: dict[str, Any] = {"problem": pf.name, "digest": pf.digest(), "target": target.tolist(),
                           "throw_angle_mode": mode, "model": pf.values["model"]}
    out.update(res.summary())
    # which solver produced the grid solution and the refinement, and their notes (an IPOPT
    # fallback after the SQP did not converge, arcs inserted, a refinement that fell back to
    # castopt.ocp's): a success does not hide how it was reached
    for key, sol in (("grid", res.grid), ("refinement", res.refined)):
        out[f"{key}_method"] = None if sol is None else sol.method
        out[f"{key}_message"] = None if sol is None else sol.message
    out["solve_time_s"] = solve_time
    out["kernel_load_s"] = kernel_s
    if not fixed:
        out["global_method"] = "table" if seeded is not None and seeded.source == "table" \
            else "global_search"
        out["global_method_note"] = (seeded.reason if seeded is not None else
                                     table_note or "--no-table: full global search")
        if seeded is not None:
            out["table_seeds"] = seeded.seeds
    out["throw_angle"] = float(np.remainder(res.alpha0, 2.0 * math.pi))  # [0, 2 pi)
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


def text(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable result: status, tf, the throwing angle and the switching structure;
    ``verbose`` adds the model, the checks, the arcs, the sweep and the local solves."""
    out: dict[str, Any] = {"status": r["status"], "tf [s]": r["tf"],
                           "solve time [s]": r["solve_time_s"]}
    if r.get("global_method"):
        out["global optimum from"] = (r["global_method"] + (f" ({r['global_method_note']})"
                                      if r.get("global_method_note") else ""))
    if r.get("message"):
        out["message"] = r["message"]
    out["target [m]"] = r["target"]
    out[f"throw angle alpha0 [rad] ({r['throw_angle_mode']})"] = r["throw_angle"]
    out["alpha0 - bearing of the target [rad]"] = r["throw_angle_relative"]
    arcs = r.get("arcs") or []
    switches = r.get("switching_times") or {}
    out["bang-bang arcs"] = len(arcs)
    if switches:
        out[f"switches of {', '.join(switches)}"] = [len(ts) for ts in switches.values()]
    if verbose:
        from castopt.models.davide_ocp import SCHEMA

        fields = SCHEMA.sections["model"]
        out["model (problem-file values)"] = {
            f"model.{k} [{fields[k].unit}]" if k in fields and fields[k].unit else f"model.{k}":
            v for k, v in r["model"].items()}
        out["grid solution tf [s]"] = r["grid_tf"]
        out["grid solution status"] = r["grid_status"]
        for key in ("grid", "refinement"):
            if r.get(f"{key}_method"):
                out[f"{key} solved by"] = r[f"{key}_method"] + (
                    f" ({r[f'{key}_message']})" if r.get(f"{key}_message") else "")
        out["end-state error of the re-integration [m, m/s]"] = r["defect"]
        if arcs:
            out["arcs"] = Table(("u [N]", "from [s]", "to [s]"),
                                [(a["u"], a["t_start"], a["t_end"]) for a in arcs])
        for name, ts in switches.items():
            out[f"switching times of {name} [s]"] = ts
        sweep = r.get("sweep")
        if sweep:
            out["sweep over the throw angle"] = Table(
                ("alpha0 - bearing [rad]", "tf [s]", "status"),
                list(zip(sweep["alpha0_relative"], sweep["tf"], sweep["status"], strict=True)))
        if r.get("local_solves"):
            out["local solves from the sweep's minima (angle free)"] = Table(
                ("from alpha0 [rad]", "from tf [s]", "status", "tf [s]", "alpha0 [rad]"),
                [(c["start_alpha0"], c["start_tf"], c["status"], c["tf"], c["alpha0"])
                 for c in r["local_solves"]])
        out["problem digest"] = r["digest"]
    written(r, out)
    return out


