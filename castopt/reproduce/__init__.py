"""End-to-end reproduction of the paper: every figure and a report of claims against results.

:func:`run` draws every figure of :mod:`castopt.figures` and evaluates every claim of
:mod:`castopt.reproduce.claims`, writing ``REPORT.md`` and ``summary.json`` into the output folder.
Every number in the report comes from the run that wrote it.
"""

from castopt.reproduce.run import Claim, ReproductionReport, run

__all__ = ["Claim", "ReproductionReport", "run"]
