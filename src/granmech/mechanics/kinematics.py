"""Kinematics shared by both methods: the contact displacement operator B.

The unknowns of a periodic system are the particle translations ``u`` (N, d), the
particle rotations ``w`` (N, 1) in 2D or (N, 3) in 3D, and the macroscopic strain
``e`` -- the non-symmetric strain of Eq. 9 written on a basis of ``d*d`` tensors
``T_m`` (:func:`macro_basis`): ``eps = sum_m e_m T_m``.  The approach of the contact
points of contact c (Eq. 1 plus the uniform part of Eq. 12) is

    d_delta_c = (du_i + dw_i x r_i) - (du_j + dw_j x r_j) + eps^T l_c
              =  B_i dq_i + B_j dq_j + B_e,c de.

Strain is compression positive: ``eps_kl = -du_l/dx_k`` for the symmetric part, and
its skew part is the mean particle rotation in excess of the rigid rotation (Eq. 11).
The work conjugate of ``e_m`` is ``V sigma : T_m`` with the stress of Eq. 13, so the
macroscopic block of the assembled stiffness is ``V T:C:T`` with C of Eq. 8.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def rotation_dofs(dim: int) -> int:
    """Rotational degrees of freedom per particle: 1 in 2D, 3 in 3D."""
    return 1 if dim == 2 else 3


def _voigt(dim: int):
    """The (row, column) of the normal and of the shear components, in Voigt order."""
    if dim == 2:
        return [(0, 0), (1, 1)], [(0, 1)]
    return [(0, 0), (1, 1), (2, 2)], [(1, 2), (2, 0), (0, 1)]


@lru_cache(maxsize=None)
def voigt_pairs(dim: int) -> np.ndarray:
    """(row, column) of each symmetric component of :func:`macro_basis`, shape (n_sym, 2)."""
    normal, shear = _voigt(dim)
    pairs = np.array(normal + shear, dtype=np.int64)
    pairs.setflags(write=False)
    return pairs


@lru_cache(maxsize=None)
def macro_basis(dim: int) -> tuple[np.ndarray, tuple[str, ...], int]:
    """Basis tensors of the non-symmetric macroscopic strain.

    Returns
    -------
    basis : ndarray, shape (d*d, d, d)
        First the symmetric components in Voigt order (2D: xx yy xy; 3D: xx yy zz
        yz zx xy; shear as *engineering* strain, T = (e_k e_l + e_l e_k)/2), then the
        skew components (2D: w_xy; 3D: w_yz w_zx w_xy, T = (e_k e_l - e_l e_k)/2).
    labels : tuple of str
    n_sym : int
        Number of symmetric components, d(d+1)/2.
    """
    axes = "xyz"[:dim]
    normal, shear = _voigt(dim)
    mats, labels = [], []
    for k, l in normal:
        t = np.zeros((dim, dim))
        t[k, l] = 1.0
        mats.append(t)
        labels.append(axes[k] + axes[l])
    for k, l in shear:
        t = np.zeros((dim, dim))
        t[k, l] = t[l, k] = 0.5
        mats.append(t)
        labels.append(axes[k] + axes[l])
    for k, l in shear:
        t = np.zeros((dim, dim))
        t[k, l], t[l, k] = 0.5, -0.5
        mats.append(t)
        labels.append("w_" + axes[k] + axes[l])
    basis = np.array(mats)
    basis.setflags(write=False)
    return basis, tuple(labels), len(normal) + len(shear)


def strain_tensor(e: np.ndarray, dim: int) -> np.ndarray:
    """The d x d strain tensor from macro coordinates ``e`` (d*d,)."""
    basis, _, _ = macro_basis(dim)
    return np.tensordot(np.asarray(e, dtype=float), basis, axes=1)


def macro_coordinates(tensor: np.ndarray) -> np.ndarray:
    """Generalised work-conjugate components ``T_m : tensor`` (d*d,) of a d x d tensor.

    Applied to a stress this gives (sigma_xx, sigma_yy, [sigma_zz,] symmetric shears,
    skew parts); it is the inverse of :func:`strain_tensor` only on the normal
    components (shears are engineering strains), as work conjugacy requires.
    """
    tensor = np.asarray(tensor, dtype=float)
    basis, _, _ = macro_basis(tensor.shape[0])
    return np.tensordot(basis, tensor, axes=([1, 2], [0, 1]))


def rotation_arm(r: np.ndarray) -> np.ndarray:
    """Matrix M(r) with M(r) w = w x r, shape (C, d, rot).

    2D: w is about z, w x r = w (-r_y, r_x).  3D: M(r) = -[r]_x.
    """
    c, d = r.shape
    if d == 2:
        return np.stack([-r[:, 1], r[:, 0]], axis=1)[:, :, None]
    m = np.zeros((c, 3, 3))
    m[:, 0, 1], m[:, 0, 2] = r[:, 2], -r[:, 1]
    m[:, 1, 0], m[:, 1, 2] = -r[:, 2], r[:, 0]
    m[:, 2, 0], m[:, 2, 1] = r[:, 1], -r[:, 0]
    return m


def particle_operators(contact_vector_i: np.ndarray, contact_vector_j: np.ndarray):
    """Per-contact blocks B_i, B_j mapping (du, dw) of i and j to the approach.

    Returns
    -------
    b_i, b_j : ndarray, shape (C, d, d + rot)
    """
    c, d = contact_vector_i.shape
    eye = np.broadcast_to(np.eye(d), (c, d, d))
    b_i = np.concatenate([eye, rotation_arm(contact_vector_i)], axis=2)
    b_j = np.concatenate([-eye, -rotation_arm(contact_vector_j)], axis=2)
    return b_i, b_j


def macro_operator(branch: np.ndarray) -> np.ndarray:
    """B_e per contact: column m is T_m^T l, shape (C, d, d*d)."""
    d = branch.shape[1]
    basis, _, _ = macro_basis(d)
    # (T_m^T l)_a = T_m[b, a] l_b
    return np.einsum("mba,cb->cam", basis, branch)
