"""Progress bars of the long commands, on stderr.

When a bar is shown (see :func:`enabled`): stderr is a terminal, or ``CASTOPT_PROGRESS=1`` asks
for it on any stderr (a log file, CI, tests); never with ``--quiet`` (or its old spelling
``--no-progress``), with ``CASTOPT_PROGRESS=0``, or with ``-v`` (IPOPT's log then takes its place
on stderr; a bar would be broken up by it). ``--json`` keeps the bar: it is on stderr, the JSON
on stdout. A bar appears only once its work has lasted :data:`DELAY` seconds, so quick commands
print nothing, and it is cleared when the work ends (the result says how long it took).

Work with countable steps (solves, figures, claims) uses :func:`bar` with a ``total``; work
without (one simulation) uses :func:`bar` without one, which shows the elapsed time. Either way
a background thread redraws the bar every :data:`REFRESH` seconds, so the elapsed time runs on
while one long step computes.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from typing import Any

#: Seconds of work before a bar appears.
DELAY = 1.0
#: Seconds between redraws of a bar (at most one per step, and one per this interval while a
#: step computes).
REFRESH = 0.5
#: Environment variable overriding the terminal test: ``1`` shows bars on any stderr, ``0``
#: never.
ENV = "CASTOPT_PROGRESS"


def enabled(args: argparse.Namespace, stream: Any = None) -> bool:
    """True when the command of ``args`` shows progress bars on ``stream`` (default stderr)."""
    if getattr(args, "quiet", False) or getattr(args, "verbose", 0):
        return False
    forced = os.environ.get(ENV, "").strip()
    if forced in ("0", "1"):
        return forced == "1"
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class Bar:
    """A tqdm bar on stderr that keeps redrawing itself while a step computes.

    Use as a context manager (``with bar(args, "sweep", total=10) as b: ... b.step()``); when
    progress is off every method does nothing.
    """

    def __init__(self, show: bool, desc: str, total: int | None = None,
                 unit: str = "step") -> None:
        from tqdm import tqdm

        fmt = None if total is not None else "{desc}: {elapsed}{postfix}"
        self._tqdm = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not show,
                          leave=False, dynamic_ncols=True, mininterval=REFRESH, miniters=0,
                          delay=DELAY, bar_format=fmt)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if show:
            self._thread = threading.Thread(target=self._redraw, name="castopt-progress",
                                            daemon=True)
            self._thread.start()

    @property
    def shown(self) -> bool:
        """True when this bar draws anything."""
        return not self._tqdm.disable

    @property
    def n(self) -> int:
        """Steps done so far."""
        return int(self._tqdm.n)

    def _redraw(self) -> None:
        # update(0) redraws as a step would (after DELAY, at most every REFRESH s; miniters=0
        # lets it through without a step), so tqdm knows the bar is on screen and clears it
        while not self._stop.wait(max(REFRESH, 0.05)):
            try:
                self._tqdm.update(0)
            except (OSError, ValueError):  # stderr closed or its reader gone: the command's
                return  # own next write reports it (see castopt.cli)

    def step(self, n: int = 1, note: str | None = None) -> None:
        """``n`` more steps done; ``note`` (e.g. the stage or the best value so far) is shown
        after the bar."""
        if note is not None:
            self._tqdm.set_postfix_str(note, refresh=False)
        self._tqdm.update(n)

    def note(self, text: str) -> None:
        """Show ``text`` after the bar (the current stage)."""
        self._tqdm.set_postfix_str(text, refresh=False)

    def advance_to(self, n: int, note: str | None = None) -> None:
        """Set the count to ``n`` (a stage ended with fewer steps than planned)."""
        if n > self._tqdm.n:
            self.step(n - int(self._tqdm.n), note)
        elif note is not None:
            self.note(note)

    def describe(self, desc: str) -> None:
        """Change the label before the bar (the current item)."""
        self._tqdm.set_description_str(desc, refresh=False)

    def close(self) -> None:
        """Stop redrawing and clear the bar."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._tqdm.close()

    def __enter__(self) -> Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(args: argparse.Namespace, desc: str, total: int | None = None,
        unit: str = "step") -> Bar:
    """A :class:`Bar` for the command of ``args``, shown when :func:`enabled` says so.

    Parameters
    ----------
    args
        The parsed command line (``quiet``, ``verbose``).
    desc
        Label before the bar (e.g. ``"davide_3d"``).
    total
        Number of steps, or None for work without countable steps (the bar shows the elapsed
        time only).
    unit
        Name of a step (``"solve"``, ``"figure"``).
    """
    return Bar(enabled(args), desc, total, unit)
