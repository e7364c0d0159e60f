"""What a command writes while it runs: stdout kept for the result, IPOPT's log with ``-v``.

:func:`solver_output` wraps every command (see :mod:`castopt.cli`):

* anything written to ``sys.stdout`` while the command runs goes to stderr, so stdout carries
  the result only (``--json`` output stays strict JSON whatever a solver prints);
* with ``-v`` every IPOPT solver the command creates in this process gets ``print_level``
  :func:`print_level` (5 for ``-v``, one more per further ``v``, at most 12): IPOPT's
  iteration log, on stderr. CasADi creates each of castopt's IPOPT solvers through
  ``casadi.nlpsol``, which is wrapped while the command runs; the problems' own IPOPT options,
  and the digests computed from them, are untouched. Solvers made before the command (none in
  a fresh process) and solves in worker processes (``lut build --workers N``,
  ``montecarlo --workers N``) keep their own print level.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from typing import Any

#: IPOPT's print level for ``-v``; each further ``v`` adds one, up to IPOPT's maximum.
VERBOSE_LEVEL, MAX_LEVEL = 5, 12


def print_level(verbose: int) -> int | None:
    """IPOPT ``print_level`` for ``verbose`` counts of ``-v`` (None: leave it as it is)."""
    if not verbose:
        return None
    return min(MAX_LEVEL, VERBOSE_LEVEL + int(verbose) - 1)


@contextlib.contextmanager
def ipopt_print_level(level: int | None) -> Iterator[None]:
    """While active, every IPOPT solver created by ``casadi.nlpsol`` gets ``print_level``
    ``level`` (None: no change)."""
    if level is None:
        yield
        return
    import casadi

    original = casadi.nlpsol

    def nlpsol(*args: Any, **kwargs: Any) -> Any:
        args = list(args)
        if len(args) >= 2 and args[1] == "ipopt":
            if len(args) >= 4:
                args[3] = _louder(args[3], level)
            else:
                kwargs["opts"] = _louder(kwargs.get("opts", {}), level)
        return original(*args, **kwargs)

    casadi.nlpsol = nlpsol
    try:
        yield
    finally:
        casadi.nlpsol = original


def _louder(opts: dict[str, Any], level: int) -> dict[str, Any]:
    out = dict(opts)
    out["ipopt.print_level"] = max(level, int(out.get("ipopt.print_level", 0)))
    return out


@contextlib.contextmanager
def solver_output(args: argparse.Namespace) -> Iterator[None]:
    """Run a command with stdout sent to stderr and IPOPT as loud as ``args.verbose`` asks."""
    with contextlib.redirect_stdout(sys.stderr), \
            ipopt_print_level(print_level(getattr(args, "verbose", 0))):
        yield
