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


def test_symmetric_mode_lu_of_large_tangents_and_its_fallback(monkeypatch):
    """Above SYMMETRIC_ORDER_SIZE a general matrix is factorized without pivoting (the
    symmetric ordering); a matrix that needs pivoting still gets its exact solution."""
    import granmech.mechanics.solvers as solvers

    monkeypatch.setattr(solvers, "SYMMETRIC_ORDER_SIZE", 10)
    monkeypatch.setattr(solvers, "BANDED_WORK", 0.0)  # not the banded path
    monkeypatch.setattr(solvers, "_prefers_dense", lambda m: False)  # nor the dense one
    a = _periodic_grid_laplacian(20)
    rng = np.random.default_rng(3)
    near = a + 0.05 * sp.random(a.shape[0], a.shape[0], density=0.001, random_state=4).multiply(a != 0)
    # zero diagonal entries: no factorization without row interchanges exists
    swap = sp.lil_matrix(a.shape)
    swap[0, 1] = swap[1, 0] = 1.0
    rest = a.tolil()
    rest[:2, :] = 0.0
    rest[:, :2] = 0.0
    needs_pivots = (rest + swap).tocsr()
    for m in (near.tocsr(), needs_pivots):
        b = rng.standard_normal(m.shape[0])
        ref = np.linalg.solve(m.toarray(), b)
        x = solvers.factorize_general(m)(b)
        assert np.abs(x - ref).max() <= 1e-9 * np.abs(ref).max()
