"""``castopt reproduce [--quick] [--out DIR]``: every figure and the report of claims."""

from __future__ import annotations

import argparse
import shlex
from typing import Any


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``reproduce`` command."""
    parser = sub.add_parser("reproduce", parents=[common],
                            help="solve every problem, draw every figure, write REPORT.md")
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    parser.add_argument("--quick", action="store_true",
                        help="coarser grids and fewer trials (under 5 minutes on 2 cores)")
    parser.set_defaults(func=run, accepts_set=False, text=text)


def run(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    """Run the reproduction; exit code 1 only when a figure or a claim could not be made
    (claims that do not agree are results, counted in ``claims_count``)."""
    from castopt.commands._progress import bar
    from castopt.commands._util import output_dir
    from castopt.figures import available
    from castopt.reproduce import claims
    from castopt.reproduce import run as reproduce

    output_dir(args.out)
    words = getattr(args, "invocation", None)
    command = (" ".join(shlex.quote(a) for a in ["castopt", *words]) if words is not None
               else None)
    with bar(args, "reproduce", total=len(available()) + len(claims.CLAIMS)) as progress:
        started = [False]

        def step(line: str) -> None:  # called as each figure or claim starts
            if started[0]:
                progress.step()
            started[0] = True
            progress.describe(f"reproduce: {line}")

        report = reproduce(args.out, quick=args.quick, progress=step, command=command)
        progress.step()
    summary = report.summary()
    if report.completed:
        return summary, 0
    bad_figures = [k for k, v in report.summary()["figures"].items() if "error" in v]
    bad_claims = [c.name for c in report.claims if c.ours.startswith("error")]
    return summary, 1, (f"figures not made: {bad_figures or 'none'}; claims not evaluated: "
                        f"{bad_claims or 'none'} (see {args.out}/REPORT.md)")


def text(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable run: where the report is, the claims' verdicts and the figures (only
    those that failed, unless ``verbose``)."""
    from castopt.commands._text import Table

    verdict = {True: "agrees", False: "does not agree", None: "not comparable"}
    counts = r["claims_count"]
    out: dict[str, Any] = {
        "report": f"{r['out']}/REPORT.md", "completed": r["completed"],
        "time [s]": r["seconds"],
        "claims": (f"{counts['agree']} agree, {counts['disagree']} do not, "
                   f"{counts['not_comparable']} not comparable, {counts['not_evaluated']} not "
                   f"evaluated (of {counts['total']})")}
    out["claim verdicts"] = Table(
        ("claim", "verdict", "time [s]"),
        [(c["name"], "not evaluated" if str(c["ours"]).startswith("error") else
          verdict.get(c["agree"], str(c["agree"])), c.get("seconds")) for c in r["claims"]])
    figures = r["figures"]
    failed = {k: v for k, v in figures.items() if "path" not in v}
    out["figures written"] = f"{len(figures) - len(failed)} of {len(figures)}"
    if failed:
        out["figures not made"] = Table(("figure", "error"),
                                        [(k, v.get("error", "")) for k, v in failed.items()])
    if verbose:
        out["figures"] = Table(("figure", "file", "time [s]"),
                               [(k, v.get("path", "-"), v.get("seconds"))
                                for k, v in figures.items()])
        out["claims, ours"] = Table(("claim", "ours"), [(c["name"], c["ours"])
                                                        for c in r["claims"]])
        out["command"] = r["command"]
    return out
