"""Lookup-table builds on a real ``dask.distributed`` cluster: a scheduler and two workers, each
a separate process started from the command line on localhost (not a ``LocalCluster``).

The build runs through the CLI (``castopt lut build ... --dask-scheduler tcp://...``) on a small
numeric 1-cable table (24 points, IPOPT NLPs, 12 batches) and must equal the serial build to the
last bit, with batches solved by both workers. The fault case kills one worker with SIGKILL in
the middle of the build: its batches are rescheduled on the other worker and the table still
equals the serial build, with every point written once.

The processes are started by :class:`castopt.lut.cluster.DaskProcesses` and killed (by their
process groups) when the module ends, also when a test fails.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_lut_build import assert_same_table, set_args

from castopt.lut.build import batch_indices, build_table
from castopt.lut.cluster import DaskProcesses
from castopt.lut.journal import Journal
from castopt.lut.spec import load_spec
from castopt.lut.table import LookupTable, check_table

ROOT = Path(__file__).resolve().parent.parent
CASTOPT = [sys.executable, "-m", "castopt.cli"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

# numeric 1-cable (IPOPT NLPs, warm starts within batches): 4 x 6 points in 12 batches of 2
TABLE = {"options.method": "numeric", "grid.x0.start": "0.6", "grid.x0.stop": "1.2",
         "grid.x0.num": "4", "grid.v0.start": "-0.3", "grid.v0.stop": "0.3",
         "grid.v0.num": "6", "table.batch_size": "2", "options.samples": "11",
         "solver.max_crossings": "2", "solver.N": "24"}


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    """The table built in this process, one point after the other."""
    path = tmp_path_factory.mktemp("serial") / "serial.h5"
    build_table(load_spec("one_cable", TABLE), path, workers=0, progress=False)
    return path


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and the workers ``w0`` and ``w1`` as separate processes; killed at the end."""
    procs = DaskProcesses(tmp_path_factory.mktemp("dask"), env=ENV)
    try:
        address = procs.start(2)
        pids = procs.worker_pids(2)
        assert sorted(pids) == ["w0", "w1"]
        assert {pids[n] for n in pids} == {procs.procs[n].pid for n in ("w0", "w1")}
        yield procs, address, pids
    finally:
        procs.close()
    assert all(p.poll() is not None for p in procs.procs.values())


def _cli_build(address: str, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*CASTOPT, "lut", "build", "one_cable", "--out", str(out), "--dask-scheduler", address,
         "--quiet", "--json", *set_args(TABLE)],
        env=ENV, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)


def _watch(proc: subprocess.Popen, out: Path, on_batches: int | None = None,
           action=None, timeout: float = 120.0) -> tuple[dict, set[int], int]:
    """Wait for the CLI build; the worker pids seen in its journal batches meanwhile, and how
    many batches were in the journal when ``action`` ran (after ``on_batches`` of them)."""
    journal = Journal(out)
    seen: dict[int, int] = {}
    at_action = -1
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None:
            assert time.monotonic() < deadline, "the build did not finish"
            if journal.dir.is_dir():
                for path in journal.dir.glob("batch_*.npz"):
                    if path.name not in seen:
                        try:
                            with np.load(path) as data:
                                seen[path.name] = int(data["pid"])
                        except (OSError, ValueError, KeyError):
                            pass  # gone (the build finished) or being replaced
            if action is not None and at_action < 0 and len(seen) >= on_batches:
                at_action = len(seen)
                action()
            time.sleep(0.02)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stderr
    return json.loads(stdout), set(seen.values()), at_action


def test_build_on_separate_scheduler_and_worker_processes_equals_serial(cluster, serial,
                                                                        tmp_path):
    procs, address, pids = cluster
    assert address.startswith("tcp://127.0.0.1:")
    out = tmp_path / "dask.h5"
    report, seen, _ = _watch(_cli_build(address, out), out)
    spec = load_spec("one_cable", TABLE)
    assert report["executor"] == f"dask scheduler {address}"
    assert report["complete"] and report["n_done"] == spec.n_points == 24
    assert report["solved_points"] == spec.n_points
    assert report["n_failed"] == 0
    assert_same_table(serial, out)
    assert check_table(out)["ok"]
    # the batches were solved in the worker processes, by both of them
    assert seen <= set(pids.values())
    assert seen == set(pids.values()), f"batches seen from pids {seen}, workers {pids}"
    assert all(procs.procs[n].poll() is None for n in pids)  # the cluster outlives the build


def test_a_worker_killed_mid_build_loses_no_point(cluster, serial, tmp_path):
    procs, address, pids = cluster
    out = tmp_path / "killed.h5"
    victim = procs.procs["w0"]
    spec = load_spec("one_cable", TABLE)
    n_batches = len(batch_indices(spec))

    def kill() -> None:
        os.kill(victim.pid, signal.SIGKILL)

    report, seen, at_kill = _watch(_cli_build(address, out), out, on_batches=2, action=kill)
    assert victim.wait(timeout=10) == -signal.SIGKILL
    assert 2 <= at_kill < n_batches  # killed while batches were still being solved
    assert pids["w1"] in seen
    # every point written once: the writer refuses to complete on a count that disagrees with
    # the done marks, and the report counts each batch as it is written
    assert report["complete"] and report["n_done"] == report["solved_points"] == spec.n_points
    assert report["n_failed"] == 0
    assert not Journal(out).dir.exists()
    assert_same_table(serial, out)
    table = LookupTable.load(out, expect=spec)
    assert table.valid.all()
    assert check_table(out)["ok"]


def test_dask_processes_validate_before_starting_anything(tmp_path):
    from castopt.errors import ParameterError

    with pytest.raises(ParameterError, match="idle_timeout"):
        DaskProcesses(tmp_path, idle_timeout=0.0)
    procs = DaskProcesses(tmp_path)
    with pytest.raises(ParameterError, match=r"workers.*\[1, 64\]"):
        procs.start(0)
    with pytest.raises(RuntimeError, match="scheduler before"):
        procs.start_worker("w0")
    assert procs.procs == {}
    procs.close()
