"""The executors of ``gbr sweep``: where the points' tasks (:func:`problems.app.sweep_worker.run_point`) run.

:class:`DaskExecutor` runs them on Dask (``pip install -e ".[sweep]"``): a LocalCluster by default
(one worker process per core, one thread each, a memory limit per worker), or an existing
cluster (``scheduler``).  :class:`InProcessExecutor` runs them one after another in this process,
with the same records and the same calls back, for a sweep's bookkeeping without a cluster.
Both have ``run(tasks, on_result, progress=None) -> seconds``: ``on_result(index, record)`` is
called as each task finishes, and a KeyboardInterrupt cancels what is left and propagates.
"""

from __future__ import annotations

import os
import time
import uuid

from .errors import BadInput, first_line

__all__ = ["DaskExecutor", "InProcessExecutor", "require_dask", "record_of", "default_workers", "total_memory", "parse_bytes", "DASK_MISSING"]

DASK_MISSING = 'gbr sweep needs Dask: pip install -e ".[sweep]"'


def require_dask():
    """The ``distributed`` module, or :class:`BadInput` naming the extra to install."""
    try:
        import dask  # noqa: F401
        import distributed
    except ImportError:
        raise BadInput(DASK_MISSING) from None
    return distributed


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def total_memory() -> int | None:
    try:
        import psutil

        return int(psutil.virtual_memory().total)
    except ImportError:  # pragma: no cover
        return None


def parse_bytes(text):
    """``--memory-limit``: bytes of a size such as 4GB or 2GiB (None stays None)."""
    if text is None or isinstance(text, (int, float)):
        return None if text is None else int(text)
    try:
        from dask.utils import parse_bytes as dask_parse_bytes

        return int(dask_parse_bytes(text))
    except (ImportError, ValueError):
        raise BadInput(f"--memory-limit {text!r}: expected a size such as 4GB or 2GiB") from None


class _Tally:
    """Done and failed points of one run, handed to ``on_result`` and counted for the progress line."""

    def __init__(self, on_result, progress):
        self.on_result, self.progress, self.done, self.failed = on_result, progress, 0, 0

    def deliver(self, index: int, record: dict) -> None:
        record.setdefault("files", {})
        self.on_result(index, record)
        if record["status"] == "done":
            self.done += 1
        else:
            self.failed += 1

    def show(self, running: int) -> None:
        if self.progress:
            self.progress.update(self.done, self.failed, running)


class InProcessExecutor:
    """The tasks one after another in this process, through ``point`` (default :func:`problems.app.sweep_worker.run_point`)."""

    def __init__(self, point=None):
        self.point = point

    def run(self, tasks: list, on_result, progress=None) -> float:
        from .sweep_worker import run_point

        point = self.point or run_point
        tally = _Tally(on_result, progress)
        t0 = time.monotonic()
        for i, task in enumerate(tasks):
            tally.deliver(i, point(task))
            tally.show(0)
        return time.monotonic() - t0


def record_of(future) -> dict:
    """The record of a finished Dask future: the task's own, or why Dask has none (cancelled, the worker died, an error)."""
    if future.status == "finished":
        try:
            return future.result()
        except Exception as exc:  # noqa: BLE001
            return {"status": "error", "message": f"{type(exc).__name__}: {exc}"}
    if future.status == "cancelled":
        return {"status": "cancelled", "message": "the task was cancelled"}
    exc = future.exception()
    if type(exc).__name__ == "KilledWorker":
        return {"status": "worker died", "message": f"the Dask worker running it died, and Dask gave up on it ({first_line(exc)})"}
    return {"status": "error", "message": f"{type(exc).__name__}: {first_line(exc)}"}


class DaskExecutor:
    """The tasks on Dask: a LocalCluster of ``workers`` processes (default: the cores) or the cluster at ``scheduler``.

    ``memory_limit``: bytes per worker (the LocalCluster's); ``allowed_failures``: how many times a
    task may kill its worker before Dask gives up on it (``worker died``).
    """

    def __init__(self, scheduler=None, workers=None, memory_limit=None, allowed_failures=1):
        self.scheduler, self.workers, self.memory_limit, self.allowed_failures = scheduler, workers, memory_limit, allowed_failures

    def run(self, tasks: list, on_result, progress=None) -> float:
        distributed = require_dask()
        import logging

        import dask

        from problems.app.sweep_worker import run_point as task_function  # by reference: the workers import it by its module's name

        cluster = client = None
        config = {"distributed.scheduler.allowed-failures": int(self.allowed_failures), "distributed.scheduler.worker-saturation": 1.0}
        with dask.config.set(config):
            if self.scheduler:
                try:
                    client = distributed.Client(self.scheduler, timeout="20s")
                except (OSError, TimeoutError) as exc:
                    raise BadInput(f"--scheduler {self.scheduler}: cannot connect ({exc})") from None
            else:
                n = min(self.workers or default_workers(), max(1, len(tasks)))
                # dashboard_address ":0": any free port (the scheduler always serves HTTP; 8787 may belong to another cluster)
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   memory_limit=self.memory_limit if self.memory_limit else "auto",
                                                   dashboard_address=":0", silence_logs=logging.ERROR)
                client = distributed.Client(cluster)
        pending = {}
        tally = _Tally(on_result, progress)
        try:
            t0 = time.monotonic()
            for i, task in enumerate(tasks):
                fut = client.submit(task_function, task, key=f"gbr-point-{task.get('key', i)}-{uuid.uuid4().hex[:8]}", pure=False)
                pending[fut] = i
            threads, threads_at = sum(client.nthreads().values()), time.monotonic()
            while pending:
                for fut in [f for f in pending if f.done()]:
                    tally.deliver(pending.pop(fut), record_of(fut))
                if time.monotonic() - threads_at > 5:
                    threads, threads_at = sum(client.nthreads().values()), time.monotonic()
                tally.show(min(len(pending), threads))
                if pending:
                    time.sleep(0.2)
            return time.monotonic() - t0
        except BaseException:
            if pending:
                try:
                    client.cancel(list(pending))
                except Exception:  # noqa: BLE001 - shutting down
                    pass
            raise
        finally:
            try:
                client.close()
            finally:
                if cluster is not None:
                    cluster.close()
