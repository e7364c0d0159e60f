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
* **One build per output**: a build holds the OS-level lock of ``out`` (:mod:`castopt.lut.lock`,
  ``<out>.lock``) from before it looks at ``out`` and its journal until the journal is removed.
  A second build of the same ``out`` — forced, resumed or plain, from this or another process —
  is refused at once with a :class:`~castopt.errors.TableError` naming the holder (pid, host,
  command); it touches nothing. The kernel drops the lock when the holder dies (SIGKILL
  included), so ``--resume`` after a kill is never blocked.
* **One writer**: the calling process receives every batch, records it in the journal
  (:mod:`castopt.lut.journal`, atomic), then writes its rows into the partial HDF5 file inside
  the journal (``<out>.journal/partial.h5``) and flushes. Once every batch is written (checked
  on the file's done marks, not on a counter) the partial file is marked ``complete = 1``,
  copied in one pass into a sealed file (``<out>.journal/final.h5``: item checksums and file
  seal, :mod:`castopt.lut.integrity`), which is loaded back with every check against the spec
  and moved onto ``out`` with ``os.replace`` (atomic); then the journal is removed. ``out`` is
  therefore never half-written: an interrupted or failed build — a ``force=True`` rebuild
  included — leaves the previous table intact.
* **Resume**: ``resume=True`` continues the journal of the same digest (an interrupted build,
  forced or not: ``castopt lut build SPEC --out FILE --resume`` with the same SPEC and ``--set``
  options), rebuilding the partial file from the journal and solving what is missing; the result
  equals an uninterrupted build (``solve_time`` aside). A journal batch file that is unreadable,
  of another batch or of another digest, or whose rows do not fit the spec is discarded with a
  warning (and listed in the report's ``discarded``) and its batch solved again. On a complete
  table of the same digest that passes every check it does nothing. Anything else (another
  digest, a damaged journal, a file that is not a castopt table) is refused with a
  :class:`~castopt.errors.TableError` and nothing is touched.
* **Validation first**: the output path and every executor option are checked before any file
  is touched or any point is solved.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shlex
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.errors import ParameterError, TableError
from castopt.lut.journal import Journal
from castopt.lut.lock import TableLock
from castopt.lut.schema import (
    STATUS_NAMES,
    SUCCESS_CODE,
    attr_dict,
    create,
    versions,
    write_items,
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


exit_with_parent = _exit_with_parent  # for other process pools of the project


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
            check_scheduler_address(scheduler)
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, ValueError, TypeError) as exc:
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


_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)"
                      r":(\d{1,5})/?")


def check_scheduler_address(address: Any) -> None:
    """Raise :class:`ParameterError` unless ``address`` looks like ``[tcp://]HOST:PORT``.

    Accepted schemes: ``tcp``, ``tls``, ``ws``, ``wss``, ``ucx`` (host and port required) and
    ``inproc://…``.
    """
    expected = "expected [tcp://]HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if not isinstance(address, str) or not address.strip():
        raise ParameterError("--dask-scheduler", f"empty address; {expected}")
    if address.startswith("inproc://") and len(address) > len("inproc://"):
        return
    m = _ADDRESS.fullmatch(address.strip())
    if m is None:
        raise ParameterError("--dask-scheduler", f"{address!r} is not a scheduler address; "
                             f"{expected}")
    if not 1 <= int(m.group(2)) <= 65535:
        raise ParameterError("--dask-scheduler", f"port {m.group(2)} of {address!r} is out of "
                             "range, expected [1, 65535]")


def _count(name: str, value: Any, lower: int, upper: int = 256) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, f"expected an integer in [{lower}, {upper}], got {value!r}")
    if not lower <= int(value) <= upper:
        raise ParameterError(name, f"{value} is out of range, expected [{lower}, {upper}]")
    return int(value)


def check_executor_options(workers: Any = 1, dask_scheduler: Any = None,
                           dask_local: Any = None) -> None:
    """Validate the executor options (nothing is started).

    Raises
    ------
    ParameterError
        Both Dask options; ``workers`` not in [0, 256]; ``dask_local`` not in [1, 256]; a
        scheduler address that is not ``[tcp://]HOST:PORT``.
    """
    if dask_scheduler is not None and dask_local is not None:
        raise ParameterError("--dask-scheduler", "give either --dask-scheduler or --dask-local")
    _count("--workers", workers, 0)
    if dask_local is not None:
        _count("--dask-local", dask_local, 1)
    if dask_scheduler is not None:
        check_scheduler_address(dask_scheduler)


def make_executor(workers: int = 1, dask_scheduler: str | None = None,
                  dask_local: int | None = None) -> Executor:
    """Pick the executor from the CLI options.

    Raises
    ------
    ParameterError
        See :func:`check_executor_options`; an unreachable scheduler.
    """
    check_executor_options(workers, dask_scheduler, dask_local)
    if dask_scheduler is not None:
        return DaskExecutor(scheduler=dask_scheduler)
    if dask_local is not None:
        return DaskExecutor(local_workers=dask_local)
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
        self.path = path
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
        """Mark the table complete (the last write of a build) and close it.

        Raises
        ------
        TableError
            A point or batch is not marked done in the file, or the counts disagree with the
            marks (the table is left incomplete).
        """
        done = self.f["points/done"][...]
        batches = self.f["batches/done"][...]
        status = self.f["points/status"][...]
        n_done = int(np.sum(done == 1))
        n_failed = int(np.sum((done == 1) & (status != SUCCESS_CODE)))
        if n_done != self.spec.n_points or not np.all(batches == 1) \
                or n_done != self.n_done or n_failed != self.n_failed:
            raise TableError(
                f"{self.path}: cannot mark the table complete: {n_done} of "
                f"{self.spec.n_points} points and {int(np.sum(batches == 1))} of "
                f"{batches.size} batches are marked done (written: {self.n_done} points)")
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
    discarded: list[dict[str, str]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary."""
        rate = self.solved_points / self.seconds if self.seconds > 0 else math.nan
        return {"out": self.out, "digest": self.digest, "executor": self.executor,
                "complete": self.complete, "n_points": self.n_points, "n_done": self.n_done,
                "n_failed": self.n_failed, "reused_points": self.reused_points,
                "solved_points": self.solved_points, "seconds": round(self.seconds, 3),
                "points_per_second": round(rate, 3), "failed": self.failed,
                "discarded": self.discarded}


def default_command() -> str:
    """This process's command line, shell-quoted."""
    return " ".join(shlex.quote(a) for a in sys.argv)


def check_out_path(out: Any) -> Path:
    """Validate the output path before anything is computed or written.

    The path must be non-empty, must not be a directory or another non-regular file, and its
    nearest existing ancestor must be a directory this process can create files in (missing
    directories are created by the build).

    Raises
    ------
    ParameterError
        (field ``--out``) naming the path and what is wrong with it.
    """
    if out is None or (isinstance(out, str) and not out.strip()):
        raise ParameterError("--out", "empty path; expected an HDF5 file name such as table.h5")
    try:
        path = Path(out)
    except TypeError:
        raise ParameterError("--out", f"expected a file path, got {out!r}") from None
    if path.name in ("", ".", ".."):
        raise ParameterError("--out", f"{str(out)!r} names a directory; expected a file path")
    if path.is_dir():
        raise ParameterError("--out", f"{path} is a directory; expected a file path")
    if path.exists() and not path.is_file():
        raise ParameterError("--out", f"{path} exists and is not a regular file")
    journal = Journal(path).dir
    if journal.exists() and not journal.is_dir():
        raise ParameterError("--out", f"{journal} (the build journal of {path}) exists and is "
                             "not a directory")
    anc = path.absolute().parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ParameterError("--out", f"{path}: {anc} is not a directory")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".castopt-probe-", dir=anc))
    except OSError as exc:
        raise ParameterError("--out", f"{path}: cannot create files in {anc} "
                             f"({exc.strerror or exc})") from None
    return path


@dataclass
class FileState:
    """What is at an output path: ``kind`` is missing, table, damaged or foreign."""

    kind: str
    reason: str = ""
    complete: bool = False
    attrs: dict[str, Any] | None = None

    @property
    def digest(self) -> str | None:
        """The table's digest (None unless a readable table)."""
        return None if self.attrs is None else self.attrs.get("digest")


def file_state(path: Path) -> FileState:
    """Classify the file at ``path`` without changing it."""
    import h5py

    from castopt.lut.schema import FILETYPE, has_hdf5_magic, open_file

    if not path.exists():
        return FileState("missing")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)  # the HDF5 signature is at 0 or after a user block
    except OSError as exc:
        return FileState("foreign", f"cannot read it ({exc.strerror or exc})")
    if not has_hdf5_magic(head):
        return FileState("foreign", "not an HDF5 file")
    try:
        with h5py.File(path, "r") as f:
            ft = f.attrs.get("filetype")
            ft = ft.decode() if isinstance(ft, bytes) else ft
    except Exception as exc:  # noqa: BLE001 - any low-level failure: damaged HDF5
        return FileState("damaged", f"damaged or truncated HDF5 file ({exc.__class__.__name__})")
    if ft != FILETYPE:
        return FileState("foreign", f"an HDF5 file but not a castopt table (filetype {ft!r})")
    try:
        f = open_file(path)
    except TableError as exc:
        return FileState("damaged", str(exc))
    try:
        a = attr_dict(f)
    except Exception as exc:  # noqa: BLE001
        f.close()
        return FileState("damaged", f"unreadable attributes ({exc.__class__.__name__})")
    f.close()
    try:
        complete = int(a.get("complete", 0)) == 1
    except (TypeError, ValueError):
        return FileState("damaged", f"root attribute complete is {a.get('complete')!r}", False, a)
    if not isinstance(a.get("digest"), str):
        return FileState("damaged", "root attribute digest is missing", complete, a)
    return FileState("table", "", complete, a)


def spec_differences(spec: BuildSpec, stored_spec: Any, stored_problem: Any) -> list[str]:
    """What differs between ``spec`` and a stored spec JSON / problem canonical JSON (text)."""
    from castopt.lut.table import _diff

    out: list[str] = []
    try:
        if isinstance(stored_problem, str):
            out += _diff(stored_problem, spec.problem_file.canonical())
        if isinstance(stored_spec, str):
            old = BuildSpec.from_json(stored_spec)
            if old.adapter != spec.adapter:
                out.append(f"table.adapter: {old.adapter!r} vs {spec.adapter!r}")
            if old.batch_size != spec.batch_size:
                out.append(f"table.batch_size: {old.batch_size} vs {spec.batch_size}")
            for key in sorted(set(old.options) | set(spec.options)):
                if old.options.get(key) != spec.options.get(key):
                    out.append(f"options.{key}: {old.options.get(key)!r} vs "
                               f"{spec.options.get(key)!r}")
            olds = {a.name: a.values for a in old.axes}
            news = {a.name: a.values for a in spec.axes}
            if list(olds) != list(news):
                out.append(f"grid axes: {list(olds)} vs {list(news)}")
            for name in news:
                a, b = olds.get(name), news[name]
                if a is not None and tuple(a) != tuple(b):
                    out.append(f"grid.{name}: {len(a)} values in [{a[0]:g}, {a[-1]:g}] vs "
                               f"{len(b)} in [{b[0]:g}, {b[-1]:g}]")
    except Exception:  # noqa: BLE001 - the diff is a courtesy; the digest decides
        return out
    return out


def _differs(what: str, spec: BuildSpec, stored_digest: Any, stored_spec: Any,
             stored_problem: Any) -> str:
    changes = spec_differences(spec, stored_spec, stored_problem)
    detail = ("; differing: " + "; ".join(changes[:8])
              + (f"; … ({len(changes)} in all)" if len(changes) > 8 else "")
              if changes else "")
    return (f"{what} is of digest {str(stored_digest)[:16]}…, this spec has "
            f"{spec.digest()[:16]}… (stored vs given){detail}")


def failed_points(spec: BuildSpec, status: np.ndarray, limit: int = 50) -> list[dict[str, Any]]:
    """``[{index, point, status}]`` of the failed points (at most ``limit``)."""
    bad = np.flatnonzero(status != SUCCESS_CODE)
    pts = grid_points(spec, bad[:limit]) if bad.size else np.zeros((0, len(spec.axes)))
    return [{"index": int(i), "point": {a.name: float(v) for a, v in zip(spec.axes, p,
                                                                          strict=True)},
             "status": STATUS_NAMES[int(status[i])]} for i, p in zip(bad[:limit], pts,
                                                                    strict=True)]


def _plan(spec: BuildSpec, out: Path, journal: Journal, resume: bool,
          force: bool) -> tuple[str, dict[str, Any] | None]:
    """Decide what a build does: ("fresh" | "resume" | "noop", journal meta of a resume).

    Raises :class:`TableError` (nothing touched) when the build must not go ahead.
    """
    digest = spec.digest()
    state = file_state(out)
    if state.kind == "foreign":
        raise TableError(f"{out}: {state.reason}, not a castopt table; refusing to overwrite "
                         "it (remove it or choose another --out)")
    if force:
        return "fresh", None
    if resume:
        if journal.exists():
            meta = journal.meta()
            if meta.get("digest") != digest:
                raise TableError(
                    f"cannot resume {out}: " + _differs(
                        f"the interrupted build in {journal.dir}", spec, meta.get("digest"),
                        meta.get("spec"), meta.get("problem_canonical"))
                    + "; resume with the same spec and --set options, or pass --force to "
                    "start over")
            return "resume", meta
        if state.kind == "missing":
            return "fresh", None
        if state.kind == "damaged":
            raise TableError(f"cannot resume {out}: {state.reason}, and there is no build "
                             f"journal ({journal.dir}); pass --force to rebuild it")
        a = state.attrs or {}
        if state.digest != digest:
            raise TableError(f"cannot resume {out}: " + _differs(
                "the table" + ("" if state.complete else " (incomplete)"), spec, state.digest,
                a.get("spec"), a.get("problem_canonical"))
                + "; pass --force (without --resume) to rebuild it")
        if state.complete:
            from castopt.lut.table import LookupTable

            try:
                LookupTable.load(out, expect=spec)
            except TableError as exc:
                raise TableError(f"cannot resume {out}: it is the complete table of this digest "
                                 f"but fails its checks ({exc}); pass --force (without "
                                 "--resume) to rebuild it") from None
            return "noop", None
        return "fresh", None
    if journal.exists():
        raise TableError(f"{out}: an interrupted build is here ({journal.dir}); pass --resume "
                         "to finish it or --force to start over")
    if state.kind == "table":
        if state.complete:
            raise TableError(f"{out} exists and is complete; pass --force to rebuild it")
        raise TableError(f"{out}: an incomplete table is here; pass --resume to finish it "
                         "or --force to start over")
    if state.kind == "damaged":
        raise TableError(f"{out}: {state.reason}; pass --force to rebuild it")
    return "fresh", None


def check_journal_batch(spec: BuildSpec, batch_id: int, arrays: dict[str, np.ndarray],
                        fields: Sequence[Any] | None = None,
                        batches: list[np.ndarray] | None = None) -> str | None:
    """Why a journal batch file cannot be used for ``spec`` (None: it can).

    The file must carry ``batch`` equal to the number in its name and ``digest`` equal to the
    spec's, hold exactly that batch's grid indices, every field of the adapter with one row per
    index and the field's shape, and status codes that exist.
    """
    fields = spec.table_adapter.fields() if fields is None else fields
    batches = batch_indices(spec) if batches is None else batches
    if not 0 <= batch_id < len(batches):
        return f"batch {batch_id} does not exist (the spec has {len(batches)} batches)"
    for key in ("batch", "digest", "index", "status"):
        if key not in arrays:
            return f"no {key!r} array (written by another castopt, or not a batch file)"
    try:
        tagged = int(arrays["batch"])
    except (TypeError, ValueError):
        return f"its 'batch' array is {arrays['batch']!r}, not a batch number"
    if tagged != batch_id:
        return f"it holds batch {tagged}, its name says batch {batch_id}"
    digest = str(arrays["digest"])
    if digest != spec.digest():
        return (f"it belongs to a build of digest {digest[:16]}…, this build's is "
                f"{spec.digest()[:16]}…")
    expected = batches[batch_id]
    index = arrays["index"]
    if index.dtype.kind not in "iu" or index.shape != expected.shape or \
            not np.array_equal(np.sort(index), np.sort(expected)):
        return (f"its grid indices are not those of batch {batch_id} ({expected.size} points "
                f"from {int(expected.min())})")
    n = expected.size
    status = arrays["status"]
    if status.shape != (n,) or status.dtype.kind not in "iu" or \
            np.any((status < 0) | (status >= len(STATUS_NAMES))):
        return f"its status array is not {n} codes in [0, {len(STATUS_NAMES) - 1}]"
    for fs in fields:
        arr = arrays.get(fs.name)
        if arr is None:
            return f"field {fs.name!r} is missing"
        if arr.shape != (n, *fs.shape):
            return f"field {fs.name!r} has shape {arr.shape}, expected {(n, *fs.shape)}"
        if arr.dtype.kind not in "iuf" or (np.dtype(fs.dtype).kind in "iu"
                                           and arr.dtype.kind == "f"):
            return f"field {fs.name!r} has dtype {arr.dtype}, expected {fs.dtype}"
    return None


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

    The table is built in ``<out>.journal/partial.h5``, sealed and moved onto ``out`` only when
    complete, so ``out`` is never left half-written or destroyed by a failed build. The build
    holds the lock of ``out`` (``<out>.lock``) throughout.

    Parameters
    ----------
    spec
        The build spec.
    out
        Output HDF5 file.
    workers, dask_scheduler, dask_local
        Executor choice (see :func:`make_executor`); ``executor`` overrides them.
    resume
        Finish an interrupted build of the same digest (its journal), or do nothing when
        ``out`` is already the complete table of this digest. Anything else is refused.
    force
        Start over even if ``out`` or its journal exists; the old table stays in place until
        the new one is complete. An interrupted forced build is finished with ``resume``.
    progress
        Show a progress bar on stderr (done/total, failures, rate, ETA).
    command
        Command line recorded in the file (default: this process's).

    Raises
    ------
    ParameterError
        A bad output path or executor option (checked before anything is touched).
    TableError
        Another build holds the lock of ``out`` (the message names it); ``out`` exists (without
        ``force``/``resume``); resuming a different digest, a damaged journal or table; ``out``
        is not a castopt table.
    """
    out = check_out_path(out)
    if executor is None:
        check_executor_options(workers, dask_scheduler, dask_local)
    command = command or default_command()
    with TableLock(out, command, "build"):
        return _build(spec, out, workers=workers, dask_scheduler=dask_scheduler,
                      dask_local=dask_local, resume=resume, force=force, progress=progress,
                      command=command, executor=executor)


def _journal_batches(spec: BuildSpec, journal: Journal,
                     n_batches: int) -> tuple[dict[int, dict[str, np.ndarray]], list[dict]]:
    """The journal's valid batches, and the files discarded (each warned about, then deleted)."""
    fields = spec.table_adapter.fields()
    batches = batch_indices(spec)
    good, bad = journal.scan(lambda b, arrays: check_journal_batch(spec, b, arrays, fields,
                                                                   batches))
    discarded = []
    for path, reason in bad:
        warnings.warn(f"{path}: {reason}; the file is discarded and its batch solved again",
                      stacklevel=3)
        discarded.append({"file": str(path), "reason": reason})
        path.unlink(missing_ok=True)
    return {b: r for b, r in good.items() if 0 <= b < n_batches}, discarded


def _build(spec: BuildSpec, out: Path, *, workers: int, dask_scheduler: str | None,
           dask_local: int | None, resume: bool, force: bool, progress: bool, command: str,
           executor: Executor | None) -> BuildReport:
    """:func:`build_table` once the lock of ``out`` is held."""
    digest = spec.digest()
    journal = Journal(out)
    all_batches = batch_indices(spec)
    t0 = time.perf_counter()

    action, meta = _plan(spec, out, journal, resume, force)
    if action == "noop":
        return _report_existing(spec, out, "none (already complete)", t0)
    done: dict[int, dict[str, np.ndarray]] = {}
    discarded: list[dict] = []
    if action == "resume":
        assert meta is not None
        done, discarded = _journal_batches(spec, journal, len(all_batches))
    todo = [b for b in range(len(all_batches)) if b not in done]
    ex = executor
    own_executor = ex is None
    if todo and ex is None:
        ex = make_executor(workers, dask_scheduler, dask_local)  # before touching any file
    writer: TableWriter | None = None
    try:
        if action == "resume":
            assert meta is not None
            resumed = meta.get("resumed_by")
            meta["resumed_by"] = [*(resumed if isinstance(resumed, list) else []), command]
            meta.setdefault("created", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
            meta.setdefault("command", command)
            journal.update_meta(meta)
        else:
            meta = {"digest": digest, "spec": spec.to_json(),
                    "problem_canonical": spec.problem_file.canonical(), "command": command,
                    "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "resumed_by": []}
            journal.start(meta)
        writer = TableWriter(spec, journal.partial_path, meta)
        for b in sorted(done):
            writer.write(done[b])
        reused = writer.n_done
        bar = _progress(progress, spec, writer)
        if todo:
            assert ex is not None
            for res in ex.run(spec.to_json(), todo):
                journal.write_batch(int(res["batch"]), digest, res)
                writer.write(res)
                if bar is not None:
                    bar.update(int(res["index"].size))
                    bar.set_postfix(failed=writer.n_failed, refresh=False)
        if bar is not None:
            bar.close()
        status = writer.f["points/status"][...]
        writer.finish()
        seal_partial(journal.partial_path, journal.final_path)
        from castopt.lut.table import LookupTable

        LookupTable.load(journal.final_path, expect=spec)  # every check, before it replaces out
        os.replace(journal.final_path, out)
        _fsync_parent(out)
    except BaseException:
        if writer is not None:
            writer.close()
        raise
    finally:
        if own_executor and ex is not None:
            ex.close()
    journal.remove()
    return BuildReport(str(out), digest, ex.label if ex is not None else "none", spec.n_points,
                       writer.n_done, writer.n_failed, reused, writer.n_done - reused,
                       time.perf_counter() - t0, failed_points(spec, status), True, discarded)


def seal_partial(partial: Path, final: Path) -> None:
    """Copy a finished partial table in one pass into ``final`` and seal it.

    Raises
    ------
    TableError
        ``partial`` cannot be read or is not marked complete.
    """
    from castopt.lut.integrity import read_items
    from castopt.lut.schema import open_file

    f = open_file(partial)
    try:
        if int(f.attrs["complete"]) != 1:
            raise TableError(f"{partial}: not marked complete, refusing to seal it")
        items = read_items(f, partial, layout=True)
    finally:
        f.close()
    write_items(final, items)


def _fsync_parent(path: Path) -> None:
    try:
        fd = os.open(path.absolute().parent, os.O_RDONLY)
    except OSError:  # pragma: no cover
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _progress(enabled: bool, spec: BuildSpec, writer: TableWriter) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(total=spec.n_points, initial=writer.n_done, unit="pt", desc=f"lut {spec.name}",
               file=sys.stderr, dynamic_ncols=True, mininterval=0.5, smoothing=0.1)
    bar.set_postfix(failed=writer.n_failed)
    return bar


def _report_existing(spec: BuildSpec, out: Path, label: str, t0: float) -> BuildReport:
    from castopt.lut.table import LookupTable

    status = LookupTable.load(out, expect=spec).status
    n_failed = int(np.sum(status != SUCCESS_CODE))
    return BuildReport(str(out), spec.digest(), label, spec.n_points, spec.n_points, n_failed,
                       spec.n_points, 0, time.perf_counter() - t0, failed_points(spec, status),
                       True)
