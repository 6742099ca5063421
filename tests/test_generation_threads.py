"""Generation's compiled FIRE loop (granmech.generation.kernels.fire_run): the same
packing, bit for bit, on one thread or two and by its serial or its parallel loops;
its reductions are sums to round-off."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from conftest import P2D, P3D, bonded_law, hm_law, radii_for
from granmech.generation import kernels
from granmech.errors import GranmechError
from granmech.generation.compaction import generate_packing


def _bits(res):
    pk = res.packing
    return (np.ascontiguousarray(pk.positions).tobytes(), np.ascontiguousarray(pk.cell).tobytes(),
            np.ascontiguousarray(res.stress).tobytes())


def _packing(dim, n, law, threads, parallel_from, monkeypatch):
    monkeypatch.setattr(kernels, "PARALLEL_FROM", parallel_from)
    return generate_packing(n, dim, radii_for(dim, n, 5), law, P2D if dim == 2 else P3D, seed=5, threads=threads)


def test_the_machine_has_two_kernel_threads():
    """(The comparisons below need a pool of two: CI's two cores.)"""
    assert numba.config.NUMBA_NUM_THREADS >= 2


# 3D Hertz (compiled law), 2D linear (compiled law); the 2D Hertz-Mindlin law is
# evaluated in NumPy between the kernel's stages (kind < 0)
@pytest.mark.parametrize("dim, n, law", [(3, 60, hm_law(3)), (2, 60, bonded_law()), (2, 50, hm_law(2))],
                         ids=["3d-hertz", "2d-linear", "2d-hertz-mindlin"])
def test_one_thread_two_threads_serial_and_parallel_loops_give_the_same_bits(dim, n, law, monkeypatch):
    serial = _bits(_packing(dim, n, law, 1, 10**12, monkeypatch))
    one = _bits(_packing(dim, n, law, 1, 1, monkeypatch))  # the parallel loops on one thread
    two = _bits(_packing(dim, n, law, 2, 1, monkeypatch))  # ... on two
    assert one == serial
    assert two == serial


def test_the_thread_count_is_checked_before_any_work():
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(GranmechError, match="threads must be a whole number"):
            generate_packing(60, 3, radii_for(3, 60, 0), hm_law(3), P3D, threads=bad)


@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 33, 100, 1001])
def test_ddot_is_the_dot_product_to_round_off(n):
    rng = np.random.default_rng(n)
    x, y = rng.standard_normal(n + 3), rng.standard_normal(n + 3)  # (only the first n entries count)
    exact = math.fsum((x[:n] * y[:n]).tolist())
    bound = 4 * n * np.finfo(float).eps * float(np.abs(x[:n] * y[:n]).sum())
    assert abs(kernels.ddot(x, y, n) - exact) <= bound


@pytest.mark.parametrize("k", [0, 1, 255, 256, 257, 511, 512, 513, 700, 5000])
def test_the_virial_blocks_partition_the_pairs(k):
    starts = kernels.gemm_blocks(k)
    assert starts[0] == 0 and starts[-1] == k
    sizes = np.diff(starts)
    assert (sizes > 0).all() and (sizes <= 2 * kernels.GEMM_Q).all()


def test_each_particle_lists_its_pairs_in_pair_order():
    rng = np.random.default_rng(1)
    n = 30
    i = rng.integers(0, n, 200)
    j = rng.integers(0, n, 200)
    j_ptr, j_idx, i_ptr, i_idx = kernels.pair_lists(i, j, n)
    for k in range(n):
        np.testing.assert_array_equal(j_idx[j_ptr[k]:j_ptr[k + 1]], np.flatnonzero(j == k))
        np.testing.assert_array_equal(i_idx[i_ptr[k]:i_ptr[k + 1]], np.flatnonzero(i == k))
