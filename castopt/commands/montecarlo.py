"""``castopt montecarlo --trials N``: the closed-loop Monte-Carlo study of the steering controllers.

Writes ``montecarlo.md`` (table), ``montecarlo.json`` (every trial and the summary) and
``montecarlo.png`` (miss CDF, success rates with 95 % Wilson intervals) to ``--out``.
``montecarlo.json`` is also the figure's sidecar: its ``command`` (the command as it was typed)
redraws ``montecarlo.png``, and it has the sidecar keys of :func:`castopt.figures.save.save_figure`
(``figure``, ``castopt_version``, ``created``, the figure's facts). It is strict JSON
(non-finite numbers are ``null``).

``castopt montecarlo davide --trials N``: the DAVIDE 3D closed loop beside its baselines
(:mod:`castopt.commands.montecarlo_davide`).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from castopt.params import parse_overrides


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``montecarlo``."""
    p = sub.add_parser("montecarlo", parents=[common],
                       help="Monte-Carlo study of the steering controllers in the closed loop")
    p.add_argument("--trials", type=int, default=100, help="number of scenarios")
    p.add_argument("--seed", type=int, default=0, help="random seed of the scenarios")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--controllers", default="impulse,variational,predictive,resolve",
                   help="comma-separated controllers")
    p.add_argument("--out", default=None, help="write montecarlo.md/.json/.png here")
    p.add_argument("--no-oracle", action="store_true",
                   help="skip the oracle (the offline optimal-control solve per trial)")
    p.set_defaults(func=run, text=text)
    from castopt.commands import montecarlo_davide

    montecarlo_davide.register(p, common)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the study and return its summary."""
    from castopt.commands._progress import enabled
    from castopt.commands._util import output_dir
    from castopt.errors import ParameterError
    from castopt.sim.montecarlo import CONTROLLERS, markdown_table, run_montecarlo

    if args.trials < 1:
        raise ParameterError("--trials", f"must be >= 1, got {args.trials}")
    if args.seed < 0:
        raise ParameterError("--seed", f"must be >= 0, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise ParameterError("--workers", f"must be >= 1 (default: all cores), got {args.workers}")
    ctrls = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    bad = [c for c in ctrls if c not in CONTROLLERS]
    if bad or not ctrls:
        raise ParameterError("--controllers", f"unknown {bad}; expected some of {CONTROLLERS}")
    overrides = parse_overrides(args.set)
    d = output_dir(args.out) if args.out is not None else None  # before hours of trials
    res = run_montecarlo(args.trials, args.seed, args.workers, ctrls, overrides,
                         progress=enabled(args), oracle=not args.no_oracle)
    words = getattr(args, "invocation", None) or sys.argv[1:]
    command = " ".join(shlex.quote(a) for a in ["castopt", *words])
    table = markdown_table(res)
    import os

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    out = {"trials": res["trials"], "seed": res["seed"], "workers": res["workers"],
           "wall_time_s": res["wall_time"], "load_average": list(load), "command": command,
           "feasible_fraction": res["feasible_fraction"], "oracle": res["oracle"],
           "table_source": res["table_source"], "summary": res["summary"]}
    if d is not None:
        (d / "montecarlo.md").write_text(
            f"Command: `{command}`\n\n{res['trials']} trials, {res['workers']} workers, "
            f"{res['wall_time']:.1f} s (load average {load[0]:.2f}); feasible fraction "
            f"{100 * res['feasible_fraction']:.1f}% (trials the oracle catches: "
            f"{res['oracle']['feasible']}; its statuses {res['oracle']['statuses']}; caught by a "
            f"controller but not by the oracle: "
            f"{res['oracle']['caught_by_a_controller_not_by_the_oracle']})\n\n"
            "Cells: rate (caught/n) [95% Wilson interval].\n\n"
            f"{table}\n")
        import time

        import matplotlib.pyplot as plt

        import castopt
        from castopt.cli import _to_jsonable
        from castopt.figures.montecarlo import draw

        fig = draw(res)
        fig.savefig(d / "montecarlo.png", dpi=110, metadata={
            "Title": "montecarlo", "Software": f"castopt {castopt.__version__}",
            "Description": f"made by: {command}"})
        facts = dict(getattr(fig, "castopt_facts", {}) or {})
        plt.close(fig)
        sidecar = {"figure": "montecarlo", "castopt_version": castopt.__version__,
                   "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **facts}
        (d / "montecarlo.json").write_text(json.dumps(
            _to_jsonable({**sidecar, **out, "rows": res["rows"]}), indent=1, allow_nan=False,
            default=str) + "\n")
        out["written"] = [str(d / n) for n in ("montecarlo.md", "montecarlo.json",
                                               "montecarlo.png")]
    out["table"] = table
    return out


#: Groups of trials in the summary, in the order of the table.
GROUPS = ("all", "static", "moving", "towards", "away", "feasible", "moving_feasible")


def text(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable study: the catch rate and miss of each controller; ``verbose`` adds
    the rates per group of trials, the tension, slack and compute statistics, the oracle's
    statuses and the run's load."""
    from castopt.commands._text import Table, scaled, written

    def pct(value: Any) -> Any:
        return scaled(value, 100.0)

    out: dict[str, Any] = {"trials": r["trials"], "seed": r["seed"], "workers": r["workers"],
                           "wall time [s]": r["wall_time_s"]}
    oracle = r["oracle"]
    if oracle.get("run"):
        out["feasible (the oracle catches them) [%]"] = pct(r["feasible_fraction"])
    else:
        out["feasible (the oracle catches them) [%]"] = "- (oracle not run)"
    out["controllers' table"] = r["table_source"] or "none (no controller reads one)"
    rows = []
    for name, e in r["summary"].items():
        g = e["groups"]["all"]
        rows.append((name, f"{g['caught']}/{g['n']}", pct(g["rate"]), pct(g["ci95"]),
                     scaled(e["miss_m"]["median"], 1e3), scaled(e["miss_m"]["p90"], 1e3)))
    out["caught within the catch radius"] = Table(
        ("controller", "caught/trials", "rate [%]", "95 % Wilson interval [%]",
         "miss median [mm]", "miss p90 [mm]"), rows)
    if verbose:
        for name, e in r["summary"].items():
            groups = e["groups"]
            out[name] = {
                "by group": Table(("group", "caught/trials", "rate [%]",
                                   "95 % Wilson interval [%]"),
                                  [(k, f"{groups[k]['caught']}/{groups[k]['n']}",
                                    pct(groups[k]["rate"]), pct(groups[k]["ci95"]))
                                   for k in GROUPS if k in groups]),
                "miss p10, median, p90, p99 [mm]": scaled(
                    [e["miss_m"][k] for k in ("p10", "median", "p90", "p99")], 1e3),
                "tension total variation median, p90 [N]": [e["tension_tv_N"]["median"],
                                                           e["tension_tv_N"]["p90"]],
                "slack events (trials with one)":
                    f"{e['slack_events']['total']} ({e['slack_events']['trials_with']})",
                "compute per decision, median of trials [us]": scaled(
                    e["compute_per_decision_s"]["median_of_trial_medians"], 1e6),
                "compute per decision, largest p99 [us]": scaled(
                    e["compute_per_decision_s"]["max_of_trial_p99"], 1e6)}
        out["oracle"] = {"run": oracle.get("run"), "trials it catches": oracle.get("feasible"),
                         "caught by a controller, not by the oracle":
                             oracle.get("caught_by_a_controller_not_by_the_oracle"),
                         "statuses": ", ".join(f"{k} {v}" for k, v in
                                               (oracle.get("statuses") or {}).items())}
        out["load average over 1, 5, 15 min [processes]"] = r["load_average"]
        out["command"] = r["command"]
    written(r, out)
    return out
