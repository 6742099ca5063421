"""How many local worker processes granmech runs: the one rule of every ``--workers``.

``granmech sweep --workers N`` and ``granmech reproduce --seeds ... --workers N`` start a
local Dask cluster of ``N`` processes, one thread each, whose tasks (a packing and its
moduli, a whole study) are CPU-bound: a worker beyond the cores this process may run on
only shares a core with another, and a thousand of them exhaust the memory and the
cluster's start-up before the first task.  So a local cluster has at most one worker
per usable core (:func:`usable_cores`); a larger request is capped to it, with a note
(:func:`local_workers`).  A running scheduler (``--scheduler``) has its own workers, and
no rule here.

Imports nothing beyond the standard library (the command line's ``--help`` uses it).
"""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity (``os.sched_getaffinity``,
    which a container's or ``taskset``'s limit narrows), else ``os.cpu_count()``, at
    least 1."""
    if hasattr(os, "sched_getaffinity"):
        try:
            return max(len(os.sched_getaffinity(0)), 1)
        except OSError:  # pragma: no cover - a platform that declares it and fails
            pass
    return max(os.cpu_count() or 1, 1)


def local_workers(requested: int | None) -> tuple[int, str]:
    """The worker processes of a local cluster asked for ``requested`` (None: the default).

    Returns
    -------
    workers : int
        ``requested``, capped to :func:`usable_cores`; the usable cores for None.
    note : str
        Empty, or the one line that says a request was capped.
    """
    cores = usable_cores()
    if requested is None:
        return cores, ""
    if requested > cores:
        return cores, (f"--workers {requested} capped to {cores}, the usable cores of this machine (one worker per "
                       "core: the tasks are CPU-bound; --scheduler ADDRESS runs on a larger cluster)")
    return requested, ""
