"""VTK output for ParaView: one pair of ``.vtp`` files per increment and a ``.pvd`` series.

* ``particles_NNNNN.vtp`` -- points at the centroids with ``radius``, ``displacement``
  (increment), ``rotation`` (accumulated; z component in 2D) and ``stress`` (Eq. 20,
  9 components) as point data.  Use a Glyph filter (sphere, scale by radius).
* ``contacts_NNNNN.vtp`` -- one line per contact between the two centroids (the image of
  j for periodic contacts), with ``normal_force``, ``force`` (vector), ``sliding`` and
  ``lost`` as cell data.
* ``particles.pvd`` / ``contacts.pvd`` -- the time series (time = increment index).
"""

from __future__ import annotations

import os

import numpy as np


def _array(name, values, components=1, kind="Float64"):
    values = np.asarray(values, dtype=float if kind == "Float64" else np.int32).reshape(-1)
    text = " ".join(f"{v:.9g}" for v in values) if kind == "Float64" else " ".join(str(int(v)) for v in values)
    return (f'<DataArray type="{kind}" Name="{name}" NumberOfComponents="{components}" format="ascii">'
            f"{text}</DataArray>")


def _pad3(x):
    x = np.asarray(x, dtype=float)
    if x.shape[1] == 3:
        return x
    return np.concatenate([x, np.zeros((x.shape[0], 3 - x.shape[1]))], axis=1)


def write_particles(path, positions, radii, displacement, rotation, particle_stress):
    n = len(radii)
    rot = np.asarray(rotation)
    rot3 = np.concatenate([np.zeros((n, 2)), rot], axis=1) if rot.shape[1] == 1 else rot
    d = positions.shape[1]
    s = np.zeros((n, 3, 3))
    s[:, :d, :d] = particle_stress
    body = (f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}">'
            f"<Points>{_array('points', _pad3(positions), 3)}</Points>"
            f"<Verts>{_array('connectivity', np.arange(n), 1, 'Int32')}"
            f"{_array('offsets', np.arange(1, n + 1), 1, 'Int32')}</Verts>"
            f"<PointData Scalars=\"radius\">{_array('radius', radii)}"
            f"{_array('displacement', _pad3(displacement), 3)}{_array('rotation', rot3, 3)}"
            f"{_array('stress', s.reshape(n, 9), 9)}</PointData></Piece>")
    _write(path, body)


def write_contacts(path, positions, contacts, state):
    c = contacts.n_contacts
    start = positions[contacts.i]
    end = start + contacts.branch
    pts = np.empty((2 * c, positions.shape[1]))
    pts[0::2], pts[1::2] = start, end
    forces = state.forces(contacts.normal)
    body = (f'<Piece NumberOfPoints="{2 * c}" NumberOfLines="{c}">'
            f"<Points>{_array('points', _pad3(pts), 3)}</Points>"
            f"<Lines>{_array('connectivity', np.arange(2 * c), 1, 'Int32')}"
            f"{_array('offsets', 2 * np.arange(1, c + 1), 1, 'Int32')}</Lines>"
            f"<CellData Scalars=\"normal_force\">{_array('normal_force', state.normal_force)}"
            f"{_array('force', _pad3(forces), 3)}{_array('sliding', state.sliding, 1, 'Int32')}"
            f"{_array('lost', state.lost, 1, 'Int32')}</CellData></Piece>")
    _write(path, body)


def _write(path, piece):
    _atomic_write(path, '<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">'
                  f"<PolyData>{piece}</PolyData></VTKFile>\n")


def _atomic_write(path, text):
    """Write ``text`` to ``path`` through a temporary file, so a crash leaves no half file."""
    tmp = str(path) + ".tmp"
    with open(tmp, "w", encoding="ascii") as fh:
        fh.write(text)
    os.replace(tmp, path)


def write_series(path, files_and_times):
    """A ParaView ``.pvd`` collection of (file name relative to the .pvd, time)."""
    rows = "".join(f'<DataSet timestep="{t:g}" part="0" file="{f}"/>' for f, t in files_and_times)
    _atomic_write(path, '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">'
                  f"<Collection>{rows}</Collection></VTKFile>\n")
