"""Run the reproduction: figures, claims, report."""

from __future__ import annotations

import importlib
import json
import shlex
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import castopt
from castopt.reproduce.claim import Claim


@dataclass
class ReproductionReport:
    """What :func:`run` produced."""

    out: str
    quick: bool
    claims: list[Claim]
    figures: dict[str, dict[str, Any]]
    seconds: float
    command: str

    @property
    def completed(self) -> bool:
        """True when every figure was written and every claim evaluated (agreeing or not)."""
        return all("path" in f for f in self.figures.values()) and all(
            not c.ours.startswith("error") for c in self.claims)

    def claim_counts(self) -> dict[str, int]:
        """How many claims agree, disagree, are not comparable (n/a) or failed to evaluate."""
        failed = [c for c in self.claims if c.ours.startswith("error")]
        rest = [c for c in self.claims if c not in failed]
        return {"agree": sum(c.agree is True for c in rest),
                "disagree": sum(c.agree is False for c in rest),
                "not_comparable": sum(c.agree is None for c in rest),
                "not_evaluated": len(failed), "total": len(self.claims)}

    def summary(self) -> dict[str, Any]:
        """JSON-able summary."""
        return {"out": self.out, "quick": self.quick, "seconds": round(self.seconds, 2),
                "command": self.command, "completed": self.completed,
                "claims_count": self.claim_counts(),
                "figures": self.figures, "claims": [asdict(c) for c in self.claims]}


def _markdown(report: ReproductionReport) -> str:
    def cell(text: Any) -> str:
        return str(text).replace("|", "\\|").replace("\n", " ")

    mark = {True: "yes", False: "**no**", None: "n/a"}
    mode = " (quick mode: coarser grids, fewer trials)" if report.quick else ""
    lines = [
        "# castopt reproduction report",
        "",
        f"Made by `{report.command}` (castopt {castopt.__version__}) in "
        f"{report.seconds:.1f} s{mode}.",
        "The paper column quotes the paper; every other cell was computed by that run, and each "
        "verdict (agree) is derived from the measured numbers by the claim's judge "
        "(castopt/reproduce/claims.py).",
        "",
        f"Run completed: {report.completed}. Claims: {report.claim_counts()['agree']} agree, "
        f"{report.claim_counts()['disagree']} do not, {report.claim_counts()['not_comparable']} "
        f"not comparable, {report.claim_counts()['not_evaluated']} not evaluated "
        f"(of {report.claim_counts()['total']}).",
        "",
        "## Claims of the paper",
        "",
        "| claim | paper | ours | agree | why |",
        "|---|---|---|---|---|",
    ]
    for c in report.claims:
        lines.append(f"| {cell(c.name)} | {cell(c.paper)} | {cell(c.ours)} | {mark[c.agree]} | "
                     f"{cell(c.explanation)} |")
    lines += ["", "## Figures", "", "| figure | file | seconds |", "|---|---|---|"]
    for name, info in report.figures.items():
        where = f"[{Path(info['path']).name}]({Path(info['path']).name})" if "path" in info \
            else f"failed: {cell(info.get('error', ''))}"
        lines.append(f"| {name} | {where} | {info.get('seconds', 0):.1f} |")
    lines += ["", "Each PNG has a JSON sidecar with the command and parameters that made it.", ""]
    return "\n".join(lines)


def _figure_names() -> list[str]:
    from castopt.figures import available

    return available()


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float (and NumPy scalar or array) made JSON-strict:
    NaN and infinities become None (``null``), as in the command line's ``--json``."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        return strict(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def run(out: str | Path = "out", quick: bool = False,
        progress: Callable[[str], None] | None = None,
        command: str | None = None) -> ReproductionReport:
    """Draw every figure, evaluate every claim, write ``REPORT.md`` and ``summary.json``.

    Parameters
    ----------
    out
        Output folder (created).
    quick
        Coarser grids and fewer trials (the ``make demo`` setting, under 5 minutes).
    progress
        Called with a line of text as each step starts (e.g. ``print``).
    command
        The command line recorded in the report (default: this process's ``sys.argv``).
    """
    from castopt.figures.save import save_figure
    from castopt.reproduce import claims as claims_module

    say = progress or (lambda _line: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    command = command or " ".join(shlex.quote(a) for a in sys.argv) or "castopt reproduce"
    figures: dict[str, dict[str, Any]] = {}
    for name in _figure_names():
        say(f"figure {name}")
        t0 = time.perf_counter()
        try:
            fig = importlib.import_module(f"castopt.figures.{name}").make(quick=quick)
            path = save_figure(fig, out / f"{name}.png", name=name, quick=quick)
            figures[name] = {"path": str(path), "seconds": time.perf_counter() - t0}
        except Exception as exc:  # report the failure in the report, keep going
            figures[name] = {"error": f"{type(exc).__name__}: {exc}",
                             "traceback": traceback.format_exc(limit=4),
                             "seconds": time.perf_counter() - t0}
    results: list[Claim] = []
    for check in claims_module.CLAIMS:
        say(f"claim {check.__name__}")
        t0 = time.perf_counter()
        try:
            claim = check(quick=quick)
        except Exception as exc:
            claim = Claim(check.__doc__.strip().splitlines()[0] if check.__doc__ else
                          check.__name__, "", f"error: {type(exc).__name__}: {exc}", None,
                          traceback.format_exc(limit=3))
        claim.seconds = time.perf_counter() - t0
        results.append(claim)
    report = ReproductionReport(str(out), quick, results, figures,
                                time.perf_counter() - t_start, command)
    (out / "REPORT.md").write_text(_markdown(report))
    (out / "summary.json").write_text(json.dumps(strict(report.summary()), indent=2,
                                                 allow_nan=False, default=str) + "\n")
    return report
