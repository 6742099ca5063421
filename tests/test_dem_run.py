"""A DEM run read as a sequence of states (issue 27): the real LAMMPS run of
tests/data/lammps_run (200 Hertz-Mindlin spheres, a drained triaxial test, 10 frames;
in.triaxial made it), its particle and contact dumps against LAMMPS's own pressure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from granmech.errors import GranmechError
from granmech.io import read_packing
from granmech.io.dem_run import contact_frames, contact_stress, particle_frames

RUN = Path(__file__).resolve().parent / "data" / "lammps_run"
MU = 0.268  # in.triaxial's friction coefficient


def _pressure():
    """LAMMPS's pair pressure tensor per frame: step, pxx pyy pzz pxy pxz pyz (Pa)."""
    return np.loadtxt(RUN / "pressure.txt", comments="step")


def _voigt(s):
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[0, 1], s[0, 2], s[1, 2]])


def test_the_stress_of_the_dumped_contacts_is_lammps_pressure_tensor():
    """Eq. 13 over the dumped contacts (normal and tangential parts of the force) equals
    compute pressure NULL pair to 1e-9 at every frame; pair/local's fx fy fz alone (the
    normal part) would be 1 % or more off once the contacts carry shear."""
    pressure = _pressure()
    frames = list(contact_frames(RUN / "contacts.dump"))
    assert [f.timestep for f in frames] == pressure[:, 0].astype(int).tolist()
    for frame, row in zip(frames, pressure):
        scale = np.abs(row[1:4]).max()
        assert np.abs(_voigt(contact_stress(frame)) - row[1:]).max() <= 1e-9 * scale, frame.timestep
        naive = np.einsum("ca,cb->ab", frame.separation, frame.normal_force) / frame.volume
        if frame.index > 0:
            assert np.abs(_voigt(naive) - row[1:]).max() >= 1e-2 * scale, frame.timestep


def test_particles_are_matched_by_id_and_the_contacts_join_them_across_the_periodic_cell():
    """Every frame holds the same 200 atom ids; every contact's separation is x_1 - x_2
    of that frame's positions plus a whole lattice vector of its cell (the two files
    agree, frame by frame), and shorter than the sum of the two radii (touching)."""
    particles = list(particle_frames(RUN / "run.dump"))
    contacts = list(contact_frames(RUN / "contacts.dump"))
    assert len(particles) == len(contacts) == 10
    assert all(np.array_equal(p.ids, np.arange(1, 201)) for p in particles)
    for p, c in zip(particles, contacts):
        assert p.timestep == c.timestep
        assert np.isclose(p.packing.volume, c.volume, rtol=1e-14)
        k1, k2 = np.searchsorted(p.ids, c.id1), np.searchsorted(p.ids, c.id2)
        assert np.array_equal(p.ids[k1], c.id1) and np.array_equal(p.ids[k2], c.id2)
        x = p.packing.positions
        images = np.linalg.solve(p.packing.cell, (c.separation - (x[k1] - x[k2])).T).T
        assert np.abs(images - np.round(images)).max() < 1e-9
        radii = p.packing.radii
        assert np.all(np.linalg.norm(c.separation, axis=1) < radii[k1] + radii[k2])


def test_the_first_frame_is_the_packing_the_single_frame_reader_gives():
    first = next(particle_frames(RUN / "run.dump"))
    alone = read_packing(str(RUN / "run.dump"), frame=0).packing
    np.testing.assert_array_equal(first.packing.positions, alone.positions)
    np.testing.assert_array_equal(first.packing.cell, alone.cell)
    np.testing.assert_array_equal(first.packing.radii, alone.radii)


def test_the_tangential_forces_obey_coulomb_and_the_contacts_slide_as_the_test_goes_on():
    """|f_t| <= mu |f_n| on every dumped contact (the roles of the columns are right), none
    sliding at the isotropic start, a fifth of them at the Coulomb limit later."""
    sliding = []
    for frame in contact_frames(RUN / "contacts.dump"):
        fn = np.linalg.norm(frame.normal_force, axis=1)
        ft = np.linalg.norm(frame.tangential_force, axis=1)
        assert np.all(ft <= MU * fn * (1 + 1e-12))
        # the normal part is along the separation (a few unloading contacts in tension:
        # the tsuji damping of in.triaxial), the tangential part across it (to the
        # rotation of the contact plane within a step: LAMMPS projects the tangential
        # history on the plane of the half step)
        unit = frame.separation / np.linalg.norm(frame.separation, axis=1)[:, None]
        along = np.einsum("ca,ca->c", frame.normal_force, unit)
        assert np.abs(np.abs(along) - fn).max() <= 1e-12 * fn.max()
        assert np.mean(along < 0) < 0.05
        assert np.abs(np.einsum("ca,ca->c", frame.tangential_force, unit)).max() <= 1e-5 * max(ft.max(), 1e-300)
        sliding.append(float(np.mean(ft >= MU * fn * (1 - 1e-9))))
    assert sliding[0] == 0.0
    assert min(sliding[1:]) > 0.15


# ---------------------------------------------------------------- bad files
def _copy(tmp_path, name, edit):
    text = (RUN / name).read_text()
    path = tmp_path / name
    path.write_text(edit(text))
    return path


def _error(iterator) -> str:
    with pytest.raises(GranmechError) as info:
        for _ in iterator:
            pass
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_contact_dump_without_the_named_columns_is_refused_with_the_names_to_give(tmp_path):
    path = _copy(tmp_path, "contacts.dump", lambda t: t.replace(" ftx fty ftz ", " c_pl[5] c_pl[6] c_pl[7] "))
    message = _error(contact_frames(path))
    assert "no column 'ftx'" in message and "dump_modify colname" in message and ":9:" in message


def test_a_truncated_last_frame_is_reported_as_such(tmp_path):
    path = _copy(tmp_path, "contacts.dump", lambda t: t[:len(t) - 2000])
    message = _error(contact_frames(path))
    assert "truncated" in message and "frame 9 of 10" in message
    path = _copy(tmp_path, "run.dump", lambda t: t[:len(t) - 3000])
    message = _error(particle_frames(path))
    assert "truncated" in message and "frame 9 of 10" in message


def test_frames_out_of_order_and_atoms_that_change_are_refused(tmp_path):
    path = _copy(tmp_path, "run.dump", lambda t: t.replace("ITEM: TIMESTEP\n50000\n", "ITEM: TIMESTEP\n10\n"))
    assert "not in the order of the run" in _error(particle_frames(path))
    # atom 7 renumbered 777 in the third frame
    def renumber(text):
        head, sep, rest = text.partition("ITEM: TIMESTEP\n50000\n")
        lines = rest.split("\n")
        k = next(i for i, line in enumerate(lines) if line.startswith("7 "))
        lines[k] = "777" + lines[k][1:]
        return head + sep + "\n".join(lines)
    path = _copy(tmp_path, "run.dump", renumber)
    message = _error(particle_frames(path))
    assert "atom 7 of the frame before is missing" in message and "frame 2 of 10" in message


# ---------------------------------------------------------------- LIGGGHTS
def _liggghts_file(tmp_path, keywords):
    """The committed run's contacts written in the layout LIGGGHTS documents for
    ``compute cpgl all pair/gran/local <keywords>`` dumped as ``dump local ... c_cpgl[*]``
    (no LIGGGHTS wheel or package exists to make a real one): blocks in its fixed order
    pos, id, force (or force_normal, force_tangential), the positions wrapped into the
    box as LIGGGHTS keeps them, the id block's third value the periodicity flag."""
    out = []
    texts = (RUN / "contacts.dump").read_text().split("ITEM: TIMESTEP\n")[1:]
    for p, c, text in zip(particle_frames(RUN / "run.dump"), contact_frames(RUN / "contacts.dump"), texts):
        x = p.packing.positions
        k1, k2 = np.searchsorted(p.ids, c.id1), np.searchsorted(p.ids, c.id2)
        direct = x[k1] - x[k2]
        flag = (np.abs(direct - c.separation).max(axis=1) > 1e-12).astype(float)
        blocks = [x[k1], x[k2], np.c_[c.id1, c.id2, flag]]
        blocks += ([c.normal_force + c.tangential_force] if "force" in keywords
                   else [c.normal_force, c.tangential_force])
        table = np.hstack(blocks)
        # a pair within the cut-off that does not touch: positions, no force
        ghost = np.r_[x[0], x[1], [1, 2, 0], np.zeros(table.shape[1] - 9)]
        table = np.vstack([table, ghost])
        cols = " ".join(f"c_cpgl[{k + 1}]" for k in range(table.shape[1]))
        header = text.split("\n")[3:7]  # (this frame's ITEM: BOX BOUNDS and its three lines)
        out.append(f"ITEM: TIMESTEP\n{c.timestep}\nITEM: NUMBER OF ENTRIES\n{len(table)}\n" + "\n".join(header)
                   + f"\nITEM: ENTRIES {cols}\n"
                   + "\n".join(" ".join(repr(float(v)) for v in row) for row in table) + "\n")
    path = tmp_path / "liggghts.dump"
    path.write_text("".join(out))
    return path


@pytest.mark.parametrize("keywords", ["pos id force_normal force_tangential", "force pos id"])
def test_a_liggghts_contact_dump_in_its_documented_layout_gives_the_same_stress(tmp_path, keywords):
    path = _liggghts_file(tmp_path, keywords.split())
    pressure = _pressure()
    frames = list(contact_frames(path, liggghts=keywords.split()))
    reference = list(contact_frames(RUN / "contacts.dump"))
    for frame, ref, row in zip(frames, reference, pressure):
        assert len(frame.id1) == len(ref.id1)  # (the pair that does not touch left out)
        np.testing.assert_allclose(frame.separation, ref.separation, rtol=0, atol=1e-15)
        assert np.abs(_voigt(contact_stress(frame)) - row[1:]).max() <= 1e-9 * np.abs(row[1:4]).max()


def test_a_liggghts_layout_without_the_needed_keywords_is_refused(tmp_path):
    path = _liggghts_file(tmp_path, ["force"])
    assert "needs the keywords pos, id and force" in _error(contact_frames(path, liggghts=["pos", "force"]))
    assert "history" in _error(contact_frames(path, liggghts=["pos", "id", "force", "history"]))
    assert "make 15" in _error(contact_frames(path, liggghts=["pos", "id", "force", "torque"]))


def _frames_both_ways(monkeypatch, read):
    """``read()`` as it is (rows parsed in bulk, in chunks of whole lines), with chunks of
    997 bytes (lines cut everywhere), and line by line (the bulk reader refused)."""
    import granmech.io.dem_run as dem_run
    import granmech.io.lammps as lammps

    bulk = list(read())
    with monkeypatch.context() as m:
        m.setattr(lammps, "_CHUNK", 997)
        small = list(read())
    with monkeypatch.context() as m:
        m.setattr(lammps, "_bulk_rows", lambda *a, **k: None)
        m.setattr(dem_run, "_bulk_rows", lambda *a, **k: None)
        lines = list(read())
    return bulk, small, lines


def test_rows_parsed_in_bulk_are_the_rows_parsed_line_by_line(monkeypatch):
    """The bulk reader (numpy's loadtxt over chunks of lines: a 10^6-particle frame
    without a Python object per value) gives the line-by-line reader's frames bit for
    bit, whatever the chunks; and the frames start where a line-by-line scan finds them."""
    from granmech.io import lammps

    for bulk, small, lines in (_frames_both_ways(monkeypatch, lambda: particle_frames(RUN / "run.dump")),
                               _frames_both_ways(monkeypatch, lambda: contact_frames(RUN / "contacts.dump"))):
        assert len(bulk) == len(small) == len(lines) == 10
        for a, b, c in zip(bulk, small, lines):
            for field in ("ids", "id1", "id2", "normal_force", "tangential_force", "separation"):
                if hasattr(a, field):
                    assert np.array_equal(getattr(a, field), getattr(b, field))
                    assert np.array_equal(getattr(a, field), getattr(c, field))
            if hasattr(a, "packing"):
                for x in (b, c):
                    assert np.array_equal(a.packing.positions, x.packing.positions)
                    assert np.array_equal(a.packing.radii, x.packing.radii)
                    assert np.array_equal(a.packing.cell, x.packing.cell)
    raw = (RUN / "contacts.dump").read_bytes().split(b"\n")
    offsets = np.cumsum([0] + [len(line) + 1 for line in raw[:-1]])
    expected = [(int(offsets[k]), k + 1) for k, line in enumerate(raw) if line.startswith(b"ITEM: TIMESTEP")]
    with monkeypatch.context() as m:
        m.setattr(lammps, "_CHUNK", 997)
        assert lammps._frame_starts(RUN / "contacts.dump") == (expected, (RUN / "contacts.dump").stat().st_size)
    assert lammps._frame_starts(RUN / "contacts.dump")[0] == expected


@pytest.mark.parametrize("edit, expected", [
    (lambda rows: rows[:40] + [""] + rows[40:], "an entry of 0 values"),
    (lambda rows: rows[:40] + ["# a comment"] + rows[40:], "an entry of 3 values"),
    (lambda rows: rows[:40] + [rows[40] + " 1.0"] + rows[41:], "an entry of 15 values"),
    (lambda rows: rows[:40] + [" ".join(["41", "55.5", *rows[40].split()[2:]])] + rows[41:], "not a whole number"),
    (lambda rows: rows[:-1] + [rows[-1], "1 2 3"], "more lines than the"),
])
def test_a_contact_frame_with_a_line_out_of_place_is_refused_at_that_line(tmp_path, edit, expected):
    """A blank line, a comment, a line too long, an id that is not whole, or one line too
    many among a frame's entries: refused in one line (the bulk reader hands such a frame
    to the line-by-line one, which names the line)."""
    text = (RUN / "contacts.dump").read_text()
    frames = text.split("ITEM: TIMESTEP\n")
    head, rows = frames[2].split("ITEM: ENTRIES")[0], frames[2].split("\n")
    start = next(k for k, r in enumerate(rows) if r.startswith("ITEM: ENTRIES")) + 1
    rows = rows[:start] + edit(rows[start:-1]) + [""]
    frames[2] = "\n".join(rows)
    path = tmp_path / "contacts.dump"
    path.write_text("ITEM: TIMESTEP\n".join(frames))
    message = _error(contact_frames(path))
    assert expected in message and "frame 1 of 10" in message and "\n" not in message
    assert head  # (the frame's items were kept)


RUN_2D = RUN.parent / "lammps_run_2d"


def test_a_2d_runs_stress_is_per_unit_thickness_as_lammps_2d_pressure(tmp_path):
    """The 2D LAMMPS run (200 disks, dimension 2, a z box 1 cm thick: in.biaxial): read as
    disks, its dumped contacts' stress over the box's area is LAMMPS's 2D pressure (N/m)
    to 1e-9 at every frame; the same dumps with a z box 1 m thick give the same stresses
    (a stress over the 3D volume would be 100 times LAMMPS's here, 1 times there)."""
    pressure = np.loadtxt(RUN_2D / "pressure.txt", comments="step")
    for frame, pf, row in zip(contact_frames(RUN_2D / "contacts.dump"), particle_frames(RUN_2D / "run.dump"),
                              pressure):
        assert pf.packing.dim == 2 and frame.timestep == row[0]
        s = contact_stress(frame, 2)
        assert np.abs(_voigt(s) - row[1:]).max() <= 1e-9 * np.abs(row[1:4]).max()
        assert abs(frame.volume / frame.area - 0.01) < 1e-12
    for name in ("run.dump", "contacts.dump"):
        _copy_2d = (RUN_2D / name).read_text().replace("\n-5.0000000000000001e-03 5.0000000000000001e-03 ",
                                                       "\n-0.5 0.5 ")
        assert _copy_2d != (RUN_2D / name).read_text()
        (tmp_path / name).write_text(_copy_2d)
    for a, b in zip(contact_frames(RUN_2D / "contacts.dump"), contact_frames(tmp_path / "contacts.dump")):
        assert np.array_equal(contact_stress(a, 2), contact_stress(b, 2))
        assert abs(b.volume - b.area) <= 1e-15 * b.area
