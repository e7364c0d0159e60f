"""Build a lookup table: split the grid into batches, solve them on an executor, write one file.

* **Batches** are fixed by the spec: the grid is traversed in serpentine order (the last axis
  reversed on every other line, so consecutive points are neighbours) and cut into runs of
  ``batch_size`` points. Inside a batch each point warm-starts from the previous successful one;
  no warm start crosses a batch boundary. A point's result therefore depends only on the spec —
  not on the executor, the number of workers, the order in which batches finish, or on how often
  the build was interrupted.
* **Executors**: in-process (``workers=0``), a local process pool (``workers=N``), or a
  ``dask.distributed`` cluster (``dask_scheduler=ADDRESS`` or ``dask_local=N`` for a
  ``LocalCluster`` of N worker processes on loopback). A task carries the spec as JSON text and
  a batch number; each worker process builds its adapter worker (and NLPs) once and keeps it.
* **One writer**: the calling process receives every batch, records it in the journal
  (:mod:`castopt.lut.journal`, atomic), then writes its rows into the HDF5 file and flushes.
  The file's ``complete`` attribute is 0 until every batch is written; only then is it set to 1
  and the journal removed. ``resume=True`` rebuilds the file from the journal and solves what is
  missing; the result equals an uninterrupted build (``solve_time`` aside).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shlex
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from castopt.errors import ParameterError, TableError
from castopt.lut.journal import Journal
from castopt.lut.schema import (
    STATUS_NAMES,
    SUCCESS_CODE,
    attr_dict,
    create,
    versions,
)
from castopt.lut.spec import BuildSpec


# ---------------------------------------------------------------------- batches
def traversal_order(shape: Sequence[int]) -> np.ndarray:
    """Flat (C-order) indices of the grid in serpentine order along the last axis."""
    shape = tuple(int(s) for s in shape)
    n = int(np.prod(shape))
    idx = np.arange(n).reshape(-1, shape[-1])
    idx[1::2] = idx[1::2, ::-1]
    return idx.reshape(-1)


def batch_indices(spec: BuildSpec) -> list[np.ndarray]:
    """The flat grid indices of every batch, in batch order."""
    order = traversal_order(spec.grid_shape)
    b = spec.batch_size
    return [order[i:i + b] for i in range(0, order.size, b)]


def grid_points(spec: BuildSpec, indices: np.ndarray) -> np.ndarray:
    """Grid coordinates ``(k, d)`` of flat indices."""
    subs = np.unravel_index(np.asarray(indices), spec.grid_shape)
    return np.stack([np.asarray(a.values)[s] for a, s in zip(spec.axes, subs, strict=True)],
                    axis=1)


# ---------------------------------------------------------------------- worker side
_LOCAL = threading.local()


def _worker_for(spec_json: str) -> tuple[BuildSpec, Any]:
    cache = getattr(_LOCAL, "workers", None)
    if cache is None:
        cache = _LOCAL.workers = {}
    key = hashlib.sha256(spec_json.encode()).hexdigest()
    if key not in cache:
        spec = BuildSpec.from_json(spec_json)
        cache[key] = (spec, spec.table_adapter.make_worker())
    return cache[key]


def run_batch(spec_json: str, batch_id: int, warm_start: bool = True) -> dict[str, np.ndarray]:
    """Solve one batch (runs in a worker process). Plain data in, numpy arrays out.

    The first call in a process builds the adapter's worker (its NLPs); later calls reuse it.
    """
    spec, worker = _worker_for(spec_json)
    idx = batch_indices(spec)[batch_id]
    res = worker.solve_batch(grid_points(spec, idx), idx, warm_start=warm_start)
    res["batch"] = np.asarray(batch_id, dtype=np.int64)
    res["pid"] = np.asarray(os.getpid(), dtype=np.int64)
    return res


# ---------------------------------------------------------------------- executors
class Executor:
    """Runs batches and yields their results as they finish."""

    label = "executor"

    def run(self, spec_json: str, batch_ids: Sequence[int]) -> Iterator[dict[str, np.ndarray]]:
        """Yield ``run_batch`` results for ``batch_ids`` (any order)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release resources."""


class InProcessExecutor(Executor):
    """Solve every batch in the calling process (``--workers 0``)."""

    label = "in-process"

    def run(self, spec_json: str, batch_ids: Sequence[int]) -> Iterator[dict[str, np.ndarray]]:
        for b in batch_ids:
            yield run_batch(spec_json, b)


def _exit_with_parent(parent_pid: int) -> None:
    """Pool-worker initializer: exit as soon as the building process is gone (e.g. SIGKILL).

    Without it a killed build leaves its workers solving their current batch for nothing.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.25)
        os._exit(1)

    threading.Thread(target=watch, name="castopt-lut-parent-watch", daemon=True).start()


class ProcessPoolExecutorBackend(Executor):
    """A local pool of ``workers`` processes (spawned; each builds its NLPs once)."""

    def __init__(self, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        self.label = f"process pool ({workers} workers)"
        self.pool = ProcessPoolExecutor(max_workers=workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_exit_with_parent, initargs=(os.getpid(),))

    def run(self, spec_json: str, batch_ids: Sequence[int]) -> Iterator[dict[str, np.ndarray]]:
        from concurrent.futures import as_completed

        futures = [self.pool.submit(run_batch, spec_json, b) for b in batch_ids]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """A ``dask.distributed`` cluster: an existing scheduler or a loopback ``LocalCluster``."""

    def __init__(self, scheduler: str | None = None, local_workers: int | None = None) -> None:
        import logging

        from distributed import Client, LocalCluster

        self.cluster = None
        if scheduler is not None:
            try:
                self.client = Client(scheduler, timeout="20s")
            except OSError as exc:
                raise ParameterError("--dask-scheduler", f"cannot reach {scheduler!r}: {exc}") \
                    from None
            self.label = f"dask scheduler {scheduler}"
        else:
            n = int(local_workers or 1)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address=None,
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.label = f"dask LocalCluster ({n} worker processes, loopback)"

    def run(self, spec_json: str, batch_ids: Sequence[int]) -> Iterator[dict[str, np.ndarray]]:
        from distributed import as_completed

        tag = hashlib.sha256(spec_json.encode()).hexdigest()[:12]
        futures = [self.client.submit(run_batch, spec_json, b, pure=False,
                                      key=f"castopt-lut-{tag}-{b}-{time.time_ns()}")
                   for b in batch_ids]
        try:
            for fut in as_completed(futures):
                res = fut.result()
                fut.release()
                yield res
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(workers: int = 1, dask_scheduler: str | None = None,
                  dask_local: int | None = None) -> Executor:
    """Pick the executor from the CLI options.

    Raises
    ------
    ParameterError
        Both Dask options, or a worker count out of range.
    """
    if dask_scheduler is not None and dask_local is not None:
        raise ParameterError("--dask-scheduler", "give either --dask-scheduler or --dask-local")
    if dask_scheduler is not None:
        return DaskExecutor(scheduler=dask_scheduler)
    if dask_local is not None:
        if not 1 <= dask_local <= 256:
            raise ParameterError("--dask-local", f"{dask_local} is out of range, expected [1, 256]")
        return DaskExecutor(local_workers=dask_local)
    if not 0 <= workers <= 256:
        raise ParameterError("--workers", f"{workers} is out of range, expected [0, 256]")
    return InProcessExecutor() if workers == 0 else ProcessPoolExecutorBackend(workers)


# ---------------------------------------------------------------------- writer
class TableWriter:
    """The one writer: batch rows into the HDF5 file, flushed after every batch."""

    def __init__(self, spec: BuildSpec, path: Path, meta: dict[str, Any]) -> None:
        ad = spec.table_adapter
        self.spec = spec
        self.fields = ad.fields()
        self.n_batches = len(batch_indices(spec))
        pf = spec.problem_file
        attrs: dict[str, Any] = {
            "adapter": spec.adapter,
            "adapter_version": ad.version,
            "problem": pf.name,
            "problem_kind": pf.kind,
            "digest": spec.digest(),
            "problem_digest": pf.digest(),
            "problem_canonical": pf.canonical(),
            "spec": spec.to_json(),
            "spec_name": spec.name,
            "description": spec.description,
            **versions(),
            "created": meta["created"],
            "command": meta["command"],
            "resumed_by": json.dumps(meta.get("resumed_by", [])),
        }
        for key, value in ad.attributes().items():
            attrs[f"adapter_{key}"] = value
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            path.unlink()
        self.f = create(path, axes=spec.axes, fields=self.fields, attrs=attrs,
                        batch_size=spec.batch_size, n_batches=self.n_batches)
        self.n_done = 0
        self.n_failed = 0

    def write(self, res: dict[str, np.ndarray]) -> None:
        """Write one batch's rows, then its done marks, then flush."""
        order = np.argsort(res["index"])
        idx = res["index"][order]
        pts = self.f["points"]
        for spec in self.fields:
            pts[spec.name][idx] = res[spec.name][order]
        pts["status"][idx] = res["status"][order]
        pts["done"][idx] = 1
        self.f["batches/done"][int(res["batch"])] = 1
        self.n_done += idx.size
        self.n_failed += int(np.sum(res["status"] != SUCCESS_CODE))
        self.f.attrs["n_done"] = self.n_done
        self.f.attrs["n_failed"] = self.n_failed
        self.f.flush()

    def finish(self) -> None:
        """Mark the table complete (the last write of a build) and close it."""
        if self.n_done != self.spec.n_points:  # pragma: no cover - guarded by build_table
            raise TableError(f"cannot finish: {self.n_done} of {self.spec.n_points} points")
        self.f.attrs["complete"] = np.int8(1)
        self.f.flush()
        self.f.close()

    def close(self) -> None:
        """Close without marking complete."""
        try:
            self.f.close()
        except Exception:  # noqa: BLE001 - already closed or damaged
            pass


# ---------------------------------------------------------------------- build
@dataclass
class BuildReport:
    """What a build did."""

    out: str
    digest: str
    executor: str
    n_points: int
    n_done: int
    n_failed: int
    reused_points: int
    solved_points: int
    seconds: float
    failed: list[dict[str, Any]]
    complete: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary."""
        rate = self.solved_points / self.seconds if self.seconds > 0 else math.nan
        return {"out": self.out, "digest": self.digest, "executor": self.executor,
                "complete": self.complete, "n_points": self.n_points, "n_done": self.n_done,
                "n_failed": self.n_failed, "reused_points": self.reused_points,
                "solved_points": self.solved_points, "seconds": round(self.seconds, 3),
                "points_per_second": round(rate, 3), "failed": self.failed}


def default_command() -> str:
    """This process's command line, shell-quoted."""
    return " ".join(shlex.quote(a) for a in sys.argv)


def _table_state(path: Path) -> tuple[bool, str | None]:
    """(complete, digest) of an existing file, (False, None) when unreadable."""
    from castopt.lut.schema import open_file

    try:
        f = open_file(path)
    except TableError:
        return False, None
    try:
        a = attr_dict(f)
        return bool(int(a.get("complete", 0))), a.get("digest")
    finally:
        f.close()


def failed_points(spec: BuildSpec, status: np.ndarray, limit: int = 50) -> list[dict[str, Any]]:
    """``[{index, point, status}]`` of the failed points (at most ``limit``)."""
    bad = np.flatnonzero(status != SUCCESS_CODE)
    pts = grid_points(spec, bad[:limit]) if bad.size else np.zeros((0, len(spec.axes)))
    return [{"index": int(i), "point": {a.name: float(v) for a, v in zip(spec.axes, p,
                                                                          strict=True)},
             "status": STATUS_NAMES[int(status[i])]} for i, p in zip(bad[:limit], pts,
                                                                    strict=True)]


def build_table(
    spec: BuildSpec,
    out: str | Path,
    *,
    workers: int = 1,
    dask_scheduler: str | None = None,
    dask_local: int | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    command: str | None = None,
    executor: Executor | None = None,
) -> BuildReport:
    """Build (or finish) the table of ``spec`` at ``out``.

    Parameters
    ----------
    spec
        The build spec.
    out
        Output HDF5 file.
    workers, dask_scheduler, dask_local
        Executor choice (see :func:`make_executor`); ``executor`` overrides them.
    resume
        Finish an interrupted build of the same spec (refused for a different digest).
    force
        Start over even if ``out`` or its journal exists.
    progress
        Show a progress bar on stderr (done/total, failures, rate, ETA).
    command
        Command line recorded in the file (default: this process's).

    Raises
    ------
    TableError
        ``out`` exists (without ``force``/``resume``), or resuming a different spec.
    """
    out = Path(out)
    command = command or default_command()
    digest = spec.digest()
    journal = Journal(out)
    all_batches = batch_indices(spec)
    t0 = time.perf_counter()

    if not force:
        if resume:
            if not journal.exists():
                complete, old = _table_state(out) if out.exists() else (False, None)
                if complete and old == digest:
                    return _report_existing(spec, out, "none (already complete)", t0)
        elif journal.exists() or out.exists():
            complete, _ = _table_state(out) if out.exists() else (False, None)
            if complete and not journal.exists():
                raise TableError(f"{out} exists and is complete; pass --force to rebuild it")
            raise TableError(f"{out}: an interrupted build is here; pass --resume to finish it "
                             "or --force to start over")
    done: dict[int, dict[str, np.ndarray]] = {}
    if resume and not force and journal.exists():
        meta = journal.meta()
        if meta.get("digest") != digest:
            raise TableError(
                f"cannot resume {out}: the interrupted build is of digest "
                f"{str(meta.get('digest'))[:16]}…, this spec has {digest[:16]}… (the spec or "
                "the problem changed); run without --resume and with --force to start over")
        meta.setdefault("resumed_by", []).append(command)
        journal.update_meta(meta)
        done = {b: r for b, r in journal.batches().items() if 0 <= b < len(all_batches)}
    else:
        meta = {"digest": digest, "spec": spec.to_json(), "command": command,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "resumed_by": []}
        journal.start(meta)

    writer = TableWriter(spec, out, meta)
    todo = [b for b in range(len(all_batches)) if b not in done]
    ex = executor
    own_executor = ex is None
    try:
        for b in sorted(done):
            writer.write(done[b])
        reused = writer.n_done
        bar = _progress(progress, spec, writer)
        if todo:
            ex = ex or make_executor(workers, dask_scheduler, dask_local)
            for res in ex.run(spec.to_json(), todo):
                journal.write_batch(int(res["batch"]), res)
                writer.write(res)
                if bar is not None:
                    bar.update(int(res["index"].size))
                    bar.set_postfix(failed=writer.n_failed, refresh=False)
        if bar is not None:
            bar.close()
        status = writer.f["points/status"][...]
        writer.finish()
    except BaseException:
        writer.close()
        raise
    finally:
        if own_executor and ex is not None:
            ex.close()
    journal.remove()
    return BuildReport(str(out), digest, ex.label if ex is not None else "none", spec.n_points,
                       writer.n_done, writer.n_failed, reused, writer.n_done - reused,
                       time.perf_counter() - t0, failed_points(spec, status), True)


def _progress(enabled: bool, spec: BuildSpec, writer: TableWriter) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(total=spec.n_points, initial=writer.n_done, unit="pt", desc=f"lut {spec.name}",
               file=sys.stderr, dynamic_ncols=True, mininterval=0.5, smoothing=0.1)
    bar.set_postfix(failed=writer.n_failed)
    return bar


def _report_existing(spec: BuildSpec, out: Path, label: str, t0: float) -> BuildReport:
    from castopt.lut.schema import open_file

    with open_file(out) as f:
        status = f["points/status"][...]
    n_failed = int(np.sum(status != SUCCESS_CODE))
    return BuildReport(str(out), spec.digest(), label, spec.n_points, spec.n_points, n_failed,
                       spec.n_points, 0, time.perf_counter() - t0, failed_points(spec, status),
                       True)

