"""One writer per folder: an OS lock on a run, sweep or study folder.

Two processes writing one run folder corrupt it (measured before this module: a run
and a ``--resume`` of it two seconds later wrote one increment twice into its
history, and both exited 0; a concurrent ``--overwrite`` made the first die).  So
every command that writes a folder -- ``run``, ``analyze``, ``sweep``, ``reproduce``
-- holds :func:`folder_lock` on it while it works.

The lock is ``flock(2)`` on the folder itself (no lock file to go stale or to be
mistaken for the user's): the kernel releases it when the process ends, however it
ends -- a kill, a crash, a closed terminal.  A second writer is refused at once with
one line naming the holder (its process id and command line, read from
``/proc/locks`` where the system has it).  Within one process the lock is re-entrant
(a study's runs lock their own sub-folders; an analysis inside a run locks the same
folder again).  Where ``fcntl`` does not exist (Windows) the lock is a no-op.
"""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager

from ..errors import GranmechError

try:
    import fcntl
except ImportError:  # pragma: no cover -- not POSIX
    fcntl = None

__all__ = ["folder_lock", "holder"]

_held: dict[str, list] = {}  # real path -> [fd, depth] (this process)
_guard = threading.Lock()


def holder(folder: str) -> str | None:
    """The process that holds the lock on ``folder``, in words (``pid 123: granmech run
    x.toml``), or None if it cannot be found (no ``/proc/locks``, another namespace)."""
    try:
        st = os.stat(folder)
        dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if "->" in fields:  # (a waiter, not the holder)
            continue
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == dev:
            pid = fields[4]
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as fh:
                    argv = [a.decode(errors="replace") for a in fh.read().split(b"\0") if a]
            except OSError:
                argv = []
            if len(argv) > 1 and os.path.basename(argv[0]).startswith("python"):
                argv = argv[1:]  # (the interpreter of a console script or of python -m)
            shown = " ".join(os.path.basename(a) if k == 0 else a for k, a in enumerate(argv))
            if len(shown) > 120:
                shown = shown[:117] + "..."
            return f"pid {pid}" + (f": {shown}" if shown else "")
    return None


@contextmanager
def folder_lock(folder: str, what: str = "run"):
    """Hold the exclusive lock on ``folder`` (created if absent) for the block.

    Parameters
    ----------
    folder : str
        The run, sweep or study folder.
    what : str
        What the folder holds, for the refusal ("run", "sweep", "study").

    Raises
    ------
    GranmechError
        When another process holds the lock (one line, naming it), or the folder
        cannot be created or opened.
    """
    shown = os.path.normpath(folder)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise GranmechError(f"cannot create the {what} folder {shown}: {(exc.strerror or str(exc)).lower()}") from None
    if not os.path.isdir(folder):
        raise GranmechError(f"{shown} is a file, not a folder: choose another folder for the {what}")
    key = os.path.realpath(folder)
    with _guard:
        entry = _held.get(key)
        if entry is not None:
            entry[1] += 1
        else:
            entry = [_acquire(folder, shown, what), 1]
            _held[key] = entry
    try:
        yield
    finally:
        with _guard:
            entry[1] -= 1
            if entry[1] == 0:
                del _held[key]
                if entry[0] is not None:
                    os.close(entry[0])  # (closing the descriptor releases the lock)


def _acquire(folder: str, shown: str, what: str) -> int | None:
    if fcntl is None:  # pragma: no cover
        return None
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError as exc:
        raise GranmechError(f"cannot open the {what} folder {shown}: {(exc.strerror or str(exc)).lower()}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        who = holder(folder)
        raise GranmechError(f"{shown} is in use by another granmech process ({who or 'its process id is not known'}):"
                            f" one process writes a {what} folder at a time; wait for it to end, or stop it") from None
    return fd
