"""Global stiffness assembly straight into CSR, and the conjugate-gradient backend."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from granmech.contacts import ContactSet
from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import LinearBonded, contact_stiffness_matrices
from granmech.mechanics.assembly import assemble, free_block
from granmech.mechanics.kinematics import macro_operator, particle_operators, rotation_dofs
from granmech.mechanics.system import free_particle_dofs
from granmech.mechanics.solvers import NotPositiveDefinite, factorize

BONDED = LinearBonded(1.75e6, 8.8e5)


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def packing(request):
    d = request.param
    if d == 2:
        res = generate_packing(60, 2, make_radii(60, 2, 0.0127, 1 / 1.4, 0.5), BONDED, 17.25e3, seed=5)
    else:
        res = generate_packing(50, 3, make_radii(50, 3, 6e-4), BONDED, 69e3, seed=6)
    return res.packing, res.contacts, res.state


def _coo_reference(contacts, kmat, gmat=None):
    """K_qq as the sum of every contact's local B^T K B through COO triplets, and
    K_qe, K_eq^T by a bincount of every contact's B^T K B_e (and B^T K^T B_e)."""
    n, d = contacts.n_particles, contacts.dim
    nd = d + rotation_dofs(d)
    keep = kmat.reshape(len(kmat), -1).any(axis=1)
    if gmat is not None:
        keep |= gmat.reshape(len(gmat), -1).any(axis=1)
    contacts, kmat = contacts.subset(keep), kmat[keep]
    b = np.concatenate(particle_operators(contacts.contact_vector_i, contacts.contact_vector_j), axis=2)
    local = np.einsum("cda,cde,ceb->cab", b, kmat, b)
    if gmat is not None:
        rot = nd - d
        sel = np.zeros((2 * nd, rot))
        sel[d:nd] = np.eye(rot)
        sel[nd + d:] = -np.eye(rot)
        local += np.einsum("ar,crs,bs->cab", sel, gmat[keep], sel)
    idx = np.concatenate([contacts.i[:, None] * nd + np.arange(nd), contacts.j[:, None] * nd + np.arange(nd)], axis=1)
    rows = np.broadcast_to(idx[:, :, None], local.shape).ravel()
    cols = np.broadcast_to(idx[:, None, :], local.shape).ravel()
    kqq = sp.coo_matrix((local.ravel(), (rows, cols)), shape=(n * nd, n * nd)).tocsr()
    be = macro_operator(contacts.branch)

    def coupling(k):
        local_qe = np.einsum("cda,cde,cem->cam", b, k, be)
        return np.stack([np.bincount(idx.ravel(), local_qe[:, :, m].ravel(), minlength=n * nd)
                         for m in range(be.shape[2])], axis=1)

    return kqq, coupling(kmat), coupling(kmat.transpose(0, 2, 1))


def _with_repeats(contacts: ContactSet, every: int) -> ContactSet:
    """The contact set with every ``every``-th contact listed twice (a pair that
    touches through two periodic images adds two blocks at the same place)."""
    rep = np.concatenate([np.arange(contacts.n_contacts), np.arange(0, contacts.n_contacts, every)])
    return ContactSet(contacts.i[rep], contacts.j[rep], contacts.shift[rep], contacts.branch[rep],
                      contacts.normal[rep], contacts.overlap[rep], contacts.arm_i[rep], contacts.arm_j[rep],
                      contacts.n_particles)


@pytest.mark.parametrize("case", ["bonded", "general", "repeated"])
def test_direct_csr_assembly_equals_coo_assembly(packing, case):
    """The CSR built from the block pattern has exactly the pattern of the COO sum of the
    contacts' full 2nd x 2nd local blocks (explicit zeros included, sorted indices) and
    its values to 1e-14 -- for symmetric stiffnesses, non-symmetric ones with lost
    contacts and rotational springs, and contacts that share a block."""
    pk, cs, st = packing
    d = pk.dim
    kn, kt = BONDED.stiffness(st, cs, pk.radii)
    kmat = contact_stiffness_matrices(kn, kt, cs.normal)
    gmat = None
    if case == "general":
        rng = np.random.default_rng(7)
        kmat = kmat + 0.1 * np.abs(kmat).max() * rng.standard_normal(kmat.shape)
        kmat[rng.random(len(kmat)) < 0.2] = 0.0  # lost contacts
        rot = rotation_dofs(d)
        g = rng.standard_normal((len(kmat), rot, rot))
        gmat = 1e-6 * g @ g.transpose(0, 2, 1)
        gmat[rng.random(len(gmat)) < 0.5] = 0.0
    if case == "repeated":
        cs = _with_repeats(cs, 3)
        kmat = np.concatenate([kmat, kmat[::3]])
    asm = assemble(cs, kmat, pk.volume, gmat)
    ref, ref_qe, ref_eq_t = _coo_reference(cs, kmat, gmat)
    kqq = asm.particle
    assert kqq.shape == ref.shape and kqq.nnz == ref.nnz
    assert np.array_equal(kqq.indptr, ref.indptr) and np.array_equal(kqq.indices, ref.indices)
    assert kqq.has_canonical_format
    assert np.abs(kqq.data - ref.data).max() <= 1e-14 * np.abs(ref.data).max()
    assert np.abs(asm.coupling - ref_qe).max() <= 1e-14 * np.abs(ref_qe).max()
    assert asm.symmetric == (case != "general")
    if not asm.symmetric:
        assert np.abs(asm.coupling_t - ref_eq_t).max() <= 1e-14 * np.abs(ref_eq_t).max()


@pytest.mark.parametrize("case", ["bonded", "general"])
def test_the_macroscopic_assembly_alone_is_the_full_ones_macroscopic_blocks(packing, case):
    """particles=False (uniform strain: no particle dof free) assembles the same K_ee and
    C (bit for bit) and leaves K_qq and K_qe without an entry."""
    pk, cs, st = packing
    kn, kt = BONDED.stiffness(st, cs, pk.radii)
    kmat = contact_stiffness_matrices(kn, kt, cs.normal)
    if case == "general":
        kmat = kmat + 0.1 * np.abs(kmat).max() * np.random.default_rng(3).standard_normal(kmat.shape)
    full, macro = assemble(cs, kmat, pk.volume), assemble(cs, kmat, pk.volume, particles=False)
    assert np.array_equal(full.macro, macro.macro) and np.array_equal(full.tensor, macro.tensor)
    assert macro.symmetric == full.symmetric == (case == "bonded")
    assert macro.particle.shape == full.particle.shape and macro.particle.nnz == 0
    assert macro.coupling.shape == full.coupling.shape and not np.any(macro.coupling)
    assert macro.coupling_eq_t.shape == full.coupling_eq_t.shape and not np.any(macro.coupling_eq_t)


def _particle_blocks_of(kqq, n: int, nd: int, every: int) -> sp.csr_matrix:
    """Random symmetric nd x nd diagonal blocks on every ``every``-th particle (like the
    local mechanism stabiliser), of the scale of K."""
    rng = np.random.default_rng(8)
    blocks = [rng.standard_normal((nd, nd)) if p % every == 0 else np.zeros((nd, nd)) for p in range(n)]
    out = sp.block_diag([1e-3 * np.abs(kqq.data).max() * (b + b.T) for b in blocks], format="csr")
    out.eliminate_zeros()
    return out


@pytest.mark.parametrize("add", ["none", "empty", "stabiliser", "cancelling", "unsorted"])
def test_free_block_equals_sum_then_slices(packing, add):
    """``free_block(K, free, A)`` is ``(K + A)[free][:, free]``: the same pattern (explicit
    zeros dropped, as by SciPy's sum, also without ``A``) and the same values, bit for bit."""
    pk, cs, st = packing
    d, n = pk.dim, pk.n_particles
    nd = d + rotation_dofs(d)
    kn, kt = BONDED.stiffness(st, cs, pk.radii)
    kt = np.where(np.arange(len(kt)) % 4 == 0, 0.0, kt)  # some frictionless contacts
    kqq = assemble(cs, contact_stiffness_matrices(kn, kt, cs.normal), pk.volume).particle
    _, free = free_particle_dofs(cs, kn, kt, True)
    extra = {"none": None, "unsorted": None, "empty": sp.csr_matrix(kqq.shape),
             "stabiliser": _particle_blocks_of(kqq, n, nd, every=7),
             "cancelling": sp.csr_matrix(-sp.diags(kqq.diagonal() * (np.arange(n * nd) % 5 == 0)))}[add]
    full = kqq if extra is None else kqq + extra
    expected = full[free][:, free]
    expected.eliminate_zeros()  # no sum: the zeros of the block pattern are dropped all the same
    if add == "unsorted":  # every row's entries in reverse order: canonical output all the same
        kqq = kqq.copy()
        for row in range(kqq.shape[0]):
            part = slice(kqq.indptr[row], kqq.indptr[row + 1])
            kqq.indices[part], kqq.data[part] = kqq.indices[part][::-1].copy(), kqq.data[part][::-1].copy()
        kqq.has_sorted_indices = False
    got = free_block(kqq, free, extra)
    assert got.has_canonical_format
    assert got.shape == expected.shape and got.nnz == expected.nnz
    assert np.array_equal(got.indptr, expected.indptr) and np.array_equal(got.indices, expected.indices)
    assert np.array_equal(got.data, expected.data)


def _spd(n: int, seed: int) -> sp.csr_matrix:
    """A sparse SPD matrix with a spread of diagonal scales (a 1D chain plus a ridge)."""
    rng = np.random.default_rng(seed)
    main = 2.0 + rng.random(n)
    off = -0.9 * np.ones(n - 1)
    scale = sp.diags(10.0 ** rng.uniform(-2, 2, n))
    chain = sp.diags([off, main, off], [-1, 0, 1])
    return sp.csr_matrix(scale @ chain @ scale)


def test_conjugate_gradients_columns_solve_each_to_tolerance():
    """Every column of a block right-hand side is solved to ``|r| <= 1e-10 |b|``, the
    same as on its own; a zero column gives zero."""
    a = _spd(400, 1)
    rng = np.random.default_rng(2)
    b = rng.standard_normal((400, 3))
    b[:, 1] *= 1e-8  # very different scales stop at different iterations
    b = np.concatenate([b, np.zeros((400, 1))], axis=1)
    solve = factorize(a, "cg")
    x = solve(b)
    assert x.shape == b.shape
    for k in range(3):
        assert np.linalg.norm(b[:, k] - a @ x[:, k]) <= 1.1e-10 * np.linalg.norm(b[:, k])
        alone = solve(b[:, k])
        assert np.abs(alone - x[:, k]).max() <= 1e-12 * np.abs(alone).max()
    assert not x[:, 3].any()
    exact = np.linalg.solve(a.toarray(), b[:, 0])
    assert np.abs(x[:, 0] - exact).max() <= 1e-6 * np.abs(exact).max()


def test_conjugate_gradients_reject_an_indefinite_matrix():
    """Positive diagonal, negative curvature: [[1, 2], [2, 1]] blocks (eigenvalues 3, -1)."""
    a = sp.block_diag([np.array([[1.0, 2.0], [2.0, 1.0]])] * 20, format="csr")
    b = np.tile([1.0, -1.0], 20)
    with pytest.raises(NotPositiveDefinite):
        factorize(a, "cg")(b)
    with pytest.raises(NotPositiveDefinite):
        factorize(a, "cg")(np.stack([b, np.ones(40)], axis=1))
