"""``castopt solve PROBLEM …``: solve one instance of a problem.

Each problem has an adapter module ``castopt.commands.solve_<problem>`` exposing ``HELP``
(one line), ``add_arguments(parser)``, ``run(args) -> dict`` and ``text(result, verbose) ->
dict`` (the human-readable output, see :mod:`castopt.commands._text`); they are discovered
here.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil

import castopt.commands as commands_pkg


def adapters() -> dict[str, object]:
    """``{problem name: adapter module}`` for every ``solve_<problem>`` module."""
    out = {}
    for info in pkgutil.iter_modules(commands_pkg.__path__):
        if info.name.startswith("solve_"):
            out[info.name[len("solve_"):]] = importlib.import_module(
                f"castopt.commands.{info.name}"
            )
    return dict(sorted(out.items()))


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``solve`` and one sub-command per problem."""
    from castopt.cli import group_parser

    parser = sub.add_parser("solve", help="solve one problem instance", parents=[group_parser()])
    problems = parser.add_subparsers(dest="problem", metavar="PROBLEM")
    problems.required = True
    for name, module in adapters().items():
        p = problems.add_parser(name, help=module.HELP, parents=[common])
        module.add_arguments(p)
        p.set_defaults(func=module.run, text=getattr(module, "text", None))
