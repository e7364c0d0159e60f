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


def count_successes(flags: Sequence[bool]) -> int:
    """How many solves succeeded: the ``True`` entries of per-solve success flags."""
    return int(sum(1 for f in flags if bool(f)))


def way_rows(ways: dict[str, dict[str, Sequence[Any]]], reference: str,
             scale: float = 1e3) -> list[list[Any]]:
    """Table rows ``[way, solves, successes, median, p90, mean, median / reference median]``.

    Parameters
    ----------
    ways
        ``{label: {"seconds": [...], "ok": [...]}}``: one wall time and one success flag per
        solve (the success count is counted from the flags, never assumed).
    reference
        The label whose median is the denominator of the last column.
    scale
        Factor from seconds to the table's unit (1e3: milliseconds).
    """
    ref = statistics.median(ways[reference]["seconds"])
    rows = []
    for label, w in ways.items():
        d = distribution(w["seconds"])
        rows.append([label, len(w["ok"]), count_successes(w["ok"]), d["median"] * scale,
                     d["p90"] * scale, d["mean"] * scale, d["median"] / ref])
    return rows


def strongest(ways: dict[str, dict[str, Sequence[Any]]], baselines: Sequence[str]) -> str:
    """The baseline with the smallest median time among those that solved every instance
    (among all of ``baselines`` when none did)."""
    full = [b for b in baselines if count_successes(ways[b]["ok"]) == len(ways[b]["ok"])]
    pool = full or list(baselines)
    return min(pool, key=lambda b: statistics.median(ways[b]["seconds"]))


def load_note() -> str:
    """The load average now, for the notes (the machine may be shared)."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "load average unknown"
    return (f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min) on "
            f"{os.cpu_count()} cores")


def run_main(main: Callable[..., Any], doc: str | None, quick: bool = True) -> None:
    """The ``__main__`` of a benchmark: ``--help`` prints its description and exits (it does not
    run the benchmark and overwrite its results), ``--quick`` where the benchmark has it, any
    other argument is an error."""
    import argparse

    parser = argparse.ArgumentParser(description=(doc or "").strip().split("\n\n")[0])
    if quick:
        parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    main(quick=args.quick) if quick else main()
