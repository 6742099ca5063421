"""Stiffness estimates between the bounds (issue 14): static, particle, pair.

Facts checked, each of which could fail:

* lattices whose particles are centres of symmetry: relaxation does nothing, so
  ``particle``, ``pair`` and ``simulation`` equal the uniform strain stiffness;
* random packings (bonded, Hertz-Mindlin tangents with frozen stick/slip status,
  rotational springs): ``C_sim <= C_particle, C_pair <= C_us`` in the energy sense and
  in the Loewner order, strictly inside;
* the static hypothesis: its forces reproduce the stress; ``C_static <= C_us`` always;
  ``C_static <= C_sim`` where its forces are statically admissible (lattices, the
  honeycomb), and *not* in general -- on random packings they are not admissible and
  the estimate exceeds the relaxed stiffness (with k_n = k_s it *is* the uniform strain
  stiffness); sliding contacts are refused by count, lost ones left out;
* small periodic cells (2 and 3 disks) against an independent dense implementation of
  every definition, and the hexagonal lattice's static moduli in closed form;
* rotating the packing rotates every estimate;
* the command line: ``--method all`` and lists, ``both`` unchanged, one-line errors.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import KN, KS, cli_result, hm_law
from granmech.contacts import ContactSet, detect_contacts
from granmech.errors import GranmechError
from granmech.io import write_packing
from granmech.lattices import face_centred_cubic, hexagonal, simple_cubic
from granmech.laws import LinearBonded, RotationalSprings
from granmech.laws.base import ContactState
from granmech.mechanics.assembly import stress
from granmech.hypotheses.registry import METHODS, estimate_moduli, method_names
from granmech.mechanics.local_fluctuations import matrix_blocks, pair_moduli, particle_moduli, voigt_tensor
from granmech.hypotheses.simulation import simulation_moduli
from granmech.hypotheses.static import static_forces, static_imbalance, static_moduli
from granmech.hypotheses.uniform_strain import uniform_strain_moduli
from granmech.packing import Packing

LOCAL = ("particle", "pair")
KEYS = [(2, "bonded"), (3, "bonded"), (2, "hertz-mindlin"), (3, "hertz-mindlin")]


def rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


def all_estimates(pk, cs, st, law, rotational=None, names=tuple(METHODS)):
    return {m: METHODS[m](pk, cs, st, law, rotational=rotational) for m in names}


def frozen_sliding(res, fraction=0.15, seed=3):
    """The generated Hertz-Mindlin state with a random fraction of contacts frozen as
    sliding (k_t = 0 there), the stick/slip status of a tangent taken mid-path."""
    rng = np.random.default_rng(seed)
    return replace(res.state, sliding=rng.random(res.contacts.n_contacts) < fraction)


def loewner_min(a, b, scale):
    """Smallest eigenvalue of the symmetric a - b, relative to ``scale``."""
    return float(np.linalg.eigvalsh(0.5 * ((a - b) + (a - b).T)).min() / scale)


def loewner_max(a, b, scale):
    return float(np.linalg.eigvalsh(0.5 * ((a - b) + (a - b).T)).max() / scale)


# ----------------------------------------------------------------------------- (a) lattices
LATTICE_LAWS = [LinearBonded(KN, KS), LinearBonded(1.0e6, 0.3e6)]


@pytest.mark.parametrize("law", LATTICE_LAWS, ids=["table2", "ks03"])
@pytest.mark.parametrize("packing", [hexagonal(0.005, 4, 4), face_centred_cubic(0.0003, 2)], ids=["hex", "fcc"])
def test_centrosymmetric_lattices_relax_nothing(packing, law):
    """Every particle a centre of symmetry: the affine load on each vanishes, the local
    fields are zero, and particle = pair = simulation = uniform strain to 1e-10."""
    cs = detect_contacts(packing)
    st = law.initial_state(cs, packing.radii)
    out = all_estimates(packing, cs, st, law)
    us = out["uniform-strain"].voigt
    for name in ("particle", "pair", "simulation"):
        assert rel(out[name].voigt, us) < 1e-10, name


# ----------------------------------------------------------------------------- (b) bounds
def _bounded_case(generated, key, frozen):
    res, law = generated[key]
    st = frozen_sliding(res) if frozen else res.state
    if frozen:
        assert st.sliding.sum() > 5
    return res.packing, res.contacts, st, law


@pytest.mark.parametrize("key,frozen", [(k, False) for k in KEYS] + [(k, True) for k in KEYS[2:]],
                         ids=lambda v: f"{v[0]}D-{v[1]}" if isinstance(v, tuple) else ("frozen-slip" if v else "tangent"))
def test_local_estimates_lie_between_the_bounds(generated, key, frozen):
    """eps:C_sim:eps <= eps:C_est:eps <= eps:C_us:eps for random strains, and the
    Loewner order to 1e-10 of |C_us|; strictly inside (not equal to either bound).
    Bonded packings at their tangent; Hertz-Mindlin at the tangent and with 15 % of the
    contacts frozen as sliding (k_t = 0)."""
    pk, cs, st, law = _bounded_case(generated, key, frozen)
    out = all_estimates(pk, cs, st, law, names=("uniform-strain", "particle", "pair", "simulation"))
    us, sim = out["uniform-strain"].voigt, out["simulation"].voigt
    scale = np.abs(us).max()
    strains = np.random.default_rng(11).normal(size=(50, len(us)))
    energy = {m: np.einsum("ka,ab,kb->k", strains, r.voigt, strains) for m, r in out.items()}
    for name in LOCAL:
        est = out[name].voigt
        assert np.all(energy["simulation"] <= energy[name] * (1 + 1e-12)), name
        assert np.all(energy[name] <= energy["uniform-strain"] * (1 + 1e-12)), name
        assert loewner_min(us, est, scale) >= -1e-10, name
        assert loewner_min(est, sim, scale) >= -1e-10, name
        # the relaxation does something, and not everything
        assert loewner_max(us, est, scale) > 1e-3, name
        assert loewner_max(est, sim, scale) > 1e-3, name
        np.testing.assert_allclose(est, est.T, rtol=0, atol=1e-14 * scale)


@pytest.mark.parametrize("dim", [2, 3])
def test_bounds_hold_with_rotational_springs(generated, dim):
    """Rolling (and torsional) springs act in particle, pair and simulation; the
    uniform strain stiffness does not see them, and still bounds the estimates.  (The
    estimate with springs need not be stiffer than without: the springs change the
    local fields, so the two are minima over different subspaces.)"""
    res, law = generated[(dim, "bonded")]
    pk, cs, st = res.packing, res.contacts, res.state
    r2 = float(np.mean(pk.radii)) ** 2
    springs = RotationalSprings(torsional=0.0 if dim == 2 else 0.2 * KN * r2, rolling=0.3 * KN * r2)
    with_springs = all_estimates(pk, cs, st, law, springs)
    without = all_estimates(pk, cs, st, law, None, ("particle", "pair"))
    us, sim = with_springs["uniform-strain"].voigt, with_springs["simulation"].voigt
    scale = np.abs(us).max()
    for name in LOCAL:
        est = with_springs[name].voigt
        assert loewner_min(us, est, scale) >= -1e-10
        assert loewner_min(est, sim, scale) >= -1e-10
        # the springs act in the estimate
        assert np.abs(est - without[name].voigt).max() > 1e-4 * scale


def test_rattlers_and_lost_contacts_are_handled(generated):
    """The 3D bonded packing has rattlers (no contact); a Hertz-Mindlin state with lost
    contacts leaves particles with one or no carrying contact: the local solves give
    them no fluctuation, and the bounds still hold."""
    res, law = generated[(3, "bonded")]
    assert (res.contacts.contact_counts() == 0).any()
    out = all_estimates(res.packing, res.contacts, res.state, law, names=("uniform-strain", "particle", "simulation"))
    scale = np.abs(out["uniform-strain"].voigt).max()
    assert loewner_min(out["particle"].voigt, out["simulation"].voigt, scale) >= -1e-10
    res, law = generated[(2, "hertz-mindlin")]
    cs = res.contacts
    lost = np.zeros(cs.n_contacts, dtype=bool)
    lost[(cs.i == 0) | (cs.j == 0)] = True  # particle 0 loses every contact: a rattler
    ones = np.flatnonzero((cs.i == 1) | (cs.j == 1))
    lost[ones[1:]] = True  # particle 1 keeps one
    st = replace(res.state, lost=lost)
    counts = cs.contact_counts(~lost)
    assert counts[0] == 0 and counts[1] == 1
    out = all_estimates(res.packing, cs, st, law, names=("uniform-strain", "particle", "pair", "simulation"))
    scale = np.abs(out["uniform-strain"].voigt).max()
    for name in LOCAL:
        assert loewner_min(out["uniform-strain"].voigt, out[name].voigt, scale) >= -1e-10
        assert loewner_min(out[name].voigt, out["simulation"].voigt, scale) >= -1e-10


def test_matrix_blocks_read_the_assembled_matrix(generated):
    """The block reader against a dense copy, diagonal and pair blocks."""
    from granmech.laws import contact_stiffness_matrices
    from granmech.mechanics.assembly import assemble

    res, law = generated[(2, "bonded")]
    cs = res.contacts
    kn, kt = law.stiffness(res.state, cs, res.packing.radii)
    asm = assemble(cs, contact_stiffness_matrices(kn, kt, cs.normal), res.packing.volume)
    dense = asm.particle.toarray()
    nd = 3
    rows = np.concatenate([np.arange(cs.n_particles), cs.i[:20]])
    cols = np.concatenate([np.arange(cs.n_particles), cs.j[:20]])
    keys = np.unique(rows * cs.n_particles + cols, return_index=True)[1]
    rows, cols = rows[keys], cols[keys]
    blocks = matrix_blocks(asm.particle, nd, rows, cols)
    for b, p, q in zip(blocks, rows, cols):
        np.testing.assert_array_equal(b, dense[p * nd:(p + 1) * nd, q * nd:(q + 1) * nd])
    # a position outside the pattern is zero
    far = matrix_blocks(asm.particle, nd, np.array([0]), np.array([0]))
    assert far.shape == (1, nd, nd)


# ----------------------------------------------------------------------------- (c) static
@pytest.mark.parametrize("key", KEYS, ids=lambda k: f"{k[0]}D-{k[1]}")
def test_static_forces_reproduce_the_stress_and_stay_below_uniform_strain(generated, key):
    """sum_c l (x) f / V = sigma for any symmetric sigma (Eq. 13), and
    C_static <= C_us always: the forces reproduce sigma, which is all the dual of the
    uniform strain model asks of them (no equilibrium needed)."""
    res, law = generated[key]
    pk, cs = res.packing, res.contacts
    d = pk.dim
    a = np.random.default_rng(2).normal(size=(d, d))
    sig = a + a.T
    np.testing.assert_allclose(stress(cs.branch, static_forces(cs.branch, sig, pk.volume), pk.volume), sig,
                               rtol=0, atol=1e-12 * np.abs(sig).max())
    us = uniform_strain_moduli(pk, cs, res.state, law).voigt
    st_ = static_moduli(pk, cs, res.state, law).voigt
    assert loewner_min(us, st_, np.abs(us).max()) >= -1e-10


@pytest.mark.parametrize("law", LATTICE_LAWS, ids=["table2", "ks03"])
@pytest.mark.parametrize("packing", [hexagonal(0.005, 4, 4), face_centred_cubic(0.0003, 2),
                                     simple_cubic(0.0003, 3)], ids=["hex", "fcc", "sc"])
def test_static_is_a_lower_bound_where_its_forces_are_admissible(packing, law):
    """On these lattices every particle sees the packing's fabric and is the centre of
    its neighbours: the forces (S1) balance every particle for every stress (statically
    admissible), and then minimum complementary energy makes C_static <= C_sim --
    strictly below when k_n != k_s on the hexagonal and FCC lattices; on the simple
    cubic one each stress component loads each contact along a principal direction of
    K_c, and the static forces are the uniform strain ones (C_static = C_sim = C_us)."""
    cs = detect_contacts(packing)
    st = law.initial_state(cs, packing.radii)
    d = packing.dim
    for seed in range(3):
        a = np.random.default_rng(seed).normal(size=(d, d))
        force, moment = static_imbalance(cs, a + a.T, packing.volume)
        assert force < 1e-12 and moment < 1e-12
    sim = simulation_moduli(packing, cs, st, law).voigt
    est = static_moduli(packing, cs, st, law).voigt
    scale = np.abs(sim).max()
    assert loewner_min(sim, est, scale) >= -1e-10
    if packing.n_particles == 27:  # simple cubic
        assert rel(est, sim) < 1e-10
    else:
        assert loewner_max(sim, est, scale) > 1e-2


def honeycomb(nx=4, ny=3, spacing=0.01):
    """Honeycomb of equal disks (3 contacts each at 120 degrees), slightly overlapping."""
    s3 = math.sqrt(3.0)
    basis = np.array([[0, 0], [0, 1], [s3 / 2, 1.5], [s3 / 2, 2.5]]) * spacing
    pos = np.concatenate([basis + [i * s3 * spacing, j * 3 * spacing] for i in range(nx) for j in range(ny)])
    return Packing.create(pos, 0.5 * spacing * 1.0005, np.diag([nx * s3 * spacing, ny * 3 * spacing]))


def test_static_bound_on_the_honeycomb_where_relaxation_matters():
    """The honeycomb's particles are not centres of symmetry (the affine field is not
    in equilibrium: C_sim < C_us), yet three branch vectors at 120 degrees sum to zero
    and each particle's fabric is isotropic, so the static forces are admissible.  The
    network is isostatic (two force components per contact, 3/2 contacts per disk:
    three unknowns for three equilibrium equations per disk), so the admissible forces
    are unique: they are the simulation's, and the bound is attained, C_static = C_sim
    < C_us.  (Rolling springs remove the gear mechanism of a two-coloured network of
    equal disks; the relaxed field has no relative rotation, so they change nothing.)"""
    pk = honeycomb()
    cs = detect_contacts(pk)
    assert np.all(cs.contact_counts() == 3)
    law = LinearBonded(1.0e6, 0.5e6)
    st = law.initial_state(cs, pk.radii)
    for g in (1e-3, 1.0):
        springs = RotationalSprings(rolling=g * law.kn * float(pk.radii[0]) ** 2)
        out = all_estimates(pk, cs, st, law, springs, ("uniform-strain", "static", "simulation"))
        us, sim, est = (out[m].voigt for m in ("uniform-strain", "simulation", "static"))
        scale = np.abs(us).max()
        assert loewner_max(us, sim, scale) > 1e-2  # relaxation matters here
        assert loewner_min(sim, est, scale) >= -1e-10
        assert rel(est, sim) < 1e-9
    force, moment = static_imbalance(cs, np.array([[1.0, 0.3], [0.3, -0.5]]), pk.volume)
    assert force < 1e-12 and moment < 1e-12


@pytest.mark.parametrize("key", [(2, "bonded"), (3, "hertz-mindlin")], ids=["2D-bonded", "3D-hertz-mindlin"])
def test_static_is_not_a_lower_bound_on_random_packings(generated, key):
    """On random packings the forces (S1) leave every particle unbalanced (net forces of
    the order of the mean contact force): the complementary energy argument does not
    apply, and the static estimate is stiffer than the relaxed one along some strain
    (2D bonded: along every strain)."""
    res, law = generated[key]
    pk, cs, st = res.packing, res.contacts, res.state
    force, _ = static_imbalance(cs, np.eye(pk.dim), pk.volume)
    assert force > 0.1
    sim = simulation_moduli(pk, cs, st, law).voigt
    est = static_moduli(pk, cs, st, law).voigt
    assert loewner_max(est, sim, np.abs(sim).max()) > 1e-2


def test_static_equals_uniform_strain_for_equal_stiffnesses(generated):
    """K_c = k I on every contact: the uniform strain forces k eps^T l are (S1) for the
    stress they produce, so C_static = C_us exactly -- above C_sim on any packing whose
    affine field is out of equilibrium.  The simplest proof that the static hypothesis
    is no lower bound in general."""
    res, _ = generated[(2, "bonded")]
    law = LinearBonded(KN, KN)
    pk, cs, st = res.packing, res.contacts, res.state
    us = uniform_strain_moduli(pk, cs, st, law).voigt
    est = static_moduli(pk, cs, st, law).voigt
    sim = simulation_moduli(pk, cs, st, law).voigt
    assert rel(est, us) < 1e-12
    assert loewner_min(est, sim, np.abs(us).max()) > 1e-3


def test_static_refuses_sliding_contacts_by_count_and_leaves_lost_ones_out(generated):
    res, law = generated[(2, "hertz-mindlin")]
    pk, cs = res.packing, res.contacts
    sliding = np.zeros(cs.n_contacts, dtype=bool)
    sliding[[3, 10, 17]] = True
    with pytest.raises(GranmechError, match=r"3 of the \d+ carrying contacts \(3 sliding\)") as info:
        static_moduli(pk, cs, replace(res.state, sliding=sliding), law)
    assert "\n" not in str(info.value)
    frictionless = type(law)(law.shear_modulus, law.poisson_ratio, 0.0)
    with pytest.raises(GranmechError, match=f"{cs.n_contacts} of the {cs.n_contacts} carrying"):
        static_moduli(pk, cs, res.state, frictionless)
    # lost contacts carry nothing: the estimate is that of the other contacts
    lost = np.zeros(cs.n_contacts, dtype=bool)
    lost[[0, 5]] = True
    with_lost = static_moduli(pk, cs, replace(res.state, lost=lost), law).voigt
    keep = ~lost
    without = static_moduli(pk, cs.subset(keep), res.state.subset(keep), law).voigt
    assert rel(with_lost, without) < 1e-12


# ----------------------------------------------------------------------------- (d) by hand
def basis_2d():
    """The strain basis written out: xx, yy, engineering xy, rotation w."""
    ex, ey = np.eye(2)
    return np.array([np.outer(ex, ex), np.outer(ey, ey), 0.5 * (np.outer(ex, ey) + np.outer(ey, ex)),
                     0.5 * (np.outer(ex, ey) - np.outer(ey, ex))])


def periodic_contacts(pos, radii, cell):
    """Every overlapping pair over the images within two cells, by brute force."""
    rows = []
    for a, b in itertools.combinations(range(len(pos)), 2):
        for shift in itertools.product(range(-2, 3), repeat=2):
            l = pos[b] + cell @ np.array(shift, dtype=float) - pos[a]
            if np.linalg.norm(l) < radii[a] + radii[b]:
                rows.append((a, b, shift, l))
    for a in range(len(pos)):  # no particle touches its own image
        for shift in itertools.product(range(-2, 3), repeat=2):
            if any(shift):
                assert np.linalg.norm(cell @ np.array(shift, dtype=float)) >= 2 * radii[a]
    i = np.array([r[0] for r in rows])
    j = np.array([r[1] for r in rows])
    branch = np.array([r[3] for r in rows])
    dist = np.linalg.norm(branch, axis=1)
    overlap = radii[i] + radii[j] - dist
    return ContactSet(i, j, np.array([r[2] for r in rows]), branch, branch / dist[:, None], overlap,
                      radii[i] - overlap / 2, radii[j] - overlap / 2, len(pos))


def dense_stiffness(cs, kn, ks):
    """B^T K B over [u_x, u_y, w] per particle and the 4 strain components, written
    from Eq. 1: approach = (u_i + w_i x r_i) - (u_j + w_j x r_j) + eps^T l."""
    n = cs.n_particles
    size = 3 * n + 4
    k = np.zeros((size, size))
    t = basis_2d()
    for c in range(cs.n_contacts):
        a, b, nrm, l = cs.i[c], cs.j[c], cs.normal[c], cs.branch[c]
        ra, rb = cs.arm_i[c] * nrm, -cs.arm_j[c] * nrm
        row = np.zeros((2, size))
        row[:, 3 * a:3 * a + 2] = np.eye(2)
        row[:, 3 * a + 2] = [-ra[1], ra[0]]
        row[:, 3 * b:3 * b + 2] = -np.eye(2)
        row[:, 3 * b + 2] = [rb[1], -rb[0]]
        for m in range(4):
            row[:, 3 * n + m] = t[m].T @ l
        kc = kn * np.outer(nrm, nrm) + ks * (np.eye(2) - np.outer(nrm, nrm))
        k += row.T @ kc @ row
    return k


def voigt_of_macro(macro, volume):
    """Condense the rotation (moment balance), per unit volume."""
    d = macro[:3, :3] - macro[:3, 3:] @ np.linalg.pinv(macro[3:, 3:]) @ macro[3:, :3]
    return d / volume


def ritz(k, n, phi):
    q = slice(0, 3 * n)
    e = slice(3 * n, 3 * n + 4)
    gram = phi.T @ k[q, q] @ phi
    cross = phi.T @ k[q, e]
    return k[e, e] - cross.T @ np.linalg.pinv(gram, rcond=1e-12, hermitian=True) @ cross


def by_hand(cs, kn, ks, volume):
    n = cs.n_particles
    k = dense_stiffness(cs, kn, ks)
    q, e = slice(0, 3 * n), slice(3 * n, 3 * n + 4)
    out = {"uniform-strain": voigt_of_macro(k[e, e], volume),
           "simulation": voigt_of_macro(k[e, e] - k[e, q] @ np.linalg.pinv(k[q, q]) @ k[q, e], volume)}
    phi = np.zeros((3 * n, 4))
    for p in range(n):
        dofs = slice(3 * p, 3 * p + 3)
        phi[dofs] = -np.linalg.pinv(k[dofs, dofs]) @ k[dofs, e]
    out["particle"] = voigt_of_macro(ritz(k, n, phi), volume)
    pairs = sorted({(int(a), int(b)) for a, b in zip(cs.i, cs.j)})
    total, count = np.zeros((3 * n, 4)), np.zeros(n)
    for a, b in pairs:
        dofs = np.r_[3 * a:3 * a + 3, 3 * b:3 * b + 3]
        x = -np.linalg.pinv(k[np.ix_(dofs, dofs)]) @ k[dofs, e]
        total[3 * a:3 * a + 3] += x[:3]
        total[3 * b:3 * b + 3] += x[3:]
        count[[a, b]] += 1
    mean = np.divide(total, np.repeat(count, 3)[:, None], out=np.zeros_like(total),
                     where=np.repeat(count, 3)[:, None] > 0)
    out["pair"] = voigt_of_macro(ritz(k, n, mean), volume)
    fabric = cs.branch.T @ cs.branch
    stresses = [np.array([[1.0, 0], [0, 0]]), np.array([[0, 0], [0, 1.0]]), np.array([[0, 1.0], [1.0, 0]])]
    s = np.zeros((3, 3))
    for c in range(cs.n_contacts):
        nrm = cs.normal[c]
        compliance = np.outer(nrm, nrm) / kn + (np.eye(2) - np.outer(nrm, nrm)) / ks
        f = np.array([volume * sig @ np.linalg.solve(fabric, cs.branch[c]) for sig in stresses]).T  # (2, 3)
        s += f.T @ compliance @ f / volume
    out["static"] = np.linalg.inv(s)
    return out


CELLS = {
    # two disks: disk B off the centre of A's four contacts
    "two-disks": (np.array([[0.0, 0.0], [1.1, 1.2]]), np.array([0.83, 0.83]), np.diag([2.0, 2.4])),
    # three disks in the sqrt3 x sqrt3 cell of a triangular lattice, displaced and resized
    "three-disks": (np.array([[0.0, 0.0], [2.1, 0.15], [3.95, -0.1]]), np.array([1.06, 1.1, 1.04]),
                    np.array([[3.0, 0.0], [math.sqrt(3.0), 2 * math.sqrt(3.0)]])),
}


@pytest.mark.parametrize("cell", list(CELLS))
def test_small_periodic_cells_by_hand(cell):
    """Each estimate against the dense implementation of its definition above."""
    pos, radii, box = CELLS[cell]
    cs = periodic_contacts(pos, radii, box)
    pk = Packing.create(pos, radii, box, wrap=False)
    kn, ks = 1.0e6, 0.4e6
    law = LinearBonded(kn, ks)
    st = ContactState.zeros(cs.n_contacts, 2)
    expected = by_hand(cs, kn, ks, pk.volume)
    got = all_estimates(pk, cs, st, law)
    for name, voigt in expected.items():
        assert rel(got[name].voigt, voigt) < 1e-9, name
    if cell == "two-disks":
        # one pair is the whole packing: the pair estimate is the simulation
        assert rel(got["pair"].voigt, got["simulation"].voigt) < 1e-9
    else:
        scale = np.abs(expected["uniform-strain"]).max()
        assert loewner_max(got["particle"].voigt, got["pair"].voigt, scale) > 1e-5
        assert loewner_max(got["pair"].voigt, got["simulation"].voigt, scale) > 1e-5


def test_generated_packing_by_hand(generated):
    """The same dense implementation on the 80-disk generated packing, whose particles
    belong to different numbers of pairs (so the mean of (Q2) is not a uniform scale)."""
    res, law = generated[(2, "bonded")]
    cs = res.contacts
    n_pairs = np.bincount(np.r_[cs.i, cs.j], minlength=cs.n_particles)
    assert len(set(n_pairs[n_pairs > 0])) > 2
    expected = by_hand(cs, law.kn, law.ks, res.packing.volume)
    got = all_estimates(res.packing, cs, res.state, law, names=("static", "particle", "pair"))
    for name, voigt in got.items():
        assert rel(voigt.voigt, expected[name]) < 1e-9, name


@pytest.mark.parametrize("law", LATTICE_LAWS, ids=["table2", "ks03"])
@pytest.mark.parametrize("radius", [6.35e-3, 1.0])
def test_hexagonal_static_moduli_closed_form(law, radius):
    """Three contacts per disk at 0, 60, 120 degrees, |l| = 2R, V = 2 sqrt3 R^2 per disk:
    f = (2/sqrt3) R sigma n, and the complementary energy gives
    K = sqrt3 kn / 2 (= uniform strain) and G = sqrt3 kn ks / (kn + ks) (harmonic where
    uniform strain has the arithmetic mean sqrt3 (kn + ks) / 4); any R."""
    kn, ks = law.kn, law.ks
    pk = hexagonal(radius, 4, 4)
    cs = detect_contacts(pk)
    res = static_moduli(pk, cs, law.initial_state(cs, pk.radii), law)
    bulk, shear = math.sqrt(3) * kn / 2, math.sqrt(3) * kn * ks / (kn + ks)
    expected = np.array([[bulk + shear, bulk - shear, 0], [bulk - shear, bulk + shear, 0], [0, 0, shear]])
    assert rel(res.voigt, expected) < 1e-10
    assert res.moduli["G_xy"] == pytest.approx(shear, rel=1e-10)


# ----------------------------------------------------------------------------- (e) rotation
def rotation(dim):
    if dim == 2:
        a = 0.61
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q, r = np.linalg.qr(np.random.default_rng(42).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("key", KEYS, ids=lambda k: f"{k[0]}D-{k[1]}")
def test_rotating_the_packing_rotates_every_estimate(generated, key):
    res, law = generated[key]
    d = res.packing.dim
    q = rotation(d)
    pk1 = res.packing.rotated(q)
    cs1 = detect_contacts(pk1)
    assert cs1.n_contacts == res.contacts.n_contacts
    st1 = law.initial_state(cs1, pk1.radii)
    st0 = law.initial_state(res.contacts, res.packing.radii)
    for name in METHODS:
        c0 = voigt_tensor(METHODS[name](res.packing, res.contacts, st0, law).voigt)
        c1 = voigt_tensor(METHODS[name](pk1, cs1, st1, law).voigt)
        expected = np.einsum("ai,bj,ck,dl,ijkl->abcd", q, q, q, q, c0)
        assert rel(c1, expected) < 1e-9, name


def test_voigt_tensor_round_trip():
    """C_ijkl of a Voigt matrix has both minor and major symmetries and maps engineering
    strains to stresses as the Voigt matrix does."""
    a = np.random.default_rng(0).normal(size=(6, 6))
    v = a + a.T
    c = voigt_tensor(v)
    assert np.array_equal(c, c.transpose(1, 0, 2, 3)) and np.array_equal(c, c.transpose(2, 3, 0, 1))
    eng = np.random.default_rng(1).normal(size=6)
    eps = np.diag(eng[:3])
    eps[1, 2] = eps[2, 1] = eng[3] / 2
    eps[2, 0] = eps[0, 2] = eng[4] / 2
    eps[0, 1] = eps[1, 0] = eng[5] / 2
    sig = np.einsum("ijkl,kl->ij", c, eps)
    np.testing.assert_allclose([sig[0, 0], sig[1, 1], sig[2, 2], sig[1, 2], sig[2, 0], sig[0, 1]], v @ eng,
                               rtol=1e-13, atol=1e-13)


# ----------------------------------------------------------------------------- registry
def test_registry_and_method_names(generated):
    assert set(METHODS) == {"uniform-strain", "static", "particle", "pair", "simulation"}
    assert method_names("all") == tuple(METHODS)
    assert method_names("both") == ("uniform-strain", "simulation")
    assert method_names("pair, static,pair") == ("pair", "static")
    with pytest.raises(GranmechError, match="unknown method 'fast'"):
        method_names("static,fast")
    res, law = generated[(2, "bonded")]
    args = (res.packing, res.contacts, res.state, law)
    assert np.array_equal(estimate_moduli(*args, "pair").voigt, pair_moduli(*args).voigt)
    assert np.array_equal(estimate_moduli(*args, "particle").voigt, particle_moduli(*args).voigt)
    for name in ("static", "particle", "pair"):
        assert estimate_moduli(*args, name).method == name
    with pytest.raises(GranmechError, match="simulation method only"):
        estimate_moduli(*args, "particle", geometric=True)


# ----------------------------------------------------------------------------- (f) CLI
YADE_BONDED = ("--law", "bonded", "--kn", "1.75e6", "--ks", "8.8e5")


def _yade(data_dir):
    return data_dir / "yade_N100_13digits.spheres"


def test_cli_all_methods_json(capsys, data_dir):
    rc, out, err = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "all", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["method"] == "uniform-strain,static,particle,pair,simulation"
    assert res["reference"] == "simulation"
    assert list(res["methods"]) == list(METHODS)
    sim = res["methods"]["simulation"]["moduli"]
    for name, rec in res["methods"].items():
        assert {"voigt_stiffness", "moduli", "relative_difference", "stiffness_tensor"} <= set(rec)
        assert rec["method"] == name
        assert np.array(rec["voigt_stiffness"]).shape == (6, 6)
        for key, value in rec["relative_difference"].items():
            assert value == pytest.approx((rec["moduli"][key] - sim[key]) / sim[key], rel=1e-12, abs=1e-15)
    assert all(v == 0 for v in res["methods"]["simulation"]["relative_difference"].values())
    # each entry is what the method gives alone (the single-method output, unchanged)
    rc, out, _ = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "pair", "--json")
    alone = json.loads(out)
    assert alone["method"] == "pair" and "methods" not in alone
    assert alone["voigt_stiffness"] == res["methods"]["pair"]["voigt_stiffness"]
    # the local estimates improve on uniform strain for every Young's and shear modulus
    for key in ("E_xx", "E_zz", "G_xy"):
        for name in LOCAL:
            assert 0 < res["methods"][name]["relative_difference"][key] \
                < res["methods"]["uniform-strain"]["relative_difference"][key]


def test_cli_method_list_adds_the_simulation_and_prints_a_table(capsys, data_dir):
    rc, out, err = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "static,particle",
                              "--json")
    assert rc == 0, err
    assert list(json.loads(out)["methods"]) == ["static", "particle", "simulation"]
    rc, out, err = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "static,particle")
    assert rc == 0, err
    lines = out.splitlines()
    assert "(static - sim)/sim" in lines[1] and "(particle - sim)/sim" in lines[1]
    row = next(line for line in lines if line.strip().startswith("G_xy"))
    assert row.count("Pa") == 3 and row.count("%") == 2


def test_cli_both_is_unchanged(capsys, data_dir):
    """``--method both`` keeps its record: the two methods under their own keys and the
    uniform strain's relative difference."""
    rc, out, err = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "both", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert set(res) == {"method", "uniform_strain", "simulation", "relative_difference"}
    assert res["method"] == "both"
    singles = {}
    for name in ("uniform-strain", "simulation"):
        rc, out, _ = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", name, "--json")
        singles[name] = json.loads(out)
    assert res["uniform_strain"] == singles["uniform-strain"]
    assert res["simulation"] == singles["simulation"]
    assert set(singles["uniform-strain"]) == {"method", "law", "stiffness_tensor", "voigt_stiffness", "moduli",
                                              "coordination_number", "void_ratio", "n_particles", "n_contacts",
                                              "n_contact_pairs", "mean_stress"}
    us, sim = res["uniform_strain"]["moduli"], res["simulation"]["moduli"]
    assert res["relative_difference"] == {k: (us[k] - sim[k]) / sim[k] for k in us}
    rc, out, _ = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, "--method", "both")
    assert out.splitlines()[1].endswith("(US - sim)/sim")


@pytest.fixture()
def sliding_npz(tmp_path, gen2d_hm):
    res = gen2d_hm
    sliding = np.zeros(res.contacts.n_contacts, dtype=bool)
    sliding[[2, 9]] = True
    law = hm_law(2)
    meta = {"law": {"name": "hertz-mindlin", "parameters": {"shear_modulus": law.shear_modulus,
                                                           "poisson_ratio": law.poisson_ratio,
                                                           "friction_angle": 15.0}}}
    path = tmp_path / "sliding.npz"
    write_packing(str(path), res.packing, res.contacts, replace(res.state, sliding=sliding), meta)
    return path


HM2D = ("--law", "hertz-mindlin", "--shear-modulus", "2.1e9", "--poisson-ratio", "0.1", "--friction-angle", "15")


@pytest.mark.parametrize("method", ["static", "all", "pair,static"])
def test_cli_static_with_a_sliding_contact_is_one_error_line(capsys, sliding_npz, method):
    rc, out, err = cli_result(capsys, "moduli", sliding_npz, *HM2D, "--method", method)
    assert rc == 2 and out == ""
    assert err.startswith("granmech: error: static hypothesis: 2 of the")
    assert "(2 sliding)" in err and "particle, pair or simulation" in err
    assert len(err.strip().splitlines()) == 1
    # the other estimates take the sliding contacts' zero tangential stiffness
    rc, out, err = cli_result(capsys, "moduli", sliding_npz, *HM2D, "--method", "particle,pair", "--json")
    assert rc == 0, err


@pytest.mark.parametrize("argv,words", [
    (["--method", "fast"], ["unknown method 'fast'", "comma-separated"]),
    (["--method", "static", "--rolling", "1"], ["--rolling", "rotational springs", "add one of them"]),
    (["--method", "all", "--geometric"], ["--geometric", "simulation method only"]),
])
def test_cli_refusals_are_one_line(capsys, data_dir, argv, words):
    rc, out, err = cli_result(capsys, "moduli", _yade(data_dir), *YADE_BONDED, *argv)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    for w in words:
        assert w in err, (w, err)
