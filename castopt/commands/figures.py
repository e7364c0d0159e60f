"""``castopt figures NAME [NAME …] --out DIR``: draw paper figures.

A figure ``figNN`` is the function ``make(overrides, quick)`` of module ``castopt.figures.figNN``
returning a matplotlib Figure. Each PNG carries the command that made it in its metadata, and a
sidecar ``figNN.json`` holds the command, the parameters and the castopt version.
"""

from __future__ import annotations

import argparse
import importlib
import time

from castopt.commands._progress import bar
from castopt.commands._text import Table
from castopt.commands._util import output_dir
from castopt.errors import ParameterError
from castopt.figures import available
from castopt.params import parse_overrides


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``figures`` command."""
    parser = sub.add_parser("figures", help="draw the paper's figures", parents=[common])
    parser.add_argument("names", nargs="+", metavar="NAME", help="figures to draw, or 'all'")
    parser.add_argument("--out", default="out", help="output directory (default: out)")
    parser.add_argument("--quick", action="store_true", help="coarser grids, for a fast preview")
    parser.set_defaults(func=run, text=text)


def run(args: argparse.Namespace) -> dict:
    """Draw the requested figures and return where they were written."""
    from castopt.figures.save import save_figure

    names = available() if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in available()]
    if unknown:
        raise ParameterError("NAME", f"unknown figure {unknown[0]!r}; available: {available()}")
    overrides = parse_overrides(args.set)
    out = output_dir(args.out)
    written = {}
    with bar(args, "figures", total=len(names), unit="figure") as progress:
        for name in names:
            progress.describe(f"figure {name}")
            start = time.perf_counter()
            module = importlib.import_module(f"castopt.figures.{name}")
            fig = module.make(overrides=overrides, quick=args.quick)
            path = save_figure(fig, out / f"{name}.png", name=name, overrides=overrides,
                               quick=args.quick)
            written[name] = {"path": str(path), "seconds": round(time.perf_counter() - start, 3)}
            progress.step()
    return {"figures": written}


def text(r: dict, verbose: bool = False) -> dict:
    """The human-readable list of the figures written and the time each took; ``verbose`` adds
    each figure's sidecar (the command and parameters that made it)."""
    from pathlib import Path

    figures = r["figures"]
    out: dict = {"figures": Table(("figure", "file", "time [s]"),
                                  [(k, v["path"], v["seconds"]) for k, v in figures.items()])}
    if verbose:
        out["sidecars (command, parameters, version)"] = [
            str(Path(v["path"]).with_suffix(".json")) for v in figures.values()]
    return out
