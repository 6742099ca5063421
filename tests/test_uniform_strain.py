"""The uniform strain model (Eqs. 7-16): closed forms, symmetry, isotropy, the driver.

Notation: C_ijkl = (1/V) sum_c l_i K_jl l_k (Eq. 8, each contact once) with
K = kn nn + ks (I - nn) (Eq. 4); for central branch vectors l = |l| n this is

    C = S [(kn - ks) A + ks B (x) I],   S = sum |l|^2 / V,

with the |l|^2-weighted fabric tensors A = <n n n n>, B = <n n> (``(B (x) I)_ijkl =
B_ik d_jl``).  Voigt order 2D xx yy xy, 3D xx yy zz yz zx xy, engineering shear.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import KN, KS, P2D, P3D, bonded_law, generate, hm_law
from granmech.contacts import detect_contacts
from granmech.lattices import face_centred_cubic, hexagonal, simple_cubic
from granmech.laws import LinearBonded
from granmech.mechanics.assembly import macro_stiffness, stress
from granmech.mechanics.kinematics import macro_basis
from granmech.mechanics.moduli import condense, engineering_moduli, isotropic_moduli, voigt_stiffness
from granmech.hypotheses.uniform_strain import Control, UniformStrainModel, uniform_strain_moduli

I2, I3 = np.eye(2), np.eye(3)


def deltas(d):
    i = np.eye(d)
    ik_jl = np.einsum("ik,jl->ijkl", i, i)
    sym = np.einsum("ij,kl->ijkl", i, i) + ik_jl + np.einsum("il,jk->ijkl", i, i)
    all_equal = np.zeros((d,) * 4)
    for a in range(d):
        all_equal[a, a, a, a] = 1.0
    return sym, ik_jl, all_equal


def rel_err(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


def moduli_of(packing, law):
    cs = detect_contacts(packing)
    st = law.initial_state(cs, packing.radii)
    return uniform_strain_moduli(packing, cs, st, law), cs


def voigt_vector(eps):
    d = eps.shape[0]
    if d == 2:
        return np.array([eps[0, 0], eps[1, 1], 2 * eps[0, 1]])
    return np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[2, 0], 2 * eps[0, 1]])


def fabric(contacts, volume):
    l2 = np.sum(contacts.branch**2, axis=1)
    w = l2 / l2.sum()
    n = contacts.normal
    a = np.einsum("c,ci,cj,ck,cl->ijkl", w, n, n, n, n)
    b = np.einsum("c,ci,cj->ij", w, n, n)
    return l2.sum() / volume, a, b


# ----------------------------------------------------------------------------- lattices
LAWS = [LinearBonded(KN, KS), LinearBonded(1.0e6, 0.3e6)]


@pytest.mark.parametrize("law", LAWS, ids=["table2", "ks03"])
@pytest.mark.parametrize("radius", [6.35e-3, 1.0])
def test_hexagonal_disks_closed_form(law, radius):
    """C = S[(kn-ks)/8 (dd + dd + dd) + ks d_ik d_jl / 2], S = 2 sqrt(3) for any R.

    Each disk has 3 contacts (counted once) with |l| = 2R at 0, 60, 120 degrees
    (sum n n = 3/2 I, sum n n n n = 3/8 sym) in an area 2 sqrt(3) R^2."""
    kn, ks = law.kn, law.ks
    res, cs = moduli_of(hexagonal(radius, 4, 4), law)
    s = 2.0 * math.sqrt(3.0)
    sym, ik_jl, _ = deltas(2)
    expected = s * ((kn - ks) / 8.0 * sym + ks / 2.0 * ik_jl)
    assert rel_err(res.tensor, expected) < 1e-10
    # Voigt: isotropic in the plane
    c11, c12, c33 = s * (3 * kn + ks) / 8, s * (kn - ks) / 8, s * (kn + ks) / 8
    assert rel_err(res.voigt, [[c11, c12, 0], [c12, c11, 0], [0, 0, c33]]) < 1e-10
    assert c33 == pytest.approx((c11 - c12) / 2, rel=1e-14)  # isotropy
    m = res.moduli
    for key, value in (("E_xx", (c11**2 - c12**2) / c11), ("E_yy", (c11**2 - c12**2) / c11),
                       ("G_xy", c33), ("nu_xy", c12 / c11), ("nu_yx", c12 / c11)):
        assert m[key] == pytest.approx(value, rel=1e-10), key
    iso = isotropic_moduli(res.voigt)
    assert iso["bulk"] == pytest.approx(s * kn / 4, rel=1e-10)
    assert iso["shear"] == pytest.approx(s * (kn + ks) / 8, rel=1e-10)


@pytest.mark.parametrize("law", LAWS, ids=["table2", "ks03"])
def test_simple_cubic_closed_form(law):
    """C_iiii = kn/(2R), C_ijij = ks/(2R) (i != j), all else 0; E = kn/(2R), nu = 0, G = ks/(4R)."""
    kn, ks = law.kn, law.ks
    r = 0.3e-3
    res, _ = moduli_of(simple_cubic(r, 3), law)
    _, ik_jl, all_equal = deltas(3)
    expected = ((kn - ks) * all_equal + ks * ik_jl) / (2 * r)
    assert rel_err(res.tensor, expected) < 1e-10
    c = res.tensor
    assert c[0, 0, 0, 0] == pytest.approx(kn / (2 * r), rel=1e-10)
    assert c[0, 1, 0, 1] == pytest.approx(ks / (2 * r), rel=1e-10)
    assert abs(c[0, 1, 1, 0]) < 1e-10 * kn / r and abs(c[0, 0, 1, 1]) < 1e-10 * kn / r
    voigt = np.diag([kn / (2 * r)] * 3 + [ks / (4 * r)] * 3)
    assert rel_err(res.voigt, voigt) < 1e-10
    m = res.moduli
    for a in "xyz":
        assert m[f"E_{a}{a}"] == pytest.approx(kn / (2 * r), rel=1e-10)
    for g in ("G_yz", "G_zx", "G_xy"):
        assert m[g] == pytest.approx(ks / (4 * r), rel=1e-10)
    assert max(abs(v) for k, v in m.items() if k.startswith("nu")) < 1e-10


@pytest.mark.parametrize("law", LAWS, ids=["table2", "ks03"])
def test_fcc_closed_form(law):
    """6 contacts per sphere (once) along (1,+-1,0)/sqrt2 etc., |l| = 2R, V = 4 sqrt2 R^3.

    sum n n = 2 I, sum n_x^4 = 1, sum n_x^2 n_y^2 = 1/2, so sum nnnn = (sym - d_ijkl)/2 and
    C = [(kn-ks)(sym - d_ijkl)/2 + 2 ks d_ik d_jl] / (sqrt2 R):
    C_xxxx = (kn+ks)/(sqrt2 R), C_xxyy = (kn-ks)/(2 sqrt2 R), C_xyxy = (kn+3ks)/(2 sqrt2 R),
    C_xyyx = (kn-ks)/(2 sqrt2 R).  Moment balance leaves the rotation at zero, so
    C44 = (C_xyxy + C_xyyx)/2 = (kn+ks)/(2 sqrt2 R); cubic E = (C11-C12)(C11+2C12)/(C11+C12)
    = sqrt2 kn (kn+3ks) / (R (3kn+ks)), nu = C12/(C11+C12) = (kn-ks)/(3kn+ks)."""
    kn, ks = law.kn, law.ks
    r = 0.3e-3
    res, _ = moduli_of(face_centred_cubic(r, 2), law)
    sym, ik_jl, all_equal = deltas(3)
    s2 = math.sqrt(2.0)
    expected = ((kn - ks) * (sym - all_equal) / 2 + 2 * ks * ik_jl) / (s2 * r)
    assert rel_err(res.tensor, expected) < 1e-10
    c = res.tensor
    assert c[0, 0, 0, 0] == pytest.approx((kn + ks) / (s2 * r), rel=1e-10)
    assert c[0, 0, 1, 1] == pytest.approx((kn - ks) / (2 * s2 * r), rel=1e-10)
    assert c[0, 1, 0, 1] == pytest.approx((kn + 3 * ks) / (2 * s2 * r), rel=1e-10)
    assert c[0, 1, 1, 0] == pytest.approx((kn - ks) / (2 * s2 * r), rel=1e-10)
    c11, c12, c44 = (kn + ks) / (s2 * r), (kn - ks) / (2 * s2 * r), (kn + ks) / (2 * s2 * r)
    voigt = np.zeros((6, 6))
    voigt[:3, :3] = c12
    voigt[range(3), range(3)] = c11
    voigt[range(3, 6), range(3, 6)] = c44
    assert rel_err(res.voigt, voigt) < 1e-10
    e = (c11 - c12) * (c11 + 2 * c12) / (c11 + c12)
    assert e == pytest.approx(s2 * kn * (kn + 3 * ks) / (r * (3 * kn + ks)), rel=1e-13)
    nu = c12 / (c11 + c12)
    assert nu == pytest.approx((kn - ks) / (3 * kn + ks), rel=1e-13)
    m = res.moduli
    for a in "xyz":
        assert m[f"E_{a}{a}"] == pytest.approx(e, rel=1e-10)
    for g in ("G_yz", "G_zx", "G_xy"):
        assert m[g] == pytest.approx(c44, rel=1e-10)
    for k, v in m.items():
        if k.startswith("nu"):
            assert v == pytest.approx(nu, rel=1e-10), k


# ----------------------------------------------------------------------------- symmetry
@pytest.mark.parametrize("key", [(2, "bonded"), (3, "bonded"), (2, "hertz-mindlin"), (3, "hertz-mindlin")])
def test_major_symmetry_and_positive_definite_voigt(generated, key):
    res, law = generated[key]
    mod = uniform_strain_moduli(res.packing, res.contacts, res.state, law)
    c = mod.tensor
    assert rel_err(c.transpose(2, 3, 0, 1), c) < 1e-12  # C_ijkl = C_klij
    # the condensed matrix is symmetric *before* voigt_stiffness symmetrises it
    d = res.packing.dim
    _, _, n_sym = macro_basis(d)
    raw = condense(macro_stiffness(c, 1.0), n_sym)
    assert rel_err(raw, raw.T) < 1e-12
    eig = np.linalg.eigvalsh(mod.voigt)
    assert eig.min() > 1e-3 * eig.max()
    assert all(v > 0 for k, v in mod.moduli.items() if k[0] in "EG")
    # voigt_stiffness is that condensed matrix (its symmetrisation changes nothing)
    assert rel_err(mod.voigt, raw) < 1e-12


# ----------------------------------------------------------------------------- isotropy
@pytest.fixture(scope="module", params=[(2, 150, 0), (2, 150, 1), (3, 100, 1), (3, 100, 2)],
                ids=lambda p: f"{p[0]}D-n{p[1]}-seed{p[2]}")
def isotropic_packing(request):
    dim, n, seed = request.param
    return generate(dim, n, bonded_law(), seed)


def iso_stiffness(dim, s, kn, ks):
    """Closed-form isotropic uniform-strain tensor: A = sym/(d(d+2)), B = I/d."""
    sym, ik_jl, _ = deltas(dim)
    return s * ((kn - ks) * sym / (dim * (dim + 2)) + ks * ik_jl / dim)


def _basis(d):
    """Strain basis of the macroscopic unknowns, written out independently of granmech:
    normal (e_a e_a), symmetric shear (e_k e_l + e_l e_k)/2, skew (e_k e_l - e_l e_k)/2."""
    e = np.eye(d)
    pairs = [(0, 1)] if d == 2 else [(1, 2), (2, 0), (0, 1)]
    mats = [np.outer(e[a], e[a]) for a in range(d)]
    mats += [0.5 * (np.outer(e[k], e[l]) + np.outer(e[l], e[k])) for k, l in pairs]
    mats += [0.5 * (np.outer(e[k], e[l]) - np.outer(e[l], e[k])) for k, l in pairs]
    return np.array(mats)


def test_random_packing_tensor_is_the_fabric_formula(isotropic_packing):
    """With constant kn, ks: C = S[(kn-ks) <nnnn> + ks <nn> (x) I] exactly."""
    r = isotropic_packing
    res = uniform_strain_moduli(r.packing, r.contacts, r.state, bonded_law())
    s, a, b = fabric(r.contacts, r.packing.volume)
    d = r.packing.dim
    expected = s * ((KN - KS) * a + KS * np.einsum("ik,jl->ijkl", b, np.eye(d)))
    assert rel_err(res.tensor, expected) < 1e-10


def test_random_packing_bulk_and_shear_closed_forms(isotropic_packing):
    """Isotropic uniform-strain moduli: 2D K = sum(kn l^2)/(4V), G = sum((kn+ks) l^2)/(8V);
    3D K = sum(kn l^2)/(9V), G = sum((2kn+3ks) l^2)/(30V).

    The Voigt-average bulk modulus is exact for *any* fabric: it is 1^T D 1 / d^2 with
    1 the isotropic strain, which does not couple to the rotation (K l = kn l), and
    sum_ij C_iijj = sum kn l^2 / V.  The Voigt-average shear of the uncondensed matrix is
    also exact for any fabric; moment balance (condensing the mean rotation) lowers it
    by a term quadratic in the deviatoric fabric F = <nn> - I/d:

    * 2D: exactly ks S |F|^2 / 4 (derived: M_ww = ks S/4, M_(xy)w = ks S F_xx,
      M_xw = -M_yw = -ks S F_xy / 2);
    * 3D: G_V(M_sw M_ww^-1 M_ws) with M_ww = ks S (2I/3 - F)/4 and
      M_sw[s, a] = ks S e_abc (T_s F)_cb / 2.
    """
    r = isotropic_packing
    d = r.packing.dim
    res = uniform_strain_moduli(r.packing, r.contacts, r.state, bonded_law())
    iso = isotropic_moduli(res.voigt)
    s, _, b = fabric(r.contacts, r.packing.volume)
    f = b - np.eye(d) / d
    sum_l2 = np.sum(r.contacts.branch**2) / r.packing.volume
    assert s == pytest.approx(sum_l2, rel=1e-14)
    if d == 2:
        bulk, shear = KN * s / 4, (KN + KS) * s / 8
        correction = KS * s * np.sum(f * f) / 4
    else:
        bulk, shear = KN * s / 9, (2 * KN + 3 * KS) * s / 30
        eps = np.zeros((3, 3, 3))
        eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
        eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
        t_sym = _basis(3)[:6]
        m_ww = KS * s * (2.0 / 3.0 * np.eye(3) - f) / 4
        m_sw = np.array([[KS * s / 2 * np.einsum("bc,cd,db->", eps[a], t, f) for a in range(3)]
                         for t in t_sym])
        x = m_sw @ np.linalg.solve(m_ww, m_sw.T)
        correction = (np.trace(x[:3, :3]) - (x[0, 1] + x[0, 2] + x[1, 2]) + 3 * np.trace(x[3:, 3:])) / 15
    assert iso["bulk"] == pytest.approx(bulk, rel=1e-10)
    assert iso["shear"] == pytest.approx(shear - correction, rel=1e-10)
    # the correction is second order in a small anisotropy
    assert 0 <= correction < 1e-2 * shear


def test_directional_moduli_within_the_fabric_bound(isotropic_packing):
    """E_xx, E_yy, (E_zz), G_ab deviate from the isotropic values by the fabric anisotropy.

    Bound: with M the macroscopic stiffness (normal, shear and skew components) of the
    sampled fabric and M_iso that of the isotropic fabric (A = sym/(d(d+2)), B = I/d),
    let eta = ||M_iso^-1/2 (M - M_iso) M_iso^-1/2||_2.  Then (1-eta) M_iso <= M <=
    (1+eta) M_iso in the Loewner order; condensing the rotation is a Schur complement,
    monotone and homogeneous, and M_iso has no normal/shear-rotation coupling, so
    (1-eta) D_iso <= D <= (1+eta) D_iso and, for the compliances, every diagonal entry
    obeys S_aa in [S_iso,aa/(1+eta), S_iso,aa/(1-eta)]:  |E_a/E_iso - 1| <= eta and
    |G_ab/G_iso - 1| <= eta.  eta is computed from the contact normals only (not from
    granmech's tensor), and is itself small for a statistically isotropic packing.
    """
    r = isotropic_packing
    d = r.packing.dim
    res = uniform_strain_moduli(r.packing, r.contacts, r.state, bonded_law())
    s, a, b = fabric(r.contacts, r.packing.volume)
    c_fab = s * ((KN - KS) * a + KS * np.einsum("ik,jl->ijkl", b, np.eye(d)))
    c_iso = iso_stiffness(d, s, KN, KS)
    t = _basis(d)
    m = np.einsum("mij,ijkl,pkl->mp", t, c_fab, t)
    m_iso = np.einsum("mij,ijkl,pkl->mp", t, c_iso, t)
    w, u = np.linalg.eigh(m_iso)
    assert w.min() > 0
    half = u @ np.diag(w**-0.5) @ u.T
    eta = float(np.abs(np.linalg.eigvalsh(half @ (m - m_iso) @ half)).max())
    assert eta < 0.2, "the generated packing should be statistically isotropic"
    n_sym = d * (d + 1) // 2
    if d == 2:
        k_iso, g_iso = s * KN / 4, s * (KN + KS) / 8
        e_iso = 4 * k_iso * g_iso / (k_iso + g_iso)
        axes, shears = "xy", ["xy"]
    else:
        k_iso, g_iso = s * KN / 9, s * (2 * KN + 3 * KS) / 30
        e_iso = 9 * k_iso * g_iso / (3 * k_iso + g_iso)
        axes, shears = "xyz", ["yz", "zx", "xy"]
    s_iso = np.linalg.inv(m_iso[:n_sym, :n_sym])
    assert 1 / s_iso[0, 0] == pytest.approx(e_iso, rel=1e-12)
    assert 1 / s_iso[d, d] == pytest.approx(g_iso, rel=1e-12)
    deviations = [res.moduli[f"E_{x}{x}"] / e_iso - 1 for x in axes]
    deviations += [res.moduli[f"G_{g}"] / g_iso - 1 for g in shears]
    assert max(abs(v) for v in deviations) <= eta * (1 + 1e-9) + 1e-12
    # the uniform-strain Voigt moduli are not all equal: the bound is not trivially met
    assert max(abs(v) for v in deviations) > 1e-4


# ----------------------------------------------------------------------------- rotation
def rotation(dim):
    if dim == 2:
        a = 0.61
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q, rr = np.linalg.qr(np.random.default_rng(42).normal(size=(3, 3)))
    q = q * np.sign(np.diag(rr))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("key", [(2, "bonded"), (3, "bonded"), (2, "hertz-mindlin"), (3, "hertz-mindlin")])
def test_rigid_rotation_rotates_the_tensor(generated, key):
    res, law = generated[key]
    d = res.packing.dim
    q = rotation(d)
    m0 = uniform_strain_moduli(res.packing, res.contacts, res.state, law)
    rot = res.packing.rotated(q)
    m1, cs1 = moduli_of(rot, law)
    assert cs1.n_contacts == res.contacts.n_contacts
    expected = np.einsum("ai,bj,ck,dl,ijkl->abcd", q, q, q, q, m0.tensor)
    assert rel_err(m1.tensor, expected) < 1e-10
    i0, i1 = isotropic_moduli(m0.voigt), isotropic_moduli(m1.voigt)
    assert i1["bulk"] == pytest.approx(i0["bulk"], rel=1e-10)
    assert i1["shear"] == pytest.approx(i0["shear"], rel=1e-10)
    # the trace invariants of C too
    assert np.einsum("iijj->", m1.tensor) == pytest.approx(np.einsum("iijj->", m0.tensor), rel=1e-10)
    assert np.einsum("ijij->", m1.tensor) == pytest.approx(np.einsum("ijij->", m0.tensor), rel=1e-10)


# ----------------------------------------------------------------------------- driver
@pytest.mark.parametrize("dim", [2, 3])
def test_stress_increment_gives_the_compliance_strain(generated, dim):
    """Bonded contacts: Eq. 14 is exact, d eps = D^-1 d sigma (D = voigt_stiffness)."""
    res, law = generated[(dim, "bonded")]
    p = P2D if dim == 2 else P3D
    d_sigma = 0.01 * p
    model = UniformStrainModel(law, tolerance=1e-12)
    ms = model.start(res.packing, res.contacts, res.state)
    np.testing.assert_allclose(ms.stress, p * np.eye(dim), rtol=1e-8, atol=1e-8 * p)
    axis = "yy" if dim == 2 else "zz"
    _, rec = model.step(ms, Control.stress_path(dim, {axis: d_sigma}))
    voigt = uniform_strain_moduli(res.packing, res.contacts, res.state, law).voigt
    ds = np.zeros(voigt.shape[0])
    ds[dim - 1] = d_sigma
    predicted = np.linalg.solve(voigt, ds)
    assert rel_err(voigt_vector(rec.strain), predicted) < 1e-6
    assert predicted[dim - 1] > 0  # compression shortens the axis
    expected_stress = p * np.eye(dim)
    expected_stress[dim - 1, dim - 1] += d_sigma
    np.testing.assert_allclose(rec.stress, expected_stress, rtol=0, atol=1e-9 * p)
    assert rec.volumetric_strain > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_load_unload_returns_to_the_start_stress(generated, dim):
    res, law = generated[(dim, "bonded")]
    p = P2D if dim == 2 else P3D
    axis = "yy" if dim == 2 else "zz"
    model = UniformStrainModel(law, tolerance=1e-12)
    ms0 = model.start(res.packing, res.contacts, res.state)
    ms1, rec1 = model.step(ms0, Control.stress_path(dim, {axis: 0.01 * p}))
    ms2, rec2 = model.step(ms1, Control.stress_path(dim, {axis: -0.01 * p}))
    np.testing.assert_allclose(rec2.stress, ms0.stress, rtol=0, atol=1e-10 * p)
    # moment balance: the skew part of the stress stays zero
    for rec in (rec1, rec2):
        assert np.abs(rec.stress - rec.stress.T).max() <= 1e-12 * p
    # one increment at constant load re-establishes equilibrium on the updated geometry
    # (the geometric effect of the contact forces lags one increment, see the xfail
    # below); then strain, positions and the state's own Eq. 13 stress are back at the
    # start up to second-order terms
    ms3, rec3 = model.step(ms2, Control.stress_path(dim, {}))
    peak = np.abs(rec1.strain).max()
    assert peak > 1e-7
    assert np.abs(rec3.strain).max() <= 1e-3 * peak
    move = np.abs(ms1.packing.positions - ms0.packing.positions).max()
    assert np.abs(ms3.packing.positions - ms0.packing.positions).max() <= 1e-3 * move
    own = stress(ms3.contacts.branch, ms3.contact_state.forces(ms3.contacts.normal), ms3.packing.volume)
    assert np.abs(own - ms0.stress).max() <= 1e-3 * 0.01 * p


def test_state_stress_is_the_eq13_stress_of_the_state_and_unloading_returns():
    """With ``geometric=True`` (equilibrium on the deformed configuration),
    SystemState.stress is the Eq. 13 stress of the returned packing/contacts/contact
    state (what start() would compute), and a bonded packing loaded by d sigma and
    unloaded by -d sigma returns to its start strain up to second-order terms (<< 1e-3
    of the loading strain).  (In the paper's small-strain increments, the default, the
    recorded stress is the one on each increment's start configuration.)"""
    res = generate(2, 80, bonded_law(), seed=1)
    law = bonded_law()
    model = UniformStrainModel(law, tolerance=1e-12, geometric=True)
    ms0 = model.start(res.packing, res.contacts, res.state)
    ds = 1e-3 * P2D
    ms1, rec1 = model.step(ms0, Control.stress_path(2, {"yy": ds}))
    ms2, _ = model.step(ms1, Control.stress_path(2, {"yy": -ds}))
    own1 = stress(ms1.contacts.branch, ms1.contact_state.forces(ms1.contacts.normal), ms1.packing.volume)
    own2 = stress(ms2.contacts.branch, ms2.contact_state.forces(ms2.contacts.normal), ms2.packing.volume)
    assert np.abs(own1 - ms1.stress).max() <= 1e-6 * ds
    assert np.abs(own2 - ms0.stress).max() <= 1e-3 * ds
    assert np.abs(ms2.strain).max() <= 1e-3 * np.abs(rec1.strain).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_frictional_compression_slides_progressively(generated, dim):
    """Biaxial (2D: d sigma_yy > 0) / triaxial (3D: d sigma_zz > 0) compression with
    Hertz-Mindlin contacts: the stress ratio rises monotonically, the lateral stress is
    held, more and more contacts slide, and the tangent stiffness falls."""
    res, law = generated[(dim, "hertz-mindlin")]
    p = P2D if dim == 2 else P3D
    axis = "yy" if dim == 2 else "zz"
    model = UniformStrainModel(law)
    ms = model.start(res.packing, res.contacts, res.state)
    assert not ms.contact_state.sliding.any()
    recs = []
    for _ in range(30):
        ms, rec = model.step(ms, Control.stress_path(dim, {axis: 0.05 * p}))
        recs.append(rec)
    ratio = np.array([r.stress_ratio for r in recs])
    sliding = np.array([r.sliding_fraction for r in recs])
    axial = np.array([r.strain[dim - 1, dim - 1] for r in recs])
    assert np.all(np.diff(ratio) > 0)
    np.testing.assert_allclose(ratio, 1 + 0.05 * np.arange(1, 31), rtol=1e-6)
    for r in recs:
        lateral = np.diag(r.stress)[:-1]
        np.testing.assert_allclose(lateral, p, rtol=1e-6)
        assert np.abs(r.stress - np.diag(np.diag(r.stress))).max() < 1e-6 * p  # no shear stress
    # sliding grows with the stress ratio (block means, as single steps may unload a few)
    blocks = sliding.reshape(3, 10).mean(axis=1)
    assert blocks[0] < blocks[1] < blocks[2]
    assert sliding[0] < 0.05 and sliding[-1] > 0.1
    # axial strain increases every increment, and faster at the end (softening)
    d_axial = np.diff(np.concatenate([[0.0], axial]))
    assert np.all(d_axial > 0)
    assert d_axial[-5:].mean() > 1.05 * d_axial[:5].mean()
    # sliding contacts sit on the Coulomb limit
    st = ms.contact_state
    mu = law.friction_coefficient
    on = st.sliding
    assert on.any()
    np.testing.assert_allclose(np.linalg.norm(st.tangential_force[on], axis=1), mu * st.normal_force[on],
                               rtol=1e-9)
    assert np.all(np.linalg.norm(st.tangential_force, axis=1) <= mu * st.normal_force * (1 + 1e-9) + 1e-300)
