"""Contact laws: Hertz-Mindlin (Appendix I, Eqs. 24-31) and linear bonded (Table 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.contacts import contacts_from_pairs
from granmech.errors import GranmechError
from granmech.laws import HertzMindlin, LinearBonded, RotationalSprings, effective_radius, make_law
from granmech.laws.base import ContactState, check_overlaps
from granmech.packing import Packing

G3, NU3 = 29e9, 0.2  # packing C (Table 2)
G2, NU2 = 2.1e9, 0.1  # packings A, B
PHI = 15.0


def pair(dim: int, r1: float, r2: float, overlap: float, direction=None):
    """A two-particle periodic packing with one contact of the given overlap."""
    direction = np.ones(dim) if direction is None else np.asarray(direction, float)
    direction = direction / np.linalg.norm(direction)
    side = 20.0 * max(r1, r2)
    pos = np.full((2, dim), 0.3 * side)
    pos[1] = pos[0] + (r1 + r2 - overlap) * direction
    pk = Packing.create(pos, [r1, r2], np.full(dim, side))
    cs = contacts_from_pairs(pk, [0], [1], np.zeros((1, dim), int), keep_all=True)
    return pk, cs


def tangent(normal: np.ndarray, seed: int = 0) -> np.ndarray:
    """A unit vector orthogonal to ``normal`` (C, d)."""
    v = np.random.default_rng(seed).normal(size=normal.shape)
    v -= np.sum(v * normal, axis=1)[:, None] * normal
    return v / np.linalg.norm(v, axis=1)[:, None]


# ----------------------------------------------------------------------------- Hertz, spheres
def test_effective_radius_is_the_harmonic_mean_of_eq27():
    r = effective_radius(np.array([3e-4, 3e-4, 2.0]), np.array([3e-4, 1e-4, 6.0]))
    np.testing.assert_allclose(r, [3e-4, 1.5e-4, 3.0], rtol=1e-15)  # 1/r = (1/r1 + 1/r2)/2


def test_hertz_sphere_force_against_hand_computed_values():
    """f = (4/3) E* sqrt(R*) delta^1.5, E* = G/(1-nu), R* = r/2 (r of Eq. 27).

    Reference numbers (30-digit arithmetic): G = 29 GPa, nu = 0.2, E* = 3.625e10 Pa;
    R1 = R2 = 0.3 mm, delta = 1e-7 m -> R* = 1.5e-4 m, f = 0.018719419506669182 N;
    R1 = 0.3 mm, R2 = 0.1 mm, delta = 2e-7 m -> R* = 7.5e-5 m, f = 0.037438839013338363 N.
    """
    law = HertzMindlin(G3, NU3, PHI)
    assert law.contact_modulus == pytest.approx(3.625e10, rel=1e-15)
    f = law.normal_force(np.array([1e-7, 2e-7]), effective_radius(np.array([3e-4, 3e-4]),
                                                                    np.array([3e-4, 1e-4])), 3)
    np.testing.assert_allclose(f, [0.018719419506669182, 0.037438839013338363], rtol=1e-13)
    # tangent normal stiffness 2 E* sqrt(R* delta), same for both
    kn = law.normal_stiffness(f, effective_radius(np.array([3e-4, 3e-4]), np.array([3e-4, 1e-4])), 3)
    np.testing.assert_allclose(kn, 280791.29260003772, rtol=1e-12)


def test_hertz_no_force_without_overlap():
    law = HertzMindlin(G3, NU3, PHI)
    r = np.full(3, 3e-4)
    np.testing.assert_array_equal(law.normal_force(np.array([0.0, -1e-7, -1.0]), r, 3), 0.0)
    np.testing.assert_array_equal(law.normal_force(np.array([0.0, -1e-7, -1.0]), r, 2), 0.0)
    np.testing.assert_array_equal(law.normal_stiffness(np.array([0.0, -1.0]), r[:2], 3), 0.0)


@pytest.mark.parametrize("r1,r2", [(3e-4, 3e-4), (3e-4, 1.2e-4)])
def test_sphere_kn_is_eq28_and_the_derivative_of_the_force(r1, r2):
    law = HertzMindlin(G3, NU3, PHI)
    r = effective_radius(np.array([r1]), np.array([r2]))
    for delta in (1e-9, 1e-7, 3e-6):
        d = np.array([delta])
        fn = law.normal_force(d, r, 3)
        kn = law.normal_stiffness(fn, r, 3)
        c1 = (3.0 * r * G3**2 / (1.0 - NU3) ** 2) ** (1.0 / 3.0)  # Eq. 30
        np.testing.assert_allclose(kn, c1 * fn ** (1.0 / 3.0), rtol=1e-12)  # Eq. 28, alpha = 1/3
        h = 1e-4 * delta
        fd = (law.normal_force(d + h, r, 3) - law.normal_force(d - h, r, 3)) / (2 * h)
        np.testing.assert_allclose(kn, fd, rtol=1e-6)


# ----------------------------------------------------------------------------- Hertz, disks
def disk_compliance(f, r, g=G2, nu=NU2):
    """Eq. 24 as printed, with A of Eq. 26: (1-nu)/(pi G) [2 ln(2r/A) - 1] (1/Pa)."""
    a = math.sqrt(2.0 * r * (1.0 - nu) * f / (math.pi * g))
    return (1.0 - nu) / (math.pi * g) * (2.0 * math.log(2.0 * r / a) - 1.0)


def disk_overlap(f, r, g=G2, nu=NU2):
    """The integral of Eq. 24 from f = 0: delta = 2(1-nu)/(pi G) f ln(2r/A(f))."""
    a = math.sqrt(2.0 * r * (1.0 - nu) * f / (math.pi * g))
    return 2.0 * (1.0 - nu) / (math.pi * g) * f * math.log(2.0 * r / a)


def test_disk_compliance_against_hand_computed_values():
    """G = 2.1 GPa, nu = 0.1, r = 6.35 mm, f = 200 N/m (30-digit arithmetic):
    A = 1.8614592327835113e-5 m, 1/kn = 1.6439554609821386e-9 1/Pa,
    delta = 3.5607479672646693e-7 m."""
    law = HertzMindlin(G2, NU2, PHI)
    r = np.array([6.35e-3])
    kn = law.normal_stiffness(np.array([200.0]), r, 2)
    np.testing.assert_allclose(1.0 / kn, 1.6439554609821386e-9, rtol=1e-12)
    assert disk_compliance(200.0, 6.35e-3) == pytest.approx(1.6439554609821386e-9, rel=1e-12)
    assert disk_overlap(200.0, 6.35e-3) == pytest.approx(3.5607479672646693e-7, rel=1e-12)
    np.testing.assert_allclose(law.normal_force(np.array([3.5607479672646693e-7]), r, 2), 200.0,
                               rtol=1e-10)


@pytest.mark.parametrize("r1,r2", [(6.35e-3, 6.35e-3), (6.35e-3, 4.5357e-3)])
def test_disk_kn_is_the_reciprocal_of_eq24_and_the_derivative_of_the_force(r1, r2):
    law = HertzMindlin(G2, NU2, PHI)
    r = effective_radius(np.array([r1]), np.array([r2]))
    for f in (0.1, 20.0, 200.0, 5000.0):
        kn = law.normal_stiffness(np.array([f]), r, 2)
        np.testing.assert_allclose(1.0 / kn, disk_compliance(f, r[0]), rtol=1e-12)
        delta = disk_overlap(f, r[0])
        h = 1e-4 * delta
        fd = (law.normal_force(np.array([delta + h]), r, 2)
              - law.normal_force(np.array([delta - h]), r, 2)) / (2 * h)
        np.testing.assert_allclose(kn, fd, rtol=1e-6)


def test_disk_force_overlap_round_trip():
    """normal_force inverts delta(f) = 2(1-nu)/(pi G) f ln(2r/A(f)) (Lambert W)."""
    law = HertzMindlin(G2, NU2, PHI)
    r = 6.35e-3
    forces = np.geomspace(1e-3, 1e4, 15)
    deltas = np.array([disk_overlap(f, r) for f in forces])
    assert np.all(np.diff(deltas) > 0)  # monotone: the inverse is unique
    back = law.normal_force(deltas, np.full(forces.size, r), 2)
    np.testing.assert_allclose(back, forces, rtol=1e-10)


# ----------------------------------------------------------------------------- tangential
@pytest.mark.parametrize("dim,g,nu", [(2, G2, NU2), (3, G3, NU3)])
def test_kt_over_kn_is_c2_at_zero_shear_force(dim, g, nu):
    law = HertzMindlin(g, nu, PHI)
    r = 3e-4 if dim == 3 else 6.35e-3
    pk, cs = pair(dim, r, r, 1e-3 * r)
    st = law.initial_state(cs, pk.radii)
    assert st.normal_force[0] > 0 and not st.lost[0]
    kn, kt = law.stiffness(st, cs, pk.radii)
    c2 = 2.0 * (1.0 - nu) / (2.0 - nu)  # Eq. 31
    assert law.stiffness_ratio == pytest.approx(c2, rel=1e-15)
    np.testing.assert_allclose(kt / kn, c2, rtol=1e-13)
    assert 0.66 < c2 < 1.0  # "within the range of 0.66 Kn to Kn" (paper)


@pytest.mark.parametrize("dim,g,nu,power", [(2, G2, NU2, 0.5), (3, G3, NU3, 1.0 / 3.0)])
def test_kt_reduction_with_shear_force(dim, g, nu, power):
    """Eq. 25 (disks, ^1/2) and Eq. 29 (spheres, ^1/3): kt = C2 kn (1 - fs/(fn tan phi))^p."""
    law = HertzMindlin(g, nu, PHI)
    r = 3e-4 if dim == 3 else 6.35e-3
    pk, cs = pair(dim, r, r, 1e-3 * r)
    st0 = law.initial_state(cs, pk.radii)
    fn = st0.normal_force[0]
    t = tangent(cs.normal)
    c2 = 2.0 * (1.0 - nu) / (2.0 - nu)
    for ratio in (0.0, 0.1, 0.5, 0.9, 0.999):
        fs = ratio * fn * math.tan(math.radians(PHI))
        st = ContactState(st0.normal_force, fs * t, st0.sliding, st0.lost)
        kn, kt = law.stiffness(st, cs, pk.radii)
        np.testing.assert_allclose(kt, c2 * kn * (1.0 - ratio) ** power, rtol=1e-12)
        np.testing.assert_allclose(kn, law.normal_stiffness(st0.normal_force, effective_radius(
            pk.radii[cs.i], pk.radii[cs.j]), dim), rtol=1e-15)  # kn does not depend on fs


@pytest.mark.parametrize("dim", [2, 3])
def test_coulomb_limit_and_sliding(dim):
    law = HertzMindlin(G3, NU3, PHI)
    r = 3e-4
    pk, cs = pair(dim, r, r, 1e-3 * r)
    st0 = law.initial_state(cs, pk.radii)
    fn = st0.normal_force[0]
    t = tangent(cs.normal, seed=1)
    # a small tangential approach: elastic, ft = kt dt
    kn, kt = law.stiffness(st0, cs, pk.radii)
    small = 1e-4 * fn * math.tan(math.radians(PHI)) / kt[0]
    st1 = law.update(st0, cs, pk.radii, small * t)
    assert not st1.sliding[0]
    np.testing.assert_allclose(st1.tangential_force, kt[0] * small * t, rtol=1e-12)
    np.testing.assert_allclose(st1.normal_force, fn, rtol=1e-14)  # purely tangential approach
    # a large one: capped at fn tan(phi), sliding, no tangential stiffness
    st2 = law.update(st0, cs, pk.radii, 1e-3 * r * t)
    assert st2.sliding[0] and not st2.lost[0]
    np.testing.assert_allclose(np.linalg.norm(st2.tangential_force, axis=1),
                               fn * math.tan(math.radians(PHI)), rtol=1e-12)
    np.testing.assert_allclose(st2.tangential_force[0] / np.linalg.norm(st2.tangential_force[0]), t[0],
                               atol=1e-12)  # along the slip direction
    kn2, kt2 = law.stiffness(st2, cs, pk.radii)
    assert kt2[0] == 0.0 and kn2[0] > 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_contact_lost_when_separating(dim):
    law = HertzMindlin(G3, NU3, PHI)
    r = 3e-4
    # along x, so that |n| = 1 exactly and overlap + dn can be exactly zero
    pk, cs = pair(dim, r, r, 1e-3 * r, direction=np.eye(dim)[0])
    overlap = cs.overlap[0]
    np.testing.assert_array_equal(cs.normal, np.eye(dim)[:1])
    t = np.eye(dim)[1:2]
    st0 = law.initial_state(cs, pk.radii)
    st0 = law.update(st0, cs, pk.radii, 1e-9 * t)  # with some tangential force
    assert np.linalg.norm(st0.tangential_force) > 0
    for dn in (-overlap, -1.5 * overlap):  # overlap + dn <= 0
        st = law.update(st0, cs, pk.radii, dn * cs.normal + 1e-9 * t)
        assert st.lost[0] and not st.sliding[0]
        assert st.normal_force[0] == 0.0
        np.testing.assert_array_equal(st.tangential_force, 0.0)
        kn, kt = law.stiffness(st, cs, pk.radii)
        assert kn[0] == 0.0 and kt[0] == 0.0
    # a contact approaching a little less than the overlap keeps a (small) force
    st = law.update(st0, cs, pk.radii, -0.99 * overlap * cs.normal)
    assert not st.lost[0] and st.normal_force[0] > 0


# ----------------------------------------------------------------------------- bonded
@pytest.mark.parametrize("dim", [2, 3])
def test_bonded_law_carries_tension_and_never_slides(dim):
    kn, ks = 17.5e5, 8.8e5
    law = LinearBonded(kn, ks)
    r = 1e-3
    pk, cs = pair(dim, r, r, -1e-5)  # a gap: negative overlap
    st0 = law.initial_state(cs, pk.radii)
    np.testing.assert_allclose(st0.normal_force, kn * -1e-5, rtol=1e-9)
    assert st0.normal_force[0] < 0 and not st0.lost[0]
    t = tangent(cs.normal)
    st = law.update(st0, cs, pk.radii, -2e-5 * cs.normal + 1.0 * t)  # huge tangential approach
    np.testing.assert_allclose(st.normal_force, kn * (-1e-5 - 2e-5), rtol=1e-9)
    np.testing.assert_allclose(st.tangential_force, ks * 1.0 * t, rtol=1e-14)
    assert not st.sliding[0] and not st.lost[0]
    kn_, kt_ = law.stiffness(st, cs, pk.radii)
    assert kn_[0] == kn and kt_[0] == ks
    assert law.friction_coefficient == math.inf


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("make", [
    lambda: LinearBonded(-1.0, 1.0),
    lambda: LinearBonded(0.0, 1.0),
    lambda: LinearBonded(1.0, -1.0),
    lambda: LinearBonded(float("nan"), 1.0),
    lambda: HertzMindlin(29e9, 0.2, 90.0),
    lambda: HertzMindlin(29e9, 0.2, -1.0),
    lambda: HertzMindlin(29e9, 0.5, 15.0),
    lambda: HertzMindlin(29e9, -0.1, 15.0),
    lambda: HertzMindlin(-29e9, 0.2, 15.0),
    lambda: HertzMindlin(29e9, 0.2, 15.0, c2=0.0),
    lambda: make_law("elastic", kn=1.0, ks=1.0),
    lambda: make_law("bonded", kn=1.0),
    lambda: make_law("hertz-mindlin", shear_modulus=1e9, poisson_ratio=0.2, friction_angle=95.0),
    lambda: RotationalSprings(rolling=-1.0),
])
def test_invalid_parameters_raise(make):
    with pytest.raises(GranmechError):
        make()


def test_make_law_builds_the_named_law():
    law = make_law("hertz-mindlin", shear_modulus="29e9", poisson_ratio=0.2, friction_angle=15)
    assert isinstance(law, HertzMindlin) and law.shear_modulus == 29e9
    assert law.friction_coefficient == pytest.approx(math.tan(math.radians(15.0)), rel=1e-15)
    law = make_law("bonded", kn=17.5e5, ks=8.8e5)
    assert isinstance(law, LinearBonded) and (law.kn, law.ks) == (17.5e5, 8.8e5)


def test_check_overlaps_limit():
    """The limit is granmech.plausibility's, a fraction of the smaller diameter (2e-4 m)."""
    from granmech.plausibility import MAX_OVERLAP_FRACTION

    law = HertzMindlin(G3, NU3, PHI)
    pk, cs = pair(3, 3e-4, 1e-4, 0.96 * MAX_OVERLAP_FRACTION * 2e-4)
    check_overlaps(cs, pk.radii, law.name)  # just inside: accepted
    pk, cs = pair(3, 3e-4, 1e-4, 1.04 * MAX_OVERLAP_FRACTION * 2e-4)
    with pytest.raises(GranmechError, match=f"overlap too large.*26 % of the smaller diameter .limit "
                                            f"{100 * MAX_OVERLAP_FRACTION:g} %"):
        check_overlaps(cs, pk.radii, law.name)


# ----------------------------------------------------------------------------- state
@pytest.mark.parametrize("dim", [2, 3])
def test_rotated_to_keeps_magnitude_and_makes_ft_tangent(dim):
    rng = np.random.default_rng(7)
    c = 40
    n0 = rng.normal(size=(c, dim))
    n0 /= np.linalg.norm(n0, axis=1)[:, None]
    ft = tangent(n0, seed=2) * rng.uniform(0.1, 5.0, (c, 1))
    n1 = n0 + 0.05 * rng.normal(size=(c, dim))
    n1 /= np.linalg.norm(n1, axis=1)[:, None]
    st = ContactState(rng.uniform(1, 2, c), ft, np.zeros(c, bool), np.zeros(c, bool))
    out = st.rotated_to(n1)
    np.testing.assert_allclose(np.linalg.norm(out.tangential_force, axis=1), np.linalg.norm(ft, axis=1),
                               rtol=1e-13)
    np.testing.assert_allclose(np.sum(out.tangential_force * n1, axis=1), 0.0,
                               atol=1e-13 * np.abs(ft).max())
    np.testing.assert_array_equal(out.normal_force, st.normal_force)
    # the rotated force stays close to the old one for a small change of normal
    assert np.all(np.linalg.norm(out.tangential_force - ft, axis=1) < 0.2 * np.linalg.norm(ft, axis=1))
    # and rotating to the same normals changes nothing
    np.testing.assert_allclose(st.rotated_to(n0).tangential_force, ft, rtol=1e-12, atol=1e-14)


def test_forces_are_normal_plus_tangential():
    n = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    st = ContactState(np.array([2.0, 3.0]), np.array([[0.0, 1.0, 0.0], [0.0, 0.8, -0.6]]),
                      np.zeros(2, bool), np.zeros(2, bool))
    np.testing.assert_allclose(st.forces(n), [[2.0, 1.0, 0.0], [0.0, 2.6, 1.8]], rtol=1e-15)


# ----------------------------------------------------------------------------- increment tangent
def _loaded_pair(dim):
    """A Hertz-Mindlin contact carrying half its Coulomb limit in shear (Mindlin-reduced k_t)."""
    law = HertzMindlin(G3, NU3, PHI)
    r = 3e-4
    pk, cs = pair(dim, r, 0.8 * r, 1e-3 * r)
    st = law.initial_state(cs, pk.radii)
    t = tangent(cs.normal, seed=2)
    st = ContactState(st.normal_force, 0.5 * law.friction_coefficient * st.normal_force[:, None] * t,
                      st.sliding, st.lost)
    return law, pk, cs, st, t


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("case", ["stick", "slide", "slide-compress"])
@pytest.mark.parametrize("fixed_cap", [False, True])
def test_increment_tangent_is_the_derivative_of_the_update(dim, case, fixed_cap):
    """d f / d approach of the update, by central differences: the exact tangent
    (non-symmetric where the contact slides) and the fixed-cap one (symmetric)."""
    law, pk, cs, st, t = _loaded_pair(dim)
    n = cs.normal
    delta = 1e-3 * 3e-4
    approach = {"stick": 1e-3 * delta * t + 1e-2 * delta * n,
                "slide": 2.0 * delta * t,
                "slide-compress": 2.0 * delta * t + 0.1 * delta * n}[case]
    cap = law.friction_coefficient * st.normal_force * 1.3 if fixed_cap else None
    k = law.increment_tangent(st, cs, pk.radii, approach, cap=cap)[0]
    h = 1e-6 * delta
    fd = np.empty((dim, dim))
    for b in range(dim):
        e = np.zeros((1, dim))
        e[0, b] = h
        plus = law.update(st, cs, pk.radii, approach + e, cap=cap).forces(n)[0]
        minus = law.update(st, cs, pk.radii, approach - e, cap=cap).forces(n)[0]
        fd[:, b] = (plus - minus) / (2 * h)
    assert law.update(st, cs, pk.radii, approach, cap=cap).sliding[0] == (case != "stick")
    np.testing.assert_allclose(k, fd, rtol=1e-6, atol=1e-7 * np.abs(k).max())
    if fixed_cap:
        np.testing.assert_array_equal(k, k.T)
        assert np.linalg.eigvalsh(k).min() >= -1e-12 * np.abs(k).max()
    elif case != "stick":
        assert not np.allclose(k, k.T)  # mu k_n u n: Coulomb friction is non-associated


def test_disk_force_root_matches_lambert_w():
    """The Newton root that replaces Lambert W in the 2D force-overlap inversion."""
    from scipy.special import lambertw

    from granmech.laws.hertz_mindlin import _small_root_of_x_log_x

    y = np.concatenate([np.logspace(-15, np.log10(0.367), 400), [1 / np.e - 1e-9]])
    ref = np.real(np.exp(lambertw(-y, k=-1)))
    np.testing.assert_allclose(_small_root_of_x_log_x(y), ref, rtol=1e-12)


# ----------------------------------------------------------------------------- phi_mu = 0
def normal_only_moduli(packing, contacts, kn):
    """Uniform-strain moduli of normal springs only, by hand: for spheres l = |l| n, so
    C_ijkl = (1/V) sum_c k_n |l|^2 n_i n_j n_k n_l (Eq. 8 with K = k_n n n)."""
    from granmech.mechanics.moduli import engineering_moduli, voigt_stiffness

    n = contacts.normal
    weight = kn * np.sum(contacts.branch**2, axis=1)
    tensor = np.einsum("c,ci,cj,ck,cl->ijkl", weight, n, n, n, n) / packing.volume
    return engineering_moduli(voigt_stiffness(tensor))


@pytest.mark.parametrize("dim", [2, 3])
def test_friction_angle_zero_has_no_tangential_stiffness(dim):
    """phi_mu = 0 is frictionless: the contact is at the Coulomb limit from the start, so
    k_t = 0 (Eqs. 25/29 are 0/0 there); the normal part is that of any friction angle."""
    g, nu = (G3, NU3) if dim == 3 else (G2, NU2)
    pk, cs = pair(dim, 3e-4, 2e-4, 1e-7)
    law0, law15 = HertzMindlin(g, nu, 0.0), HertzMindlin(g, nu, 15.0)
    st0 = law0.initial_state(cs, pk.radii)
    kn0, kt0 = law0.stiffness(st0, cs, pk.radii)
    kn15, kt15 = law15.stiffness(law15.initial_state(cs, pk.radii), cs, pk.radii)
    assert kt0[0] == 0.0 and kt15[0] > 0
    assert kn0[0] == kn15[0] > 0
    for consistent in (True, False):
        assert law0.stiffness(st0, cs, pk.radii, consistent=consistent)[1][0] == 0.0
    # a tangential approach builds no tangential force, and the increment tangent is k_n n n
    t = tangent(cs.normal)
    approach = -1e-8 * cs.normal + 1e-8 * t
    st = law0.update(st0, cs, pk.radii, approach)
    np.testing.assert_array_equal(st.tangential_force, 0.0)
    k = law0.increment_tangent(st0, cs, pk.radii, approach)
    np.testing.assert_allclose(k[0] @ t[0], 0.0, atol=1e-12 * kn0[0])


def test_friction_angle_zero_uniform_strain_shear_modulus_is_normal_only(data_dir):
    """YADE packing (100 spheres): G_xy with phi_mu = 0 is the normal-springs-only value
    computed by hand, and well below the 15 degree one (measured: 0.94e8 vs 2.54e8 Pa)."""
    from granmech.contacts import detect_contacts
    from granmech.io import read_packing
    from granmech.hypotheses.uniform_strain import uniform_strain_moduli

    pk = read_packing(str(data_dir / "yade_N100_13digits.spheres")).packing
    cs = detect_contacts(pk)
    moduli = {}
    for phi in (0.0, 15.0):
        law = HertzMindlin(G3, NU3, phi)
        moduli[phi] = uniform_strain_moduli(pk, cs, law.initial_state(cs, pk.radii), law).moduli
    law0 = HertzMindlin(G3, NU3, 0.0)
    kn, _ = law0.stiffness(law0.initial_state(cs, pk.radii), cs, pk.radii)
    by_hand = normal_only_moduli(pk, cs, kn)
    for key in ("G_xy", "G_yz", "G_zx", "E_xx", "E_zz"):
        assert moduli[0.0][key] == pytest.approx(by_hand[key], rel=1e-10), key
    assert moduli[0.0]["G_xy"] < 0.5 * moduli[15.0]["G_xy"]


def test_friction_angle_zero_simulation_moduli_are_a_relaxed_stiffness(data_dir):
    """Frictionless, the YADE packing (297 contacts for 291 free translations: six
    redundant) is nearly a mechanism, and its relaxed moduli are tiny -- but they are a
    number, not garbage: the relaxed Voigt matrix is symmetric positive definite and
    below the uniform-strain one (their difference is positive semi-definite)."""
    from granmech.contacts import detect_contacts
    from granmech.io import read_packing
    from granmech.hypotheses.simulation import simulation_moduli
    from granmech.hypotheses.uniform_strain import uniform_strain_moduli

    pk = read_packing(str(data_dir / "yade_N100_13digits.spheres")).packing
    cs = detect_contacts(pk)
    law = HertzMindlin(G3, NU3, 0.0)
    st = law.initial_state(cs, pk.radii)
    sim = simulation_moduli(pk, cs, st, law)
    us = uniform_strain_moduli(pk, cs, st, law)
    np.testing.assert_allclose(sim.voigt, sim.voigt.T, rtol=0, atol=1e-12 * np.abs(sim.voigt).max())
    assert np.linalg.eigvalsh(sim.voigt).min() > 0
    assert np.linalg.eigvalsh(us.voigt - sim.voigt).min() > -1e-9 * np.abs(us.voigt).max()
    assert all(np.isfinite(v) for v in sim.moduli.values())
    assert sim.moduli["G_xy"] < 1e-2 * us.moduli["G_xy"]


@pytest.mark.parametrize("name,params,expected", [
    ("hertz-mindlin", {"shear_modulus": 29e9}, "needs --poisson-ratio (-), --friction-angle (degrees)"),
    ("bonded", {"kn": 1e6}, "needs --ks (N/m"),
    ("bonded", {"kn": 1e6, "ks": 1e5, "shear_modulus": 1e9}, "unknown parameter(s) shear_modulus"),
    ("bonded", {"kn": "stiff", "ks": 1e5}, "--kn must be a number (N/m"),
    ("hertz-mindlin", {"shear_modulus": float("inf"), "poisson_ratio": 0.2, "friction_angle": 1},
     "--shear-modulus must be a finite number (Pa)"),
])
def test_make_law_names_missing_and_bad_parameters_with_units(name, params, expected):
    """No Python internals (``LinearBonded.__init__() missing ...``) in the message."""
    with pytest.raises(GranmechError) as info:
        make_law(name, **params)
    message = str(info.value)
    assert expected in message
    assert "__init__" not in message and "positional" not in message
