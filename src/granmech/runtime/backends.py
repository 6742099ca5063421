"""Where independent tasks run: :class:`SerialBackend` (this process, in order) or
:class:`DaskBackend` (a ``LocalCluster`` of processes, one thread each, or a running
scheduler's address; Dask imported only here, when used), each yielding the results as
they finish; Dask's messages kept off stderr (:func:`library_messages_to`).  The sweep,
the seeds' ensemble and ``analyze-dem``'s frames run on them.
"""

from __future__ import annotations

import contextlib
import os
import sys

from ..errors import GranmechError


class SerialBackend:
    """Every task in this process, one after another, in order."""

    workers = 1

    def map_unordered(self, fn, tasks: list, lost=None, shared=None):
        """Yield ``(index, fn(task))`` (``fn(task, shared)`` where ``shared`` is given) as
        each task finishes (``lost``: never used here)."""
        for index, task in enumerate(tasks):
            yield index, (fn(task) if shared is None else fn(task, shared))


class DaskBackend:
    """Tasks on ``dask.distributed``: a ``LocalCluster`` of processes (one thread each),
    or the scheduler at ``scheduler`` (an address such as ``tcp://host:8786``).

    Parameters
    ----------
    scheduler : str, optional
        The scheduler's address; its workers must import the same granmech (and see
        the packing files at the same paths).
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores), at most one
        per usable core (:func:`granmech.runtime.parallel.local_workers`: more are capped to
        the cores, and ``note`` says so).
    start_method : {"fork", "spawn", "forkserver"}, optional
        How the local cluster starts its workers (Dask's
        ``distributed.worker.multiprocessing-method``).  Default: ``fork`` on Linux --
        the workers start with granmech already imported: start-up, first imports and
        shut-down took 0.6 s against 11.7 s with ``spawn`` on a loaded 2-core machine --
        unless this process has started numba's kernel threads (:func:`fork_is_safe`),
        else Dask's setting (``spawn``).
        The local workers run without Dask's statistical profiler.
    log : str, optional
        A file that records the warnings and log records of Dask and the libraries
        under it (:func:`library_messages_to`), which never reach stderr; default: none
        recorded.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, start_method: str | None = None,
                 log: str | None = None):
        from .parallel import local_workers

        if scheduler is not None and workers is not None:
            raise GranmechError("--workers sizes the local cluster; the scheduler at --scheduler has its own "
                                "workers: give one of them")
        self.scheduler = scheduler
        self.workers, self.note = local_workers(workers)
        self.start_method = start_method
        self.log = log

    def _client(self):
        import logging

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise GranmechError("granmech sweep runs its cases on dask.distributed, which is not installed: "
                                "pip install 'dask[distributed]'") from None
        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout=20), None
            except (OSError, TimeoutError, ValueError) as exc:
                raise GranmechError(f"cannot connect to the Dask scheduler at {self.scheduler}: "
                                    f"{' '.join(str(exc).split())[:200]}") from None
        import dask

        # (the workers' statistical profiler samples the task's stack every 10 ms: it cost
        # 25-60 % more CPU per case, measured on 300-sphere cases as in bench_sweep.py)
        settings = {"distributed.worker.profile.enabled": False}
        method = self.start_method or (("fork" if fork_is_safe() else "spawn") if sys.platform.startswith("linux")
                                       else None)
        if method:
            settings["distributed.worker.multiprocessing-method"] = method
        # (the worker processes log to their own stderr, the terminal's: below CRITICAL
        # nothing of theirs is shown.  A task's error comes back through its future and a
        # lost worker through ``lost``; what else a worker logs at ERROR is the shutdown's
        # race -- "Failed to communicate with scheduler during heartbeat", seen once in a
        # full test suite on a sweep that had computed both its cases)
        with dask.config.set(settings):
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
        return Client(cluster), cluster

    def map_unordered(self, fn, tasks: list, lost=None, shared=None):
        """Yield ``(index, result)`` as each task finishes; a task that raised, or whose
        worker was lost (or that the scheduler could not run), yields ``lost(exception)``
        -- or raises its exception where ``lost`` is None.  ``shared``: a value every
        task needs (``fn(task, shared)``), sent to the workers once (Dask's scatter), not
        with each task."""
        if not tasks:
            return
        with library_messages_to(self.log):
            from dask.distributed import as_completed

            client, cluster = self._client()
            try:
                extra = () if shared is None else (client.scatter(shared, broadcast=True),)
                futures = [client.submit(_without_warnings, fn, task, *extra, pure=False) for task in tasks]
                index = {future.key: k for k, future in enumerate(futures)}
                for future in as_completed(futures):
                    try:
                        result = future.result()
                    except Exception as exc:  # noqa: BLE001 -- the worker died, or the scheduler failed the task
                        if lost is None:
                            raise
                        result = lost(exc)
                    yield index[future.key], result
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()


def fork_is_safe() -> bool:
    """Whether this process may fork its Dask workers: not once numba has started its
    kernel threads (its threading layer initialised by a parallel loop run here).  A
    process forked from a thread while TBB's or OpenMP's workers exist can inherit their
    locks held: under pytest, after the parallel kernels' tests, analyze-dem's forked
    workers hung with the CPU idle.  Dask forks from its own event-loop thread."""
    numba = sys.modules.get("numba")
    if numba is None:
        return True
    try:
        numba.threading_layer()
    except ValueError:  # (not initialised: no kernel thread has been started)
        return True
    return False


def _without_warnings(fn, task, *shared):
    """``fn(task, *shared)`` in a worker, its Python warnings not shown (a worker's stderr is the
    terminal's; every result a task returns is checked for finiteness), its compiled
    loops on one thread: the workers are the parallelism (one process a core), and a
    parallel loop whose threads wait for cores the other workers hold is many times
    slower (measured: 100 spheres, 9 s instead of 0.25 s).  The results are the same
    bits on any thread count."""
    import warnings

    from .threads import kernel_threads

    with warnings.catch_warnings(), kernel_threads(1):
        warnings.simplefilter("ignore")
        return fn(task, *shared)


#: The loggers of dask.distributed and the libraries under it: Dask's logging
#: configuration gives each its own stderr handler; asyncio's records would reach
#: stderr through Python's last-resort handler
LIBRARY_LOGGERS = ("distributed", "distributed.client", "distributed.gc", "tornado", "tornado.application",
                   "bokeh", "asyncio")


@contextlib.contextmanager
def library_messages_to(path: str | None):
    """Inside: the Python warnings of this process and the log records (WARNING and
    above) of :data:`LIBRARY_LOGGERS` go to the file ``path`` (appended, created with
    its folder on the first message) or nowhere -- never to stderr, where Dask's
    multi-line warnings (a "large graph", a worker "still alive after 3 s") would
    interleave with granmech's progress lines.  Worker processes forked inside inherit
    it.  Everything is restored on exit.
    """
    import logging
    import warnings

    if path is None:
        handler = logging.NullHandler()
    else:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        handler = logging.FileHandler(path, encoding="utf-8", delay=True)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s: %(message)s"))
    handler.setLevel(logging.WARNING)
    saved = []
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        saved.append((logger, logger.handlers[:], logger.propagate))
        logger.handlers = [handler]
        logger.propagate = False
    record = logging.getLogger("granmech.library_warnings")

    def show(message, category, filename, lineno, file=None, line=None):
        if path is not None:
            handler.handle(record.makeRecord(record.name, logging.WARNING, filename, lineno,
                                             f"{category.__name__}: {message}", None, None))

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show
            yield
    finally:
        for logger, handlers, propagate in saved:
            logger.handlers = handlers
            logger.propagate = propagate
        handler.close()
