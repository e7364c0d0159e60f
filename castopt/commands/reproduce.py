"""``castopt reproduce [--quick] [--out DIR]``: every figure and the report of claims."""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``reproduce`` command."""
    parser = sub.add_parser("reproduce", parents=[common],
                            help="solve every problem, draw every figure, write REPORT.md")
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    parser.add_argument("--quick", action="store_true",
                        help="coarser grids and fewer trials (under 5 minutes on 2 cores)")
    parser.set_defaults(func=run, accepts_set=False)


def run(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    """Run the reproduction; exit code 1 only when a figure or a claim could not be made
    (claims that do not agree are results, counted in ``claims_count``)."""
    from castopt.commands._util import output_dir
    from castopt.reproduce import run as reproduce

    output_dir(args.out)
    progress = None if args.json else (lambda line: print(f"... {line}", file=sys.stderr,
                                                          flush=True))
    words = getattr(args, "invocation", None)
    command = (" ".join(shlex.quote(a) for a in ["castopt", *words]) if words is not None
               else None)
    report = reproduce(args.out, quick=args.quick, progress=progress, command=command)
    summary = report.summary()
    if not args.json:
        summary = {"out": summary["out"], "seconds": summary["seconds"],
                   "completed": summary["completed"], "claims_count": summary["claims_count"],
                   "report": f"{args.out}/REPORT.md",
                   "figures": {k: v.get("path", "FAILED: " + v.get("error", ""))
                               for k, v in summary["figures"].items()},
                   "claims": {c.name: f"{c.ours} (agree: {c.agree})" for c in report.claims}}
    if report.completed:
        return summary, 0
    bad_figures = [k for k, v in report.summary()["figures"].items() if "error" in v]
    bad_claims = [c.name for c in report.claims if c.ours.startswith("error")]
    return summary, 1, (f"figures not made: {bad_figures or 'none'}; claims not evaluated: "
                        f"{bad_claims or 'none'} (see {args.out}/REPORT.md)")
