"""DAVIDE table build, 1 vs 2 workers, on a process pool and on a dask scheduler with worker
processes (issue 15: >= 1.7 x on >= 500 points on a quiet machine).

The DAVIDE spec (``lut/davide.toml``) on a 50 x 10 grid (500 points) in 20 batches of 25, each
configuration built twice, interleaved (``--quick``: once); the fastest build of each is
reported. The same as ``bench/bench_lut.py --scaling --spec davide --set grid.distance.num=50
--set grid.height.num=10 --set table.batch_size=25 --repeat 2``; writes
``bench/results/lut_scaling.md`` / ``.json``.
"""

from __future__ import annotations

from bench_lut import main_scaling

ARGS = ["--scaling", "--spec", "davide", "--set", "grid.distance.num=50", "--set",
        "grid.height.num=10", "--set", "table.batch_size=25"]


def main(quick: bool = False) -> None:
    """Run the DAVIDE scaling builds and write ``lut_scaling``."""
    main_scaling([*ARGS, "--repeat", "1" if quick else "2"])


if __name__ == "__main__":  # pragma: no cover
    from _common import run_main

    run_main(main, __doc__)
