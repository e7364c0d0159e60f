"""Shared helpers for benchmarks: timing distributions and result files.

Every benchmark writes ``bench/results/<name>.md`` (a table) and ``bench/results/<name>.json``
(the same figures, named, with units and the machine they ran on).
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, Any]:
    """Facts about the machine the benchmark ran on."""
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import casadi
    import numpy

    info["casadi"] = casadi.__version__
    info["numpy"] = numpy.__version__
    return info


def distribution(samples: Sequence[float]) -> dict[str, float]:
    """Median, p10, p90, p99, min, mean of a sample (same unit as the input)."""
    s = sorted(samples)
    n = len(s)

    def q(p: float) -> float:
        return s[min(n - 1, int(round(p * (n - 1))))]

    return {
        "n": n,
        "min": s[0],
        "p10": q(0.10),
        "median": statistics.median(s),
        "mean": statistics.fmean(s),
        "p90": q(0.90),
        "p99": q(0.99),
        "max": s[-1],
    }


def time_calls(fn: Callable[[], Any], repeat: int) -> list[float]:
    """Wall time of ``repeat`` calls of ``fn`` in seconds (one sample per call)."""
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def write_results(
    name: str,
    title: str,
    columns: Sequence[str],
    rows: Sequence[Sequence[Any]],
    figures: dict[str, Any],
    notes: str = "",
    command: str | None = None,
) -> tuple[Path, Path]:
    """Write the markdown table and the JSON file of one benchmark.

    Parameters
    ----------
    name
        File stem under ``bench/results``.
    title, columns, rows
        The markdown table.
    figures
        The same figures as named values, each ideally ``{"value": …, "unit": …}``.
    notes
        Free text under the table (what was compared, how).
    command
        The command that regenerates the file (defaults to this process's command line).
    """
    RESULTS.mkdir(parents=True, exist_ok=True)
    command = command or " ".join(shlex.quote(a) for a in sys.argv)
    mach = machine()

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = [f"# {title}", "", f"Command: `{command}`", ""]
    lines.append("| " + " | ".join(columns) + " |")
    lines.append("|" + "---|" * len(columns))
    for row in rows:
        lines.append("| " + " | ".join(fmt(v) for v in row) + " |")
    lines += ["", notes.strip(), "", "Machine: " + ", ".join(f"{k}={v}" for k, v in mach.items()),
              "", f"Written: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}", ""]
    md = RESULTS / f"{name}.md"
    md.write_text("\n".join(lines))
    js = RESULTS / f"{name}.json"
    js.write_text(json.dumps({"name": name, "title": title, "command": command,
                              "machine": mach, "figures": figures,
                              "table": {"columns": list(columns),
                                        "rows": [list(r) for r in rows]}},
                             indent=2, default=str) + "\n")
    return md, js
