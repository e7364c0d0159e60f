"""The ``castopt`` command line: parse, call the library, print.

Every command takes ``--json`` (the result as JSON on stdout) and ``--set KEY=VALUE`` (override a
problem-file parameter). Errors are printed to stderr with a non-zero exit code: 2 for bad input,
1 for a solver or run failure.

Commands live in :mod:`castopt.commands`, one module each, listed in :data:`COMMANDS`; each exposes
``register(subparsers, common)`` and sets ``func`` on its parser to a callable
``func(args) -> dict`` whose result is printed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from castopt.errors import CastoptError, ParameterError, SolveError, TableError

#: Command modules under castopt.commands, in --help order.
COMMANDS = ("solve", "figures", "simulate", "lut", "montecarlo", "reproduce")


def common_parser() -> argparse.ArgumentParser:
    """Options shared by every command (``--json``, ``--set``)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    common.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a problem-file parameter (section.field or field); repeatable",
    )
    return common


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (every available command)."""
    parser = argparse.ArgumentParser(
        prog="castopt",
        description="Trajectory optimisation and real-time control for casting manipulation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    common = common_parser()
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"castopt.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"castopt.commands.{name}":
                continue
            raise
        module.register(sub, common)
    return parser


def _to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if hasattr(obj, "value") and hasattr(obj, "name") and not isinstance(obj, str | int | float):
        return obj.value  # enums
    return obj


def format_text(result: dict[str, Any], indent: int = 0) -> str:
    """Plain-text rendering of a result dict (``key: value`` lines)."""
    lines = []
    pad = "  " * indent
    for key, value in result.items():
        if isinstance(value, dict):
            lines.append(f"{pad}{key}:")
            lines.append(format_text(value, indent + 1))
        elif isinstance(value, list | tuple) and value and isinstance(value[0], dict):
            lines.append(f"{pad}{key}:")
            for item in value:
                lines.append(format_text(item, indent + 1))
                lines.append("")
        else:
            if isinstance(value, float):
                value = f"{value:.10g}"
            elif isinstance(value, list | tuple):
                value = ", ".join(f"{v:.10g}" if isinstance(v, float) else str(v) for v in value)
            lines.append(f"{pad}{key}: {value}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``castopt`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except ParameterError as exc:
        print(f"castopt: error: {exc}", file=sys.stderr)
        return 2
    except SolveError as exc:
        print(f"castopt: solve failed: {exc}", file=sys.stderr)
        return 1
    except TableError as exc:
        print(f"castopt: table error: {exc}", file=sys.stderr)
        return 1
    except CastoptError as exc:
        print(f"castopt: error: {exc}", file=sys.stderr)
        return 1
    exit_code = 0
    if isinstance(result, tuple):
        result, exit_code = result
    if result is not None:
        if args.json:
            print(json.dumps(_to_jsonable(result), indent=2))
        else:
            print(format_text(_to_jsonable(result)))
    return exit_code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
