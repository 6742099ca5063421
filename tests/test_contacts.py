"""Contact detection (paper Eq. 1 geometry): lattices, periodic images, branch vectors."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest

from granmech import contacts as gc
from granmech.contacts import DEFAULT_CONTACT_TOLERANCE, detect_contacts
from granmech.errors import GranmechError
from granmech.lattices import face_centred_cubic, hexagonal, simple_cubic
from granmech.packing import Packing


# ----------------------------------------------------------------------------- helpers
def random_packing(dim: int, n: int, seed: int, fraction: float = 0.9, cell=None) -> Packing:
    """Random (overlapping) particles: a pure geometry test bed with many neighbours."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.8, 1.2, n)
    vol = np.sum(np.pi * radii**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * radii**3)
    side = (vol / fraction) ** (1.0 / dim)
    cell = np.eye(dim) * side if cell is None else np.asarray(cell) * side
    frac = rng.uniform(0.0, 1.0, (n, dim))
    return Packing.create(frac @ cell.T, radii, cell)


def brute_force_keys(pk: Packing, tol: float = DEFAULT_CONTACT_TOLERANCE) -> set:
    """O(N^2) search over the 3^d nearest images: {(i, j, shift...)} with i < j."""
    x, r = pk.positions, pk.radii
    n, d = x.shape
    out = set()
    for m in product((-1, 0, 1), repeat=d):
        shift = np.asarray(m, dtype=float)
        l = x[None, :, :] + pk.cell @ shift - x[:, None, :]  # l[i, j] = x_j + cell m - x_i
        dist = np.linalg.norm(l, axis=2)
        touching = dist <= (r[:, None] + r[None, :]) * (1.0 + tol)
        for i, j in zip(*np.nonzero(np.triu(touching, k=1))):
            out.add((int(i), int(j)) + tuple(int(v) for v in m))
    return out


def key_set(cs) -> set:
    return {tuple(int(v) for v in row) for row in cs.keys()}


def shear_matrix(dim: int) -> np.ndarray:
    if dim == 2:
        return np.array([[1.0, 0.35], [0.0, 1.0]])
    return np.array([[1.0, 0.2, -0.15], [0.0, 1.0, 0.25], [0.0, 0.0, 1.0]])


def rotation(dim: int, seed: int = 3) -> np.ndarray:
    if dim == 2:
        a = 0.7137
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# ----------------------------------------------------------------------------- lattices
def test_hexagonal_lattice_has_three_contacts_per_disk():
    """Triangular packing: Z = 6, i.e. exactly 3N pairs, every disk with 6 contacts."""
    pk = hexagonal(1e-3, 4, 3)
    cs = detect_contacts(pk)
    assert pk.n_particles == 24
    assert cs.n_contacts == 3 * pk.n_particles
    np.testing.assert_array_equal(cs.contact_counts(), 6)
    assert np.abs(cs.overlap).max() < 1e-12 * 1e-3  # touching to round-off
    # the six directions are 60 degrees apart: n.n of distinct directions is +-1/2 or +-1
    ang = np.degrees(np.arctan2(cs.normal[:, 1], cs.normal[:, 0])) % 180.0
    np.testing.assert_allclose(np.sort(np.unique(np.round(ang, 8))), [0.0, 60.0, 120.0])


@pytest.mark.parametrize("n", [3, 4])
def test_simple_cubic_lattice_has_z6(n):
    pk = simple_cubic(0.5, n)
    cs = detect_contacts(pk)
    assert cs.n_contacts == 3 * n**3
    np.testing.assert_array_equal(cs.contact_counts(), 6)
    # branch vectors are +-2R along the axes
    np.testing.assert_allclose(np.sort(np.abs(cs.branch), axis=1), [[0.0, 0.0, 1.0]] * cs.n_contacts,
                               atol=1e-14)


def test_fcc_lattice_has_z12():
    pk = face_centred_cubic(0.3, 2)
    cs = detect_contacts(pk)
    assert pk.n_particles == 32
    assert cs.n_contacts == 6 * pk.n_particles
    np.testing.assert_array_equal(cs.contact_counts(), 12)
    np.testing.assert_allclose(cs.length, 0.6, rtol=1e-14)


def test_every_accepted_hexagonal_lattice_can_be_detected():
    """Whatever lattices.hexagonal accepts must be usable: with nx = 2 each disk touches
    the same neighbour through two images (cell 4R wide), which candidate_pairs refuses.
    Either hexagonal should require nx >= 3 (as simple_cubic requires n >= 3) or the
    detection should accept it."""
    try:
        pk = hexagonal(1.0, 2, 2)
    except GranmechError:
        return  # rejected up front: consistent
    cs = detect_contacts(pk)
    assert cs.n_contacts == 3 * pk.n_particles


# ----------------------------------------------------------------------------- periodic images
@pytest.mark.parametrize("dim,n", [(2, 60), (3, 70)])
def test_detection_matches_brute_force_orthogonal(dim, n):
    pk = random_packing(dim, n, seed=11)
    found = key_set(detect_contacts(pk))
    assert len(found) > n  # a dense test bed
    assert any(any(k[2:]) for k in found)  # with contacts through the periodic boundary
    assert found == brute_force_keys(pk)


@pytest.mark.parametrize("dim,n", [(2, 60), (3, 70)])
def test_detection_matches_brute_force_in_sheared_cell(dim, n):
    """Same fractional coordinates in a sheared cell: a different contact set, found
    exactly as by brute force over the 3^d images."""
    base = random_packing(dim, n, seed=5)
    cell = base.cell @ shear_matrix(dim)
    sheared = Packing.create(base.fractional_positions @ cell.T, base.radii, cell)
    found = key_set(detect_contacts(sheared))
    expected = brute_force_keys(sheared)
    assert sum(any(k[2:]) for k in found) > 5  # contacts through the sheared faces
    assert found == expected
    assert found != key_set(detect_contacts(base))  # the shear did change the contacts


@pytest.mark.parametrize("dim,n", [(2, 60), (3, 70)])
def test_rigid_rotation_keeps_pairs_and_rotates_branches(dim, n):
    pk = random_packing(dim, n, seed=8)
    q = rotation(dim)
    rot = pk.rotated(q)
    cs0, cs1 = detect_contacts(pk), detect_contacts(rot)
    assert key_set(cs1) == brute_force_keys(rot)
    pairs0 = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(cs0.i, cs0.j))}
    pairs1 = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(cs1.i, cs1.j))}
    assert set(pairs0) == set(pairs1)
    k0 = [pairs0[p] for p in sorted(pairs0)]
    k1 = [pairs1[p] for p in sorted(pairs0)]
    np.testing.assert_allclose(cs1.branch[k1], cs0.branch[k0] @ q.T, atol=1e-12)
    np.testing.assert_allclose(cs1.overlap[k1], cs0.overlap[k0], atol=1e-12)


@pytest.mark.parametrize("dim,n", [(2, 80), (3, 90)])
def test_orthogonal_fast_path_equals_general_ghost_path(dim, n):
    pk = random_packing(dim, n, seed=21)
    frac = pk.fractional_positions
    frac = frac - np.floor(frac)
    cutoff = 2.0 * pk.radii.max() * 1.01
    i1, j1, s1 = gc._periodic_pairs_orthogonal(frac, np.diag(pk.cell).copy(), cutoff)
    i2, j2, s2 = gc._periodic_pairs_general(frac, pk.cell, cutoff)
    a = {(int(i), int(j)) + tuple(int(v) for v in s) for i, j, s in zip(i1, j1, s1)}
    b = {(int(i), int(j)) + tuple(int(v) for v in s) for i, j, s in zip(i2, j2, s2)}
    assert len(a) == len(i1) and len(b) == len(i2)  # no duplicates
    assert len(a) > n
    assert a == b


# ----------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("dim", [2, 3])
def test_branch_vectors_overlaps_and_contact_vectors(dim):
    pk = random_packing(dim, 50, seed=2)
    cs = detect_contacts(pk)
    x, r = pk.positions, pk.radii
    l = x[cs.j] + cs.shift @ pk.cell.T - x[cs.i]
    np.testing.assert_allclose(cs.branch, l, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cs.length, r[cs.i] + r[cs.j] - cs.overlap, rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(cs.normal, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(cs.contact_vector_i - cs.contact_vector_j, cs.branch, atol=1e-13)
    np.testing.assert_allclose(cs.arm_i + cs.arm_j, cs.length, rtol=1e-14)
    # the contact point is the same point seen from i and from j (Eq. 1)
    np.testing.assert_allclose(x[cs.i] + cs.contact_vector_i,
                               x[cs.j] + cs.shift @ pk.cell.T + cs.contact_vector_j, atol=1e-13)
    assert np.all(cs.i < cs.j)
    keys = cs.keys()
    assert len({tuple(k) for k in keys}) == len(keys)


@pytest.mark.parametrize("tol", [DEFAULT_CONTACT_TOLERANCE, 1e-6, 1e-3])
@pytest.mark.parametrize("dim", [2, 3])
def test_contact_tolerance_semantics(dim, tol):
    """A gap of 0.5 tol (Ri + Rj) is a contact, a gap of 2 tol (Ri + Rj) is not."""
    r1, r2 = 1.0e-3, 0.7e-3
    cell = np.full(dim, 20e-3)
    for gap_factor, expected in ((0.5, 1), (2.0, 0)):
        gap = gap_factor * tol * (r1 + r2)
        pos = np.zeros((2, dim)) + 5e-3
        pos[1, 0] += r1 + r2 + gap
        for periodic in (True, False):
            pk = Packing.create(pos, [r1, r2], cell, periodic=periodic)
            cs = detect_contacts(pk, tolerance=tol)
            assert cs.n_contacts == expected, (gap_factor, periodic)
            if expected:
                np.testing.assert_allclose(cs.overlap, -gap, rtol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_unwrapped_positions_give_the_same_branch_vectors(dim):
    pk = random_packing(dim, 50, seed=4)
    m = np.random.default_rng(9).integers(-2, 3, size=(pk.n_particles, dim))
    unwrapped = Packing.create(pk.positions + m @ pk.cell.T, pk.radii, pk.cell, wrap=False)
    np.testing.assert_array_equal(unwrapped.positions, pk.positions + m @ pk.cell.T)  # not wrapped
    cs0, cs1 = detect_contacts(pk), detect_contacts(unwrapped)
    np.testing.assert_array_equal(cs0.i, cs1.i)
    np.testing.assert_array_equal(cs0.j, cs1.j)
    np.testing.assert_allclose(cs1.branch, cs0.branch, atol=1e-12 * pk.cell.max())
    np.testing.assert_allclose(cs1.overlap, cs0.overlap, atol=1e-12 * pk.cell.max())
    np.testing.assert_array_equal(cs1.shift, cs0.shift - m[cs0.j] + m[cs0.i])


# ----------------------------------------------------------------------------- errors
def test_cell_too_small_raises():
    # face height 3.9 m is not more than twice the cutoff 2 m
    pk = Packing.create([[0.0, 0.0], [1.5, 1.0]], 1.0, [3.9, 10.0])
    with pytest.raises(GranmechError, match="too small"):
        detect_contacts(pk)
    # a sheared cell whose face height (not edge length) is too small
    cell = np.array([[4.5, 4.4], [0.0, 3.9]])
    pk = Packing.create([[0.0, 0.0], [1.0, 2.0]], 1.0, cell)
    with pytest.raises(GranmechError, match="too small"):
        detect_contacts(pk)


def test_cell_too_small_is_its_own_error_with_the_numbers():
    """Callers tell it by type (not by its text) and reword it with its numbers: the
    command line names the file and, for a large --contact-tolerance, says to lower it."""
    from granmech.errors import CellTooSmallError

    pk = Packing.create([[0.0, 0.0], [1.5, 1.0]], 1.0, [3.9, 10.0])
    with pytest.raises(CellTooSmallError) as info:
        detect_contacts(pk)
    assert info.value.face_height == pytest.approx(3.9) and info.value.cutoff == pytest.approx(2.0)
    assert isinstance(info.value, GranmechError) and info.value.exit_code == 2
    # a cell that the default tolerance fits, and a tolerance of 1e-2 does not
    pk = Packing.create([[0.0, 0.0], [1.5, 1.0]], 1.0, [4.02, 10.0])
    detect_contacts(pk)
    with pytest.raises(CellTooSmallError) as info:
        detect_contacts(pk, 1e-2)
    assert info.value.cutoff == pytest.approx(2.02)


def test_negative_tolerance_raises():
    pk = hexagonal(1.0, 4, 4)
    with pytest.raises(GranmechError):
        detect_contacts(pk, tolerance=-1e-3)


def test_single_particle_touching_its_own_image_raises():
    pk = Packing.create([[0.5, 0.5]], 1.0, [1.5, 1.5])  # diameter 2 > cell 1.5
    with pytest.raises(GranmechError):
        detect_contacts(pk)


def test_packing_refuses_radii_of_the_wrong_shape_and_positions_that_cannot_wrap():
    from granmech.errors import GranmechError
    from granmech.packing import Packing

    with pytest.raises(GranmechError, match=r"radii must have shape \(3,\), got \(2,\)"):
        Packing.create(np.zeros((3, 2)), [1.0, 1.0], [10.0, 10.0])
    with pytest.raises(GranmechError, match="too far outside the periodic cell"):
        Packing.create([[1e308, 0.0], [1.0, 1.0]], 0.1, [1e-10, 1e-10])
    assert Packing.create(np.zeros((3, 2)), 0.5, [10.0, 10.0]).radii.tolist() == [0.5, 0.5, 0.5]
