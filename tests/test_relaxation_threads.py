"""The relaxation engine's parallel loops (granmech.engines.relaxation_forces._forces3,
_advance): the same path, bit for bit, on one thread or two; solver.threads and
--threads checked in one line."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from conftest import cli_result
from granmech.errors import GranmechError
from granmech.runs.loading import CompressionPath, run_path
from granmech.engines import relaxation_integrator
from granmech.engines.relaxation import RelaxationSolver
from test_relaxation import GLASS, yade_state  # noqa: F401  (a fixture)


def _bits(ss, records):
    arrays = [ss.packing.positions, ss.stress, ss.strain, ss.rotation, ss.contact_state.normal_force,
              ss.contact_state.tangential_force, ss.contact_state.sliding, ss.contacts.keys()]
    return [np.ascontiguousarray(a).tobytes() for a in arrays] + [[r.iterations for r in records]]


@pytest.fixture(scope="module")
def paths(yade_state):  # noqa: F811  (test_relaxation's fixture, imported)
    """The 100-sphere YADE packing to 69 kPa and 3e-4 of axial strain on 1 and 2
    threads, every pair count parallel (PAIRS_PER_THREAD = 1)."""
    assert numba.config.NUMBA_NUM_THREADS >= 2  # (CI's two cores: otherwise 2 would mean 1)
    mp = pytest.MonkeyPatch()
    mp.setattr(relaxation_integrator, "PAIRS_PER_THREAD", 1)
    try:
        out = {}
        for threads in (1, 2):
            assert relaxation_integrator.kernel_threads_for(threads, len(yade_state.contacts.i) + 100) == threads
            ss, ds, records = run_path(RelaxationSolver(GLASS, threads=threads), yade_state,
                                       CompressionPath(69e3, control="strain", increment=1e-4, max_axial_strain=3e-4))
            assert ds.status.startswith("reached axial strain")
            out[threads] = (ss, records)
    finally:
        mp.undo()
    return out


def test_one_and_two_threads_give_the_same_bits(paths):
    ss1, rec1 = paths[1]
    ss2, rec2 = paths[2]
    assert _bits(ss1, rec1) == _bits(ss2, rec2)
    # the path is a frictional one: its tangential forces are not all zero
    assert np.abs(ss1.contact_state.tangential_force).max() > 0


def test_small_packings_run_on_fewer_threads():
    assert relaxation_integrator.kernel_threads_for(2, 3999) == 1
    assert relaxation_integrator.kernel_threads_for(2, 4000) == 2
    assert relaxation_integrator.kernel_threads_for(1, 10**6) == 1
    assert relaxation_integrator.kernel_threads_for(2, 0) == 1


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "2"])
def test_the_solvers_thread_count_is_refused_in_one_line(bad):
    with pytest.raises(GranmechError, match="threads must be a whole number of at least 1"):
        RelaxationSolver(GLASS, threads=bad)


def test_solver_threads_in_a_configuration_is_checked(tmp_path):
    from granmech.runs.config import config_from_dict

    (tmp_path / "p.npz").write_bytes(b"")  # (a file is all the schema asks for)
    base = {"packing": {"file": "p.npz"}, "law": {"name": "hertz-mindlin", "shear_modulus": 29e9,
                                                    "poisson_ratio": 0.2, "friction_angle": 15.0},
            "loading": {"confinement": 69e3, "control": "strain", "increment": 1e-4, "max_axial_strain": 1e-3}, "output": {"folder": "out"}}
    cfg = config_from_dict({**base, "solver": {"engine": "relaxation", "threads": 2}}, str(tmp_path))
    assert cfg.threads == 2
    for bad in (0, 1.5, True):
        with pytest.raises(GranmechError, match="solver.threads"):
            config_from_dict({**base, "solver": {"engine": "relaxation", "threads": bad}}, str(tmp_path))


@pytest.mark.parametrize("command", ["run", "pack"])
def test_the_command_line_refuses_a_thread_count_of_zero(capsys, command):
    argv = ["run", "c.toml"] if command == "run" else ["pack", "--preset", "C", "-o", "x.npz"]
    code, _, err = cli_result(capsys, *argv, "--threads", "0")
    assert code == 2
    assert "--threads: must be a whole number of at least 1, got '0'" in err


_LAYER = """
import numba, numpy as np
import granmech  # (asks numba for its threading layers: granmech.runtime.threads.prefer_openmp)
from numba import njit, prange

@njit(parallel=True)
def twice(a):
    for i in prange(a.shape[0]):
        a[i] *= 2.0

a = np.ones(4)
twice(a)
print(numba.threading_layer(), a.sum())
"""


def _omp_available():
    try:
        import numba.np.ufunc.omppool  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("chosen", [None, "workqueue"])
def test_the_threading_layer_is_openmp_unless_the_user_chose(chosen):
    """granmech asks numba for OpenMP before TBB (numba's first choice), whose workers made two
    threads several times slower than one here; a layer the user names is kept."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")}
    if chosen:
        env["NUMBA_THREADING_LAYER"] = chosen
    out = subprocess.run([sys.executable, "-c", _LAYER], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    layer, total = out.stdout.split()
    assert float(total) == 8.0
    if chosen:
        assert layer == chosen
    elif _omp_available():
        assert layer == "omp"
    else:
        assert layer in ("tbb", "workqueue")
