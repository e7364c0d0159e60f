"""The success columns of the benchmark tables are counted from per-solve statuses.

Each benchmark's row builder gets a tiny input with one injected failure; the successes cell must
drop by one (a column hard-coded to the number of solves would not).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import bench_davide  # noqa: E402
import bench_lut  # noqa: E402
import bench_one_cable  # noqa: E402
import bench_online  # noqa: E402
import bench_planar_steering  # noqa: E402


def _ways(labels, n, failed_label, failed_index):
    ways = {}
    for i, label in enumerate(labels):
        ok = [True] * n
        if label == failed_label:
            ok[failed_index] = False
        ways[label] = {"seconds": [1e-3 * (i + 1 + 0.1 * k) for k in range(n)], "ok": ok}
    return ways


@pytest.mark.parametrize("module, labels", [
    (bench_one_cable, [bench_one_cable.CASTOPT, bench_one_cable.CASTOPT_WARM,
                       *bench_one_cable.BASELINES, bench_one_cable.PIPELINE]),
    (bench_planar_steering, [bench_planar_steering.CORE, bench_planar_steering.CORE_WARM,
                             bench_planar_steering.FULL, bench_planar_steering.KERNEL,
                             *bench_planar_steering.BASELINES]),
    (bench_davide, ["castopt warm chain", "expert primal-dual", "rockit to_function"]),
])
def test_nlp_benchmark_success_columns_count_statuses(module, labels):
    n = 4
    for failed in labels:
        rows = module.way_rows(_ways(labels, n, failed, 2), labels[0])
        by_label = {r[0]: r for r in rows}
        for label in labels:
            assert by_label[label][1] == n
            assert by_label[label][2] == (n - 1 if label == failed else n), (failed, label)


def test_strongest_baseline_skips_one_that_failed():
    labels = list(bench_planar_steering.BASELINES)
    ways = _ways(labels, 3, labels[0], 1)  # labels[0] is the fastest but failed once
    assert bench_planar_steering.strongest(ways, labels) == labels[1]
    ways[labels[0]]["ok"][1] = True
    assert bench_planar_steering.strongest(ways, labels) == labels[0]


def test_online_rows_count_resolve_statuses_and_converged_steps():
    d = {"median": 5.0, "p99": 9.0, "max": 10.0}
    resolves = {bench_online.WARM: {"ok": [True, False, True]},
                bench_online.COLD: {"ok": [True, True, True]},
                bench_online.CTRL: {"ok": [False, False, True]}}
    d_res = {k: dict(d) for k in resolves}
    rows = bench_online.resolve_rows(d, d, d, d, d, d_res, resolves, bench_online.COLD, 100, 3,
                                     2, 0.032)
    by_label = {r[0]: r for r in rows}
    assert by_label[bench_online.WARM][3] == 2
    assert by_label[bench_online.COLD][3] == 3
    assert by_label[bench_online.CTRL][3] == 1
    assert by_label["variational step, from Python"][3] == 2


def test_lut_scaling_rows_count_table_statuses():
    import numpy as np

    from castopt.lut.schema import STATUS_CODE, SUCCESS_CODE

    failed = STATUS_CODE["numerical_error"]
    runs = {}
    for i, key in enumerate((("pool", 1), ("pool", 2), ("dask", 1), ("dask", 2))):
        status = np.full(12, SUCCESS_CODE, dtype=np.int64)
        status[: i % 3] = failed  # 0, 1, 2, 0 failed points
        runs[key] = {"seconds": 10.0 / key[1], "status": status, "executor": key[0],
                     "load_before": 0.1, "load_after": 0.2, "same_as_pool_1": i != 3}
    rows, figures = bench_lut.scaling_rows(runs, "one_cable", 6)
    cells = [r[2] for r in rows if "successful points" in r[1]]
    assert cells == ["12 / 12", "11 / 12", "10 / 12", "12 / 12"]
    assert figures["pool"]["successes"] == {"1_worker": 12, "2_workers": 11}
    assert figures["dask"]["speedup_2_over_1"]["value"] == 2.0
    assert [r[4] for r in rows if "successful points" in r[1]] == ["yes", "yes", "yes", "NO"]
