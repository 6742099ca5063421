"""The banded backend (reverse Cuthill-McKee reordering, LAPACK band factorizations)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from granmech.mechanics.solvers import NotPositiveDefinite, Singular, _Band, factorize, factorize_general


def _periodic_grid_laplacian(m: int, shift: float = 0.1) -> sp.csr_matrix:
    """SPD matrix of a periodic m x m grid (the sparsity of a periodic disk packing)."""
    one = sp.diags([np.ones(m - 1), np.ones(m - 1)], [-1, 1], shape=(m, m)).tolil()
    one[0, m - 1] = one[m - 1, 0] = 1.0
    ring = sp.eye(m) * 2 - one.tocsr()
    lap = sp.kron(ring, sp.eye(m)) + sp.kron(sp.eye(m), ring)
    rng = np.random.default_rng(0)
    perm = rng.permutation(m * m)  # random numbering, as a generated packing has
    return (lap + shift * sp.eye(m * m)).tocsr()[perm][:, perm]


def test_banded_cholesky_and_lu_solve_to_round_off():
    a = _periodic_grid_laplacian(20)
    band = _Band(a)
    assert band.width < 0.25 * a.shape[0]  # the reordering found a narrow band
    b = np.random.default_rng(1).standard_normal((a.shape[0], 3))
    ref = np.linalg.solve(a.toarray(), b)
    for solve in (factorize(a, "banded"), band.lu()):
        assert np.abs(solve(b) - ref).max() <= 1e-12 * np.abs(ref).max()
    # non-symmetric: LU with pivoting
    ns = a + sp.random(a.shape[0], a.shape[0], density=0.002, random_state=2).multiply(a != 0)
    ref = np.linalg.solve(ns.toarray(), b[:, 0])
    x = factorize_general(ns)(b[:, 0])
    assert np.abs(x - ref).max() <= 1e-10 * np.abs(ref).max()


def test_banded_backend_reports_indefinite_and_singular_matrices():
    a = _periodic_grid_laplacian(12, shift=-0.5)  # indefinite: eigenvalues from -0.5
    with pytest.raises(NotPositiveDefinite):
        factorize(a, "banded")
    # two unknowns coupled only to each other by [[1, 1], [1, 1]]: an exactly zero pivot
    singular = _periodic_grid_laplacian(12).tolil()
    singular[:2, :] = 0.0
    singular[:, :2] = 0.0
    singular[:2, :2] = 1.0
    with pytest.raises(Singular):
        _Band(singular.tocsr()).lu()
