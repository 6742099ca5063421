"""Order measures of contact networks (granmech.order): known lattices and random bonds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.contacts import detect_contacts
from granmech.errors import GranmechError
from granmech.lattices import face_centred_cubic, hexagonal, simple_cubic
from granmech.order import local_psi6, max_normal_bin_fraction, packing_order, psi6_global, q6_global
from granmech.packing import Packing


def _random_overlapping(dim: int, n: int, seed: int):
    """Random points (overlapping particles): bonds of random direction."""
    rng = np.random.default_rng(seed)
    side = 20.0 if dim == 2 else 10.0
    pk = Packing.create(rng.uniform(0.0, side, (n, dim)), 0.7, np.eye(dim) * side)
    return pk, detect_contacts(pk)


def test_a_hexagonal_lattice_is_one_crystal():
    pk = hexagonal(1.0, 6, 4)
    cs = detect_contacts(pk)
    assert cs.n_contacts == 3 * pk.n_particles
    np.testing.assert_allclose(np.abs(local_psi6(cs)), 1.0, atol=1e-12)
    assert psi6_global(pk.positions, cs) == pytest.approx(1.0, abs=1e-12)
    assert max_normal_bin_fraction(cs.normal) == 1.0


def test_a_rotated_hexagonal_lattice_is_still_one_crystal():
    """|psi_6| and the bin fraction do not depend on the crystal's orientation (the
    bin is placed where the normals are, not on a fixed grid whose edge could split
    the six bond directions)."""
    cs = detect_contacts(hexagonal(1.0, 6, 4))
    for angle in (np.radians(2.5), np.radians(17.0), np.radians(59.999)):
        c, s = math.cos(angle), math.sin(angle)
        normals = cs.normal @ np.array([[c, s], [-s, c]])
        assert max_normal_bin_fraction(normals) == 1.0
        psi = abs(np.mean(np.exp(6j * np.arctan2(normals[:, 1], normals[:, 0]))))
        assert psi == pytest.approx(1.0, abs=1e-12)


def test_fcc_and_simple_cubic_q6():
    """Steinhardt et al. (1983): Q6 = 0.5745 (FCC), 0.3536 (simple cubic)."""
    for pk, q6 in ((face_centred_cubic(1.0, 3), 0.57452), (simple_cubic(1.0, 3), 0.35355)):
        cs = detect_contacts(pk)
        assert q6_global(pk.positions, cs) == pytest.approx(q6, abs=1e-5)


def test_random_bonds_have_small_order():
    """Random bond directions: E|psi_6|^2 = E[Q6^2] = 1/C for C bonds.  |psi_6| is then
    Rayleigh distributed (P(|psi_6| > 4/sqrt(C)) = exp(-16)); C Q6^2 is chi-square with
    13 degrees of freedom over 13 (P(Q6 > 2/sqrt(C)) < 1e-7); the bin fraction of
    uniform angles is 5/60 plus its fluctuation, far below a crystal's 1."""
    pk, cs = _random_overlapping(2, 400, 0)
    c = cs.n_contacts
    assert c > 500
    assert psi6_global(pk.positions, cs) < 4.0 / math.sqrt(c)
    assert max_normal_bin_fraction(cs.normal) < 5.0 / 60.0 + 4.0 / math.sqrt(c) + 0.02
    pk, cs = _random_overlapping(3, 400, 1)
    c = cs.n_contacts
    assert c > 500
    assert q6_global(pk.positions, cs) < 2.0 / math.sqrt(c)


def test_k_grains_of_different_orientation_give_psi6_near_one_over_sqrt_k():
    """Bonds of k equal grains whose orientations are spread over the 60 deg period:
    |psi_6| = 0 (the six-fold phases cancel) and the bin fraction is 1/k."""
    cs = detect_contacts(hexagonal(1.0, 6, 4))
    k = 6
    parts = []
    for g in range(k):
        a = math.radians(60.0 * g / k)
        c, s = math.cos(a), math.sin(a)
        parts.append(cs.normal @ np.array([[c, s], [-s, c]]))
    normals = np.concatenate(parts)
    assert max_normal_bin_fraction(normals) == pytest.approx(1.0 / k)
    assert abs(np.mean(np.exp(6j * np.arctan2(normals[:, 1], normals[:, 0])))) < 1e-12


def test_max_normal_bin_fraction_counts_and_wraps():
    angles = np.radians([0.0, 1.0, 4.0, 30.0, 59.0, 119.5, 200.0])
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    # modulo 60: 0, 1, 4, 30, 59, 59.5, 20 -> the window [59, 4] (wrapping) holds 5
    assert max_normal_bin_fraction(normals) == pytest.approx(5 / 7)
    assert max_normal_bin_fraction(normals, width_deg=1.0) == pytest.approx(3 / 7)  # 59, 59.5, 0
    assert max_normal_bin_fraction(-normals) == max_normal_bin_fraction(normals)  # sign free
    assert math.isnan(max_normal_bin_fraction(np.zeros((0, 2))))
    with pytest.raises(GranmechError):
        max_normal_bin_fraction(normals, width_deg=0.0)


def test_packing_order_keys_and_dimension_checks():
    pk = hexagonal(1.0, 4, 3)
    cs = detect_contacts(pk)
    out = packing_order(pk, cs)
    assert set(out) == {"n_bonds", "random_bond_scale", "psi6", "max_normal_bin_fraction"}
    assert out["n_bonds"] == cs.n_contacts
    pk3 = face_centred_cubic(1.0, 2)
    out3 = packing_order(pk3, detect_contacts(pk3))
    assert set(out3) == {"n_bonds", "random_bond_scale", "q6"}
    with pytest.raises(GranmechError):
        psi6_global(pk3.positions, detect_contacts(pk3))
    with pytest.raises(GranmechError):
        q6_global(pk.positions, cs)


def test_crystalline_flag_marks_lattices_and_spares_random_bonds():
    """A crystal is flagged partly crystalline (the report's warning), random bonds are not."""
    from granmech.order import crystalline_flag

    for pk in (hexagonal(1.0, 6, 4), face_centred_cubic(1.0, 3)):
        flag = crystalline_flag(packing_order(pk, detect_contacts(pk)))
        assert flag is not None and flag.startswith("partly crystalline")
    for dim in (2, 3):
        pk, cs = _random_overlapping(dim, 400, dim)
        assert crystalline_flag(packing_order(pk, cs)) is None
