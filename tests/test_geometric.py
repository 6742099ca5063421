"""Geometric stiffness of finite contact forces (Kuhn & Chang 2006)."""

from __future__ import annotations

import numpy as np
import pytest

from granmech.contacts import refresh_geometry
from granmech.laws.base import ContactState
from granmech.mechanics.assembly import internal_forces
from granmech.mechanics.geometric import geometric_stiffness
from granmech.mechanics.kinematics import macro_basis, rotation_dofs, strain_tensor


def _random_forces(cs, seed):
    """Positive normal forces and tangential forces in the tangent planes."""
    rng = np.random.default_rng(seed)
    fn = rng.uniform(1.0, 5.0, cs.n_contacts)
    ft = rng.standard_normal((cs.n_contacts, cs.dim))
    ft -= np.sum(ft * cs.normal, axis=1)[:, None] * cs.normal
    return fn, 0.3 * ft


def _internal(pk, cs, fn, ft, q, e):
    """g on the configuration moved by (q, e): forces of fixed f_n and |f_t|, carried
    onto the new normals (what the increment solver balances with geometric=True)."""
    d = pk.dim
    eps = strain_tensor(e, d)
    moved = pk.deformed(np.eye(d) - 0.5 * (eps + eps.T), q[:, :d])
    cs_new = refresh_geometry(moved, cs)
    st = ContactState(fn, ft, np.zeros(len(fn), bool), np.zeros(len(fn), bool)).rotated_to(cs_new.normal)
    g_q, g_e = internal_forces(cs_new, st.forces(cs_new.normal), moved.volume)
    return np.concatenate([g_q, g_e])


@pytest.mark.parametrize("which", ["gen2d_bonded", "gen3d_bonded"])
def test_geometric_stiffness_is_the_derivative_of_the_internal_forces(which, request):
    """K_geo v equals the central difference of g along v (every block: particles,
    particle-cell and cell), for random directions of all unknowns."""
    res = request.getfixturevalue(which)
    pk, cs = res.packing, res.contacts
    d, n = pk.dim, pk.n_particles
    nd = d + rotation_dofs(d)
    fn, ft = _random_forces(cs, 0)
    particle, coupling, coupling_t, macro = geometric_stiffness(cs, fn, ft)
    full = np.block([[particle.toarray(), coupling], [coupling_t.T, macro]])
    _, _, n_sym = macro_basis(d)
    rng = np.random.default_rng(1)
    scale_q = 1e-6 * float(pk.radii.mean())
    for _ in range(3):
        v_q = rng.standard_normal((n, nd)) * scale_q
        v_e = rng.standard_normal(d * d) * 1e-6
        v_e[n_sym:] = 0.0  # the configuration follows the symmetric strain
        h = 1.0  # displacements of 1e-6 R: round-off and truncation both ~1e-9 relative
        fd = (_internal(pk, cs, fn, ft, h * v_q, h * v_e) - _internal(pk, cs, fn, ft, -h * v_q, -h * v_e)) / (2 * h)
        got = full @ np.concatenate([v_q.ravel(), v_e])
        assert np.abs(got - fd).max() <= 1e-6 * np.abs(fd).max()
        assert np.abs(fd).max() > 0
    # compressive normal forces soften the transverse relative motion: with f_t = 0 the
    # particle block is negative semi-definite on the translations
    particle0 = geometric_stiffness(cs, fn, np.zeros_like(ft))[0].toarray()
    trans = (np.arange(n * nd) % nd) < d
    block = particle0[np.ix_(trans, trans)]
    assert np.abs(block - block.T).max() <= 1e-12 * np.abs(block).max()
    assert np.linalg.eigvalsh(block).max() <= 1e-12 * np.abs(block).max()


@pytest.mark.parametrize("which", ["gen2d_bonded", "gen3d_bonded"])
def test_relaxed_moduli_with_geometric_stiffness_predict_the_geometric_increment(which, request):
    """The Schur complement with the geometric stiffness is the tangent of the simulation
    balanced on the deformed configuration (``geometric=True``): a strain increment of
    1e-7 changes V sigma by (relaxed stiffness) x (strain) to 1e-6, while the moduli
    without it are off by the geometric effect (O(overlap / branch) of the stiffness)."""
    from granmech.laws import LinearBonded
    from granmech.mechanics.kinematics import macro_coordinates
    from granmech.engines.newton import IncrementSolver
    from granmech.hypotheses.simulation import relaxed_macro_stiffness
    from granmech.mechanics.system import Control, start_state

    res = request.getfixturevalue(which)
    law = LinearBonded(17.5e5, 8.8e5)
    d = res.packing.dim
    solver = IncrementSolver(law, "simulation", tolerance=1e-12, geometric=True, max_iterations=200)
    ss0, rec = solver.step(start_state(res.packing, res.contacts, res.state), Control.stress_path(d, {}))
    assert rec.converged  # balanced on its own geometry first
    _, labels, n_sym = macro_basis(d)
    de = 1e-7 * np.random.default_rng(0).standard_normal(n_sym)
    ss1, rec = solver.step(ss0, Control.mixed(d, {}, dict(zip(labels[:n_sym], de))))
    assert rec.converged
    # Newton with the geometric stiffness in the tangent (without it: 5 iterations in 2D)
    assert rec.iterations <= 2
    d_vs = (macro_coordinates(ss1.stress * ss1.packing.volume) - macro_coordinates(ss0.stress * ss0.packing.volume))
    d_vs = d_vs[:n_sym]
    with_geo, _ = relaxed_macro_stiffness(ss0.packing, ss0.contacts, ss0.contact_state, law, geometric=True)
    plain, _ = relaxed_macro_stiffness(ss0.packing, ss0.contacts, ss0.contact_state, law)
    err_geo = np.abs(d_vs - with_geo @ de).max() / np.abs(d_vs).max()
    err_plain = np.abs(d_vs - plain @ de).max() / np.abs(d_vs).max()
    assert err_geo <= 1e-6
    assert err_geo <= 1e-2 * err_plain
