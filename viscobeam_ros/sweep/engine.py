"""Running the points of a sweep: in this process, or as tasks on Dask distributed.

:func:`run_points` groups the points into tasks of ``batch`` runs, hands them to an executor
and reports each finished task's rows as it arrives.  :class:`InProcess` runs the tasks one
after another here (``--workers 0`` and ``viscobeam reproduce``); :class:`DaskExecutor` submits
them to an embedded :class:`distributed.LocalCluster` or to an existing scheduler.  A task is a
module-level function ``task(points, plan) -> rows`` (default
:func:`viscobeam_ros.sweep.runner.run_batch`), so a study can bring its own run.  Execution
model and determinism: docs/studies.md.
"""

from __future__ import annotations

import importlib.metadata
import logging
import os
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from ..errors import ExecutionError as ExecutionError  # noqa: F401 - re-exported
from .. import __version__
from .runner import Point

#: ``task(points, plan) -> rows``: the work of one task.
Task = Callable[[Sequence[Point], Any], list]
#: Seconds to wait for a scheduler to answer (``--scheduler``) and for its first worker.
CONNECT_TIMEOUT = 5.0
#: Distribution name whose version must match on the client and every worker.
PACKAGE = "viscobeam_ros"
#: Interface the embedded cluster binds to (scheduler, workers, dashboard).
LOOPBACK = "127.0.0.1"
#: Most embedded worker processes per core: a worker runs one task at a time on one thread,
#: so more workers than cores only share the cores (a few per core still overlap a task's
#: set-up and result transfer with another's run).
WORKERS_PER_CORE = 4
#: Memory one embedded worker process needs, bytes: its resident size after a sweep task
#: was 286 MB (162 MB of it its own, the rest shared libraries), measured on 2026-12-25
#: with psutil (2 workers, open-loop runs of 1 s); rounded up.
WORKER_MEMORY = 300_000_000


@dataclass(frozen=True)
class WorkerLimit:
    """The most worker processes an embedded cluster may start on this machine, and why.

    Attributes
    ----------
    workers : int
        ``min(by_cores, by_memory)``, at least 1.
    cores : int
        ``os.cpu_count()``.
    by_cores : int
        :data:`WORKERS_PER_CORE` per core.
    available : int
        Memory available to new processes now, bytes (``psutil.virtual_memory()``).
    by_memory : int
        How many :data:`WORKER_MEMORY` fit into ``available``.
    """

    workers: int
    cores: int
    by_cores: int
    available: int
    by_memory: int

    @property
    def reason(self) -> str:
        """The bound in words: cores, memory and which of them sets it."""
        cores = f"{self.cores} core" + ("" if self.cores == 1 else "s")
        return (f"{self.by_cores} for its {cores} at {WORKERS_PER_CORE} per core, "
                f"{self.by_memory} in its {self.available / 1e9:.3g} GB of available memory "
                f"at ~{WORKER_MEMORY / 1e6:.0f} MB each")


def local_worker_limit() -> WorkerLimit:
    """The bound of :meth:`DaskExecutor.local` on this machine (cheap: no process starts).

    Available memory from ``psutil`` (a dependency of ``distributed``): it counts the
    page cache that can be reclaimed, which ``os.sysconf`` does not.
    """
    import psutil
    cores = os.cpu_count() or 1
    available = int(psutil.virtual_memory().available)
    by_cores, by_memory = WORKERS_PER_CORE * cores, available // WORKER_MEMORY
    return WorkerLimit(max(1, min(by_cores, by_memory)), cores, by_cores, available,
                       by_memory)


def batches(points: Sequence[Point], size: int) -> list[list[Point]]:
    """``points`` cut into consecutive tasks of ``size`` runs (the last may be shorter)."""
    if size < 1:
        raise ValueError(f"batch size must be >= 1, got {size}")
    return [list(points[k:k + size]) for k in range(0, len(points), size)]


class InProcess:
    """Runs the tasks one after another in this process (no cluster)."""

    dashboard: str | None = None
    description = "in this process"

    def map(self, task: Task, tasks: Sequence[Sequence[Point]], plan) -> Iterator[list]:
        """Yield each task's rows, in task order."""
        for chunk in tasks:
            yield task(chunk, plan)

    def close(self) -> None:
        """Nothing to release."""


class DaskExecutor:
    """Submits tasks to a Dask distributed scheduler and yields their rows as they finish.

    Build it with :meth:`local` (an embedded :class:`~distributed.LocalCluster`) or
    :meth:`connect` (an existing scheduler); :meth:`close` releases what it started.
    """

    def __init__(self, client, cluster=None, description: str = "") -> None:
        self.client = client
        self.cluster = cluster
        self.description = description

    @classmethod
    def local(cls, workers: int) -> "DaskExecutor":
        """An embedded cluster of ``workers`` single-threaded worker processes on loopback,
        its dashboard on a free loopback port (its plots need ``bokeh``).

        Raises
        ------
        ExecutionError
            If ``workers`` is beyond :func:`local_worker_limit` (checked before any process
            starts: a hundred thousand workers took 55 s and 460 MB before the first).
        """
        limit = local_worker_limit()
        if not 1 <= workers <= limit.workers:
            raise ExecutionError(f"{workers} worker processes: this machine runs 1 to "
                                 f"{limit.workers} ({limit.reason})")
        from distributed import Client, LocalCluster
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host=LOOPBACK, scheduler_port=0,
                               dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.ERROR)
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
        noun = "worker process" if workers == 1 else "worker processes"
        return cls(client, cluster, f"local Dask cluster, {workers} {noun}")

    @classmethod
    def connect(cls, address: str, timeout: float | None = None) -> "DaskExecutor":
        """A client of the scheduler at ``address`` whose workers run this package version.

        Raises
        ------
        ExecutionError
            If the scheduler does not answer within ``timeout`` s (default
            :data:`CONNECT_TIMEOUT`), has no worker within ``timeout`` s, or a worker runs
            another version of the package (or none).
        """
        from distributed import Client
        timeout = CONNECT_TIMEOUT if timeout is None else timeout
        try:
            client = Client(address, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise ExecutionError(f"cannot reach the Dask scheduler at {address} within "
                                 f"{timeout:g} s: {reason}") from None
        try:
            _check_workers(client, address, timeout)
        except BaseException:
            client.close()
            raise
        workers = len(client.scheduler_info(n_workers=-1)["workers"])
        return cls(client, None, f"Dask scheduler {address}, {workers} worker(s)")

    @property
    def dashboard(self) -> str | None:
        """The dashboard's address, if the scheduler serves one."""
        services = self.client.scheduler_info().get("services", {})
        return self.client.dashboard_link if "dashboard" in services else None

    def map(self, task: Task, tasks: Sequence[Sequence[Point]], plan) -> Iterator[list]:
        """Submit every task; yield each one's rows as it finishes (any order).

        Closing the generator early (an exception or Ctrl-C in the consumer) cancels the
        tasks not yet finished.

        Raises
        ------
        ExecutionError
            If a task failed on the cluster (e.g. its worker died).
        """
        from distributed import as_completed
        shared = self.client.scatter(plan, broadcast=True, hash=False)
        futures = [self.client.submit(task, chunk, shared, pure=False) for chunk in tasks]
        try:
            for future in as_completed(futures):
                try:
                    rows = future.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker, a broken task
                    raise ExecutionError(f"a sweep task failed on the cluster: "
                                         f"{type(exc).__name__}: {exc}") from None
                future.release()
                yield rows
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        """Close the client, and the embedded cluster if this executor started it."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _check_workers(client, address: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise ExecutionError(f"the Dask scheduler at {address} has no worker (waited "
                             f"{timeout:g} s)") from None
    versions = client.run(_package_version, on_error="return")
    wrong = {worker: version for worker, version in versions.items()
             if version != __version__}
    if wrong:
        worker, version = next(iter(wrong.items()))
        found = version if isinstance(version, str) else f"no {PACKAGE} ({version})"
        raise ExecutionError(f"the Dask workers must run {PACKAGE} {__version__} like this "
                             f"client; {worker} has {found} ({len(wrong)} of "
                             f"{len(versions)} workers differ)")


def _package_version() -> str:
    """This package's installed version (run on each worker)."""
    return importlib.metadata.version(PACKAGE)


def run_points(points: Sequence[Point], task: Task, plan, executor=None, batch: int = 1,
               on_rows: Callable[[list], None] | None = None) -> list[dict]:
    """Run ``points`` as tasks of ``batch`` runs; return every row, sorted by ``run``.

    Parameters
    ----------
    points : sequence of Point
        The runs to make.
    task : callable
        ``task(points, plan) -> rows`` (module level, so a worker can import it).
    plan : object
        Shared by every task (picklable).
    executor : InProcess or DaskExecutor, optional
        Default :class:`InProcess`.
    batch : int
        Runs per task.
    on_rows : callable, optional
        Called with each finished task's rows as they arrive (to store them at once).
    """
    executor = executor or InProcess()
    rows: list[dict] = []
    for chunk in executor.map(task, batches(points, batch), plan):
        rows.extend(chunk)
        if on_rows is not None:
            on_rows(chunk)
    return sorted(rows, key=lambda row: row["run"])
