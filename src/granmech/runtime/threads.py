"""One BLAS thread for every computation whose result granmech records.

OpenBLAS splits a dense factorization over its threads, and the split changes the
order of the sums: with two threads instead of one the banded Cholesky and LU of the
Newton tangents (:class:`granmech.mechanics.solvers._Band`: LAPACK ``dpbtrf`` and
``dgbtrf``), the dense ones (``cho_factor``) and the fronts of the nested-dissection
factorization of large packings (:mod:`granmech.mechanics.dissection`) differ in their
last bits.  A frictional path amplifies them: measured on preset A (Hertz-Mindlin,
15 stress increments from 17.25 kPa), stress_yy differed by up to 4 % and strain_xx by
28 % between one and two threads; on 80 disks, 8 increments, by round-off (1e-14 to
1e-16, stress_xy 7e-5).  So every entry point that computes a recorded result --
:func:`granmech.runs.runner.run` and the replay :func:`granmech.runs.replay.materialize`,
:func:`granmech.runs.loading.run_path`, the increment solvers' ``step`` and ``relax``,
:func:`granmech.generation.compaction.generate_packing` and ``confinement.confine``, the moduli estimates --
runs under :class:`one_blas_thread`, whatever ``OPENBLAS_NUM_THREADS`` says: a run
from Python is bit for bit the run of the command line.  One thread is also the
faster on these many small factorizations (2x to 12x on a 2-core machine).

:func:`environment` is what a replay needs to match (the BLAS thread count and the
versions of the libraries), written with each run (``segments.json``).

``threadpoolctl`` is imported on first use (not with granmech).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

#: The BLAS threads every pinned computation runs with
BLAS_THREADS = 1

_lock = threading.Lock()
_depth = 0  # pinned computations in progress (any thread: the BLAS setting is per process)
_limiter = None  # threadpoolctl's limiter of the outermost one: restores the thread counts
_controller = None


def _blas():
    """threadpoolctl's controller of the BLAS libraries loaded (numpy's and SciPy's)."""
    global _controller
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - a declared dependency
            from ..errors import GranmechError

            raise GranmechError("threadpoolctl is not installed (granmech needs it to compute with one BLAS "
                                "thread): pip install threadpoolctl") from None
        import numpy  # noqa: F401  (loads numpy's BLAS)
        import scipy.linalg  # noqa: F401  (and SciPy's)

        _controller = ThreadpoolController().select(user_api="blas")
    return _controller


class one_blas_thread(contextlib.ContextDecorator):
    """Context manager and decorator: the BLAS libraries run :data:`BLAS_THREADS`
    thread(s) inside, and get their thread counts back at the end of the outermost one.

    Nested or concurrent uses (threads of one process share the BLAS setting) cost a
    lock and a counter; the outermost about 20 us.  ``with one_blas_thread(): ...`` or
    ``@one_blas_thread()``.
    """

    def __enter__(self):
        global _depth, _limiter
        with _lock:
            if _depth == 0:
                _limiter = _blas().limit(limits=BLAS_THREADS)
            _depth += 1
        return self

    def __exit__(self, *exc):
        global _depth, _limiter
        with _lock:
            _depth -= 1
            if _depth == 0:
                limiter, _limiter = _limiter, None
                limiter.restore_original_limits()
        return False


def blas_threads() -> int:
    """The BLAS threads in effect now (the largest count of the libraries loaded)."""
    return max((lib.num_threads for lib in _blas().lib_controllers), default=1)


def _version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def environment() -> dict:
    """What a replay must match to give a run's results bit for bit: ``blas_threads``
    (in effect now: called inside :class:`one_blas_thread`, :data:`BLAS_THREADS`),
    ``blas`` (the BLAS libraries, e.g. ``"openblas 0.3.30"``) and ``versions`` of
    granmech, Python and the numerical libraries."""
    import platform

    from ..version import __version__

    versions = {"granmech": __version__, "python": platform.python_version()}
    for name in ("numpy", "scipy", "numba", "cholespy"):
        versions[name] = _version(name)
    libs = sorted({f"{lib.internal_api} {lib.version}" for lib in _blas().lib_controllers})
    return {"blas_threads": blas_threads(), "blas": libs, "versions": versions}


def environment_differences(recorded: dict | None, current: dict) -> list[str]:
    """What differs between a recorded :func:`environment` and ``current``, in words
    (e.g. ``"2 BLAS threads (now 1)"``, ``"numpy 1.26.4 (now 2.1.0)"``); empty when
    nothing does or nothing was recorded (a run folder of an earlier version)."""
    if not isinstance(recorded, dict):
        return []
    out = []
    if "blas_threads" in recorded and recorded["blas_threads"] != current.get("blas_threads"):
        out.append(f"{recorded['blas_threads']} BLAS threads (now {current.get('blas_threads')})")
    if "blas" in recorded and recorded["blas"] != current.get("blas"):
        out.append(f"BLAS {', '.join(recorded['blas'] or ['none'])} (now {', '.join(current.get('blas') or ['none'])})")
    now = current.get("versions", {})
    for name, version in (recorded.get("versions") or {}).items():
        if version != now.get(name):
            out.append(f"{name} {version} (now {now.get(name)})")
    return out


# ------------------------------------------------------------------ compiled kernels' threads
#: numba's threading layers in the order granmech asks for them (numba's own order is
#: tbb, omp, workqueue): OpenMP first.  Measured on the 2-core development machine with
#: Debian's libtbb 2021.8 installed (YADE depends on it), numba 0.68: a parallel loop of
#: 5000 entries took 74 us on one thread, 136 us on two under TBB (265 us of CPU: its
#: workers spin and wait for each other) and 37 us under OpenMP; the relaxation engine on
#: YADE's 1000 spheres to 0.2 % took 41 s of CPU on two threads under TBB and 6.0 s
#: under OpenMP (5.6 s on one thread).  The results are the same bits on any layer.
THREADING_LAYERS = ("omp", "tbb", "workqueue")


def prefer_openmp() -> None:
    """Ask numba for the layers of :data:`THREADING_LAYERS` in that order, unless the
    user chose (``NUMBA_THREADING_LAYER`` or ``NUMBA_THREADING_LAYER_PRIORITY`` set).

    Called when granmech is imported, before any parallel kernel has run; the
    environment variable carries the choice to worker processes.  Once numba has started
    its threads the layer is fixed, and this changes nothing."""
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return
    os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = " ".join(THREADING_LAYERS)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # (numba imported already: it read the environment then)
        config.THREADING_LAYER_PRIORITY = list(THREADING_LAYERS)


#: What ``threads`` means when it is not given: every usable core (:func:`default_threads`)
DEFAULT_THREADS = None


def default_threads() -> int:
    """The threads of the compiled kernels when none are asked for: every core this
    process may run on (:func:`granmech.runtime.parallel.usable_cores`), at most numba's pool."""
    from .parallel import usable_cores

    return max(1, min(usable_cores(), _numba_pool()))


def _numba_pool() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def check_threads(threads, where: str = "threads") -> int:
    """``threads`` as a count of kernel threads: None for :func:`default_threads`, else an
    integer of at least 1 (refused otherwise, in one line); more than numba's pool
    (``NUMBA_NUM_THREADS``, the cores at start-up) is capped to it."""
    from ..errors import GranmechError

    if threads is None:
        return default_threads()
    if isinstance(threads, bool) or not isinstance(threads, (int,)) or threads < 1:
        raise GranmechError(f"{where} must be a whole number of at least 1, got {threads!r}")
    return min(int(threads), _numba_pool())


class kernel_threads(contextlib.ContextDecorator):
    """Context manager: the parallel compiled kernels (numba ``prange``: the relaxation
    engine's force loop and integrator, generation's FIRE) run on ``threads`` threads
    inside (None: :func:`default_threads`), and the caller's count is restored at the end.

    The kernels' results do not depend on the count: every parallel loop writes its own
    entries only (a contact's forces, a particle's sums gathered over its contacts in a
    fixed order) and every sum over contacts or particles is taken in one fixed order, so
    a run on 1, 2 or 16 threads gives the same bits.  numba's setting is per thread of the
    process, so concurrent callers do not interfere."""

    def __init__(self, threads=None):
        self.threads = check_threads(threads)

    def __enter__(self):
        import numba

        self._before = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        return self

    def __exit__(self, *exc):
        import numba

        numba.set_num_threads(self._before)
        return False
