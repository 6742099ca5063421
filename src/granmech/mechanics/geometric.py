"""Geometric stiffness of finite contact forces (Kuhn & Chang 2006), off by default.

The internal force vector ``g = B(x)^T f`` of :func:`~granmech.mechanics.assembly.internal_forces`
depends on the configuration twice: through the contact forces (the contact stiffness,
``B^T K B``) and through the geometry that carries them -- the normal ``n = l/|l|``
along which ``f_n`` acts, the tangent plane ``f_t`` is rotated with, the arms
``r = a n`` of the moments and the branch vectors of the stress.  The second part,
at fixed contact forces, is the geometric stiffness.  For disks and spheres (contact
point on the line of centres, arms ``a_i = R_i - overlap/2``) it depends on the
relative displacement of the centres only:

    dl = (du_j - du_i) - sym(eps) l          (compression-positive strain)
    dn = P dl / |l|,  P = I - n n
    dF = f_n dn - n (f_t . dn)                (f_n fixed, f_t carried with the frame)
    d(a n x F) = (n . dl)/2 (n x f_t) + a (dn x f_t)
    d(l (x) F) = dl (x) F + l (x) dF

so ``K_geo = Gamma L`` with ``Gamma = dg/dl`` per contact and ``L = dl/d(dofs)``.  It is
the derivative of the residual that :class:`~granmech.engines.newton.IncrementSolver`
balances with ``geometric=True`` (forces on the deformed configuration, tangential
forces rotated onto the new tangent planes); compressive forces make it negative along
the transverse relative displacements (the softening of buckling force chains).  It
is not symmetric where tangential forces act.  Its macroscopic block is the derivative
of ``sum_c l (x) f = V sigma``: moduli with it relate increments of ``V sigma`` (the
stress of Eq. 13 times the current volume) to the strain.
"""

from __future__ import annotations

import numpy as np

from ..contacts import ContactSet
from .assembly import Assembly, block_matrix, end_rows
from .kinematics import macro_basis, rotation_arm, rotation_dofs


def _cross_matrix(f: np.ndarray) -> np.ndarray:
    """X(f) with X(f) v = v x f, shape (C, rot, d): minus the transpose of
    :func:`~granmech.mechanics.kinematics.rotation_arm` (w . (v x f) = v . (f x w))."""
    return -rotation_arm(f).transpose(0, 2, 1)


def contact_geometric_terms(contacts: ContactSet, normal_force: np.ndarray, tangential_force: np.ndarray):
    """Per-contact derivatives of the generalised internal forces w.r.t. the branch vector.

    Parameters
    ----------
    contacts : ContactSet
    normal_force : ndarray, shape (C,)
        f_n (N, or N/m in 2D); zero on lost contacts.
    tangential_force : ndarray, shape (C, d)

    Returns
    -------
    gamma_q : ndarray, shape (C, 2(d+rot), d)
        d g / d l for the dofs (u_i, w_i, u_j, w_j) of the contact.
    gamma_e : ndarray, shape (C, d*d, d)
        d g_e / d l for the macroscopic components (g_e,m = l . T_m f).
    """
    n, l = contacts.normal, contacts.branch
    d = n.shape[1]
    length = np.linalg.norm(l, axis=1)
    proj = np.eye(d)[None] - n[:, :, None] * n[:, None, :]
    dn = proj / length[:, None, None]  # dn/dl
    f_t = tangential_force
    force = normal_force[:, None] * n + f_t
    g_f = normal_force[:, None, None] * dn - n[:, :, None] * np.einsum("ca,cab->cb", f_t, dn)[:, None, :]
    x_ft = _cross_matrix(f_t)
    n_x_ft = np.einsum("cra,ca->cr", x_ft, n)  # n x f_t
    moment_dir = 0.5 * n_x_ft[:, :, None] * n[:, None, :]  # (n x f_t) (x) n / 2
    x_dn = np.einsum("cra,cab->crb", x_ft, dn)  # d(n) x f_t
    g_wi = moment_dir + contacts.arm_i[:, None, None] * x_dn
    g_wj = moment_dir + contacts.arm_j[:, None, None] * x_dn
    gamma_q = np.concatenate([g_f, g_wi, -g_f, g_wj], axis=1)  # (C, 2 (d + rot), d)
    basis, _, _ = macro_basis(d)
    # d(l . T_m F)/dl = T_m F + dF^T T_m^T l
    t_f = np.einsum("mab,cb->cma", basis, force)
    t_l = np.einsum("mba,cb->cma", basis, l)  # T_m^T l
    gamma_e = t_f + np.einsum("cma,cab->cmb", t_l, g_f)
    return gamma_q, gamma_e


def geometric_stiffness(contacts: ContactSet, normal_force: np.ndarray, tangential_force: np.ndarray):
    """Geometric stiffness blocks of the whole system (see the module docstring).

    Returns
    -------
    particle : scipy.sparse.csr_matrix, shape (N*(d+rot), N*(d+rot))
    coupling : ndarray, shape (N*(d+rot), d*d)
        d g_q / d e.
    coupling_t : ndarray, shape (N*(d+rot), d*d)
        (d g_e / d q)^T.
    macro : ndarray, shape (d*d, d*d)
        d g_e / d e.
    """
    n_p, d = contacts.n_particles, contacts.dim
    nd = d + rotation_dofs(d)
    active = (normal_force != 0) | np.any(tangential_force != 0, axis=1)
    cs = contacts.subset(active)
    gamma_q, gamma_e = contact_geometric_terms(cs, normal_force[active], tangential_force[active])
    # dl/d(u_i) = -I, dl/d(u_j) = +I: the columns of the two translations
    translation = np.r_[0:d, nd:nd + d]

    def local_of(part):  # (c, 2nd, 2nd), zero in the rotation columns
        out = np.zeros((len(gamma_q[part]), 2 * nd, 2 * nd))
        out[:, :, translation] = np.concatenate([-gamma_q[part], gamma_q[part]], axis=2)
        return out

    particle = block_matrix(cs.i, cs.j, n_p, nd, local_of)
    basis, _, n_sym = macro_basis(d)
    sym = basis.copy()
    sym[n_sym:] = 0.0  # the configuration follows the symmetric strain only
    dl_de = -np.einsum("mab,cb->cam", sym, cs.branch)  # (C, d, m)
    m = d * d
    coupling = end_rows(cs.i, cs.j, n_p, nd, lambda part: np.einsum("cqa,cam->cqm", gamma_q[part], dl_de[part]))

    def local_eq_t(part):  # (d g_e / d q)^T: rows of the translations
        out = np.zeros((len(gamma_e[part]), 2 * nd, m))
        out[:, translation] = np.concatenate([-gamma_e[part], gamma_e[part]], axis=2).transpose(0, 2, 1)
        return out

    coupling_t = end_rows(cs.i, cs.j, n_p, nd, local_eq_t)
    macro = np.einsum("cma,cap->mp", gamma_e, dl_de)
    return particle, coupling, coupling_t, macro


def with_geometric_stiffness(asm: Assembly, contacts: ContactSet, normal_force: np.ndarray,
                             tangential_force: np.ndarray) -> Assembly:
    """``asm`` plus the geometric stiffness of the contact forces (a non-symmetric Assembly)."""
    particle, coupling, coupling_t, macro = geometric_stiffness(contacts, normal_force, tangential_force)
    return Assembly((asm.particle + particle).tocsr(), asm.coupling + coupling, asm.macro + macro, asm.tensor,
                    asm.coupling_eq_t + coupling_t)
