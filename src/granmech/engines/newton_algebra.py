"""The linear algebra of Newton's increments: the tangent's factorization (CHOLMOD or
SuperLU, :func:`factorize_tangent`) on its free block, stabilised where a particle is
held by nothing (:func:`stabilised_free_block`), the factor reduced on the kinematic
hypotheses' fields (:func:`reduced_factor`, :func:`project_on_fields`), and the line
search's offset (:func:`line_search_offset`).  The scheme is described in
:mod:`granmech.engines.newton`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..mechanics.assembly import free_block
from ..mechanics.solvers import NotPositiveDefinite, Singular, factorize, factorize_general
from ..mechanics.system import local_mechanism_stabiliser


def reduced_factor(asm, fields: np.ndarray, free_e: np.ndarray, damping: float = 0.0, metric_q=None,
                    metric_e=None):
    """The reduced system of a hypothesis' increment; ``apply(r_q, r_e) -> (dq, de)``.

    With the particle dofs ``dq = Phi da`` (``fields``, shape (N*nd, m)) the tangent on
    the amplitudes and the free strain components is the Galerkin projection

        [[Phi^T K_qq Phi, Phi^T K_qe], [K_eq Phi, K_ee]]   (at most 2 d^2 square),

    solved against ``[Phi^T r_q; r_e]``; ``dq = Phi da`` is returned.  Jacobi-scaled;
    a symmetric tangent by its eigen-decomposition (negative eigenvalues:
    :class:`NotPositiveDefinite`), directions below :data:`RITZ_RCOND` of the largest
    eigenvalue dropped as in the Ritz estimate (:class:`Singular` where the residual
    has a component along them: no equilibrium in the subspace); a non-symmetric one
    by a pseudo-inverse.  ``damping`` adds ``damping * metric`` to the diagonal, the
    amplitudes' metric ``(Phi^2)^T metric_q`` (or the diagonal itself).
    """
    from ..mechanics.local_fluctuations import RITZ_RCOND

    kaa = fields.T @ (asm.particle @ fields)
    kae = fields.T @ asm.coupling[:, free_e]
    kea = asm.coupling_eq_t[:, free_e].T @ fields
    kee = asm.macro[np.ix_(free_e, free_e)]
    matrix = np.block([[kaa, kae], [kea, kee]])
    if damping > 0:
        metric = np.concatenate([np.diag(kaa) if metric_q is None else (fields**2).T @ metric_q,
                                 np.diag(kee) if metric_e is None else metric_e])
        matrix = matrix + damping * np.diag(metric)
    diag = np.abs(np.diag(matrix))
    scale = np.divide(1.0, np.sqrt(diag), out=np.zeros_like(diag), where=diag > 0)
    scaled = matrix * scale[:, None] * scale[None, :]
    m = fields.shape[1]
    if asm.symmetric:
        values, vectors = np.linalg.eigh(0.5 * (scaled + scaled.T))
        top = float(values.max(initial=0.0))
        if values.size and values.min() < -1e-10 * top:
            raise NotPositiveDefinite("reduced tangent not positive definite")
        keep = values > RITZ_RCOND * top
        inverse = (vectors[:, keep] / values[keep]) @ vectors[:, keep].T
        null = vectors[:, ~keep]
    else:
        inverse = np.linalg.pinv(scaled, rcond=RITZ_RCOND)
        null = None
    if not np.all(np.isfinite(inverse)):
        raise Singular("non-finite reduced solution")

    def apply(r_q, r_e):
        rhs = scale * np.concatenate([fields.T @ r_q, r_e])
        if null is not None and null.size and np.abs(null.T @ rhs).max() > 1e-8 * max(np.abs(rhs).max(), 1e-300):
            raise Singular("no equilibrium in the subspace of the fields (a mechanism)")
        x = scale * (inverse @ rhs)
        return fields @ x[:m], x[m:]

    return apply


def weights_of_fields(fields: np.ndarray, n: int, nd: int, d: int, mean_radius: float) -> np.ndarray:
    """Per column of Phi, ``sum |Phi|`` with rotations times the mean radius: the
    projected residual ``Phi^T r`` over ``mean force x weights`` is a weighted mean of
    the particles' relative imbalances (shape (m,); at least 1e-300)."""
    arm = np.where(np.arange(nd) < d, 1.0, mean_radius)
    return np.maximum(np.einsum("pkm,k->m", np.abs(fields.reshape(n, nd, -1)), arm), 1e-300)


def project_on_fields(fields: np.ndarray, q: np.ndarray, n: int, nd: int, d: int, mean_radius: float) -> np.ndarray:
    """The part of ``q`` in ``span(fields)`` (least squares, rotations times the mean
    radius): the last increment's fluctuations as a predictor in this one's fields."""
    if fields.shape[1] == 0:
        return np.zeros_like(q)
    arm = np.tile(np.where(np.arange(nd) < d, 1.0, mean_radius), n)
    amplitudes, *_ = np.linalg.lstsq(fields * arm[:, None], q * arm, rcond=None)
    return fields @ amplitudes


def stabilised_free_block(asm, free: np.ndarray) -> sp.csr_matrix:
    """K_qq on the dofs ``free``, its particles' local zero modes stabilised
    (:func:`local_mechanism_stabiliser`)."""
    stabiliser = local_mechanism_stabiliser(asm.particle, asm.n_particles, asm.dofs_per_particle)
    return free_block(asm.particle, free, stabiliser)


def factorize_tangent(kqq: sp.spmatrix, symmetric: bool, backend: str | None):
    """``solve(b)``: Cholesky for a symmetric tangent (raises NotPositiveDefinite), LU
    otherwise (raises Singular)."""
    return factorize(kqq, backend) if symmetric else factorize_general(kqq)


#: The line search's interpolated step is kept this fraction of the bracket away from
#: its ends (see IncrementSolver._line_search)
LS_GUARD = 0.1


def line_search_offset(q, e, free_q, free_e, dq, de, t):
    q_t = q.copy()
    q_t[free_q] += t * dq
    e_t = e.copy()
    e_t[free_e] += t * de
    return q_t, e_t
