"""The human-readable output of the commands: ``key [unit]: value`` lines and small tables.

A command's ``text(result, verbose)`` function (set as ``text`` on its parser, see
:mod:`castopt.cli`) turns its JSON result into a compact dict whose keys carry their units
(``tf [s]``, ``miss [mm]``); ``verbose`` (``-v``) adds the details. :func:`render` prints that
dict. The JSON output (``--json``) is the command's result itself, with its own keys.

Numbers are printed with :data:`DIGITS` significant digits (``--json`` has them all); a missing
or non-finite value (``null`` in JSON) as ``-``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

#: Significant digits of the printed numbers.
DIGITS = 6
#: What a missing (None) or non-finite value prints as.
MISSING = "-"


class Table(NamedTuple):
    """Rows under column headers (each header with its unit, e.g. ``"tf [s]"``)."""

    headers: tuple[str, ...]
    rows: list[tuple[Any, ...]]


def fmt(value: Any) -> str:
    """One value as text: numbers to :data:`DIGITS` digits, lists comma-separated."""
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{DIGITS}g}" if math.isfinite(value) else MISSING
    if isinstance(value, list | tuple):
        return ", ".join(fmt(v) for v in value) if value else "none"
    return str(value)


def scaled(value: Any, factor: float) -> Any:
    """``value * factor`` for a number (e.g. metres to millimetres), elementwise for a list;
    None stays None."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, list | tuple):
        return [scaled(v, factor) for v in value]
    return float(value) * factor


def render(result: dict[str, Any], indent: int = 0) -> str:
    """``key: value`` lines of ``result`` (nested dicts indented; a :class:`Table` as aligned
    columns; a multi-line string as an indented block; a list of dicts as blocks)."""
    lines: list[str] = []
    pad = "  " * indent
    for key, value in result.items():
        if isinstance(value, Table):
            lines.append(f"{pad}{key}:")
            lines.extend(f"{pad}  {row}" for row in _columns(value))
        elif isinstance(value, dict):
            lines.append(f"{pad}{key}:")
            lines.append(render(value, indent + 1))
        elif isinstance(value, list | tuple) and value and isinstance(value[0], dict):
            lines.append(f"{pad}{key}:")
            for item in value:
                lines.append(render(item, indent + 1))
                lines.append("")
        elif isinstance(value, str) and "\n" in value:
            lines.append(f"{pad}{key}:")
            lines.extend(f"{pad}  {line}" for line in value.splitlines())
        else:
            lines.append(f"{pad}{key}: {fmt(value)}")
    return "\n".join(lines)


def _columns(table: Table) -> Iterable[str]:
    cells = [list(table.headers)] + [[fmt(v) for v in row] for row in table.rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(table.headers))]
    for row in cells:
        yield "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()


def written(result: dict[str, Any], out: dict[str, Any]) -> None:
    """Copy the files a command wrote (``written`` of its result) into ``out``."""
    if result.get("written"):
        out["written"] = result["written"]


def first(items: Sequence[Any], n: int = 5) -> tuple[list[Any], str]:
    """The first ``n`` of ``items`` and a note of how many more there are (``""`` if none)."""
    rest = len(items) - n
    return list(items[:n]), (f" (first {n} of {len(items)})" if rest > 0 else "")
