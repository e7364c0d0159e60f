"""A ``dask.distributed`` cluster of separate processes on this machine, for builds and benchmarks.

:class:`DaskProcesses` starts ``dask scheduler`` and ``dask worker`` processes the way they are
started on real machines (``python -m distributed.cli.dask_scheduler`` /
``python -m distributed.cli.dask_worker``), bound to ``127.0.0.1``: the scheduler on a port the
kernel picks (``--port 0``), writing its address to a scheduler file; each worker with one thread,
without a nanny (a killed worker stays dead, nothing restarts it) and without dashboards. A
build reaches it with ``castopt lut build SPEC --out FILE --dask-scheduler ADDRESS``, exactly as
it reaches a remote cluster, unlike ``--dask-local`` (a ``LocalCluster`` inside the building
process).

Every process runs in its own session and is killed with its process group by :meth:`close`
(also on an exception inside ``with``). Should the owning process die without closing, the
scheduler stops after ``idle_timeout`` seconds without work and the workers ``death_timeout``
seconds after it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from castopt.errors import ParameterError


class DaskProcesses:
    """A scheduler and worker processes on loopback (see the module docstring).

    Parameters
    ----------
    folder
        Where the scheduler file, the process logs and the workers' local directories go (a new
        temporary folder when omitted, removed by :meth:`close`).
    env
        Environment of the processes (default: this process's); put the folder of the
        ``castopt`` to run on ``PYTHONPATH`` here.
    idle_timeout, death_timeout
        Seconds: the scheduler stops after this long without work, a worker this long after
        losing its scheduler.
    """

    def __init__(self, folder: str | Path | None = None, *, env: dict[str, str] | None = None,
                 idle_timeout: float = 300.0, death_timeout: float = 60.0) -> None:
        for name, value in (("idle_timeout", idle_timeout), ("death_timeout", death_timeout)):
            if not 1.0 <= float(value) <= 86400.0:
                raise ParameterError(name, f"{value!r} s is out of range, expected [1, 86400]")
        self._tmp = tempfile.TemporaryDirectory(prefix="castopt-dask-") if folder is None \
            else None
        self.folder = Path(self._tmp.name if self._tmp is not None else folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.file = self.folder / "scheduler.json"
        self.env = dict(os.environ if env is None else env)
        self.idle_timeout = float(idle_timeout)
        self.death_timeout = float(death_timeout)
        self.procs: dict[str, subprocess.Popen] = {}
        self.address: str | None = None

    # ------------------------------------------------------------------ processes
    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        if name in self.procs:
            raise ParameterError("name", f"a process named {name!r} was already started")
        with open(self.folder / f"{name}.log", "wb") as log:
            proc = subprocess.Popen([sys.executable, "-m", *args], env=self.env,
                                    cwd=self.folder, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs[name] = proc
        return proc

    def log(self, name: str, tail: int = 3000) -> str:
        """The last ``tail`` characters of one process's output."""
        path = self.folder / f"{name}.log"
        return path.read_text(errors="replace")[-tail:] if path.exists() else ""

    def start_scheduler(self, timeout: float = 60.0) -> str:
        """Start the scheduler; return its address (``tcp://127.0.0.1:PORT``) once written.

        Raises
        ------
        RuntimeError
            The scheduler exited or wrote no address within ``timeout`` seconds (its log is in
            the message).
        """
        proc = self._start("scheduler", [
            "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
            "--no-dashboard", "--idle-timeout", f"{self.idle_timeout:g}s",
            "--scheduler-file", str(self.file)])
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"the dask scheduler exited ({proc.returncode}): "
                                   f"{self.log('scheduler')}")
            try:
                self.address = str(json.loads(self.file.read_text())["address"])
                return self.address
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        raise RuntimeError(f"no dask scheduler address after {timeout} s: "
                           f"{self.log('scheduler')}")

    def start_worker(self, name: str) -> subprocess.Popen:
        """Start one single-threaded worker process named ``name`` (scheduler started first)."""
        if self.address is None:
            raise RuntimeError("start the scheduler before its workers")
        return self._start(name, [
            "distributed.cli.dask_worker", "--scheduler-file", str(self.file), "--nthreads", "1",
            "--nworkers", "1", "--no-nanny", "--no-dashboard", "--name", name,
            "--death-timeout", f"{self.death_timeout:g}s",
            "--local-directory", str(self.folder / name)])

    def start(self, workers: int, timeout: float = 60.0) -> str:
        """Start the scheduler and ``workers`` workers (``w0``, ``w1``, ...); wait for them.

        Returns the scheduler address.
        """
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 64:
            raise ParameterError("workers", f"expected an integer in [1, 64], got {workers!r}")
        address = self.start_scheduler(timeout)
        for i in range(workers):
            self.start_worker(f"w{i}")
        self.worker_pids(workers, timeout)
        return address

    def worker_pids(self, n: int, timeout: float = 60.0) -> dict[str, int]:
        """Wait until ``n`` workers are connected; ``{worker name: pid}`` as they report it.

        Raises
        ------
        RuntimeError
            Fewer than ``n`` workers connected within ``timeout`` seconds.
        """
        from distributed import Client

        if self.address is None:
            raise RuntimeError("the scheduler is not started")
        with Client(self.address, timeout="30s") as client:
            try:
                client.wait_for_workers(n, timeout=timeout)
            except TimeoutError:
                logs = "; ".join(f"{k}: {self.log(k, 500)}" for k in self.procs)
                raise RuntimeError(f"fewer than {n} dask workers after {timeout} s: {logs}") \
                    from None
            info = client.scheduler_info(n_workers=-1)["workers"]
            pids = client.run(os.getpid)
        return {str(info[addr]["name"]): int(pid) for addr, pid in pids.items()}

    def kill(self, name: str) -> int:
        """SIGKILL one process started here (e.g. a worker mid-build); its exit code."""
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout=30)

    def close(self) -> None:
        """Kill every process started here (its process group), reap it, remove a temporary
        folder."""
        for proc in self.procs.values():
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not ignored
                pass
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> DaskProcesses:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
