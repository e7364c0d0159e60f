"""Run every benchmark (``bench/bench_*.py``) or the ones named on the command line.

Usage: ``python bench/run.py [--quick] [NAME ...]``. Each benchmark module has ``main(quick: bool)``
and writes ``bench/results/<name>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    """Run the benchmarks; return non-zero if any failed."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("names", nargs="*", help="benchmark names (default: all)")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    names = args.names or sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    failed = []
    for name in names:
        t0 = time.perf_counter()
        print(f"== bench {name}", flush=True)
        try:
            importlib.import_module(f"bench_{name}").main(quick=args.quick)
        except Exception as exc:  # report and go on with the other benchmarks
            print(f"!! bench {name} failed: {exc!r}", file=sys.stderr)
            failed.append(name)
        print(f"   {name}: {time.perf_counter() - t0:.1f} s", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
