"""granmech's native packing format: a NumPy ``.npz`` archive.

Arrays (SI units):

=====================  ===========  ==============================================
key                    shape        meaning
=====================  ===========  ==============================================
``format``             ()           the string ``"granmech-packing"``
``version``            ()           format version (int, currently 1)
``positions``          (N, d)       centroids (m)
``radii``              (N,)         radii (m)
``cell``               (d, d)       lattice vectors as columns (m)
``origin``             (d,)         cell corner (m)
``periodic``           ()           bool
``contact_i``          (C,)         optional: contact list (int)
``contact_j``          (C,)
``contact_shift``      (C, d)       periodic image of j (int)
``normal_force``       (C,)         f_n (N; N/m in 2D), compression positive
``tangential_force``   (C, d)       f_t (N; N/m in 2D)
``sliding``, ``lost``  (C,)         bool flags
``metadata``           ()           JSON text: law, pressure, seed, preset, ...
=====================  ===========  ==============================================
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field

import numpy as np

from ..errors import GranmechError
from ..packing import Packing

FORMAT_NAME = "granmech-packing"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PackingFile:
    """What a packing file holds: the packing and, if stored, its contact state."""

    packing: Packing
    contact_keys: np.ndarray | None = None  # (C, 2 + d): i, j, shift
    state: object | None = None  # ContactState
    metadata: dict = field(default_factory=dict)


def write(path, packing: Packing, contacts=None, state=None, metadata=None) -> None:
    arrays = dict(format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION),
                  positions=packing.positions, radii=packing.radii, cell=packing.cell,
                  origin=packing.origin, periodic=np.array(packing.periodic),
                  metadata=np.array(json.dumps(metadata or {})))
    if contacts is not None and state is not None:
        arrays.update(contact_i=contacts.i, contact_j=contacts.j, contact_shift=contacts.shift,
                      normal_force=state.normal_force, tangential_force=state.tangential_force,
                      sliding=state.sliding, lost=state.lost)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


#: the first bytes of a zip archive (an .npz is one): a local file header, or an empty archive
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
_CONTACT_KEYS = ("contact_i", "contact_j", "contact_shift", "normal_force", "tangential_force",
                 "sliding", "lost")


class _Archive:
    """The arrays of an open .npz, each checked for what a packing needs."""

    def __init__(self, data, path):
        self.data, self.path = data, path

    def __contains__(self, key):
        return key in self.data.files

    def raw(self, key) -> np.ndarray:
        try:
            return self.data[key]
        except ValueError as exc:
            if "pickle" in str(exc):  # numpy's advice to allow pickles is not ours to give
                raise GranmechError(f"{self.path}: array {key!r} holds Python objects, not a granmech "
                                    "packing (granmech files hold numbers and text only)") from None
            raise

    def array(self, key, kind: str, shape: tuple, what: str) -> np.ndarray:
        """Array ``key`` of dtype kind ``kind`` ("f": real numbers, "i": integers, "b":
        booleans) and ``shape`` (None: any length), as float64/int64/bool."""
        value = self.raw(key)
        kinds = {"f": "iuf", "i": "iu", "b": "biu"}[kind]
        if value.dtype.kind not in kinds:
            raise GranmechError(f"{self.path}: {key} must hold {what}, not {value.dtype} values")
        if value.ndim != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape)):
            sizes = ", ".join("any" if s is None else str(s) for s in shape)
            expected = f"({sizes},)" if len(shape) == 1 else f"({sizes})"
            raise GranmechError(f"{self.path}: {key} has shape {value.shape}, expected {expected}")
        if kind == "f":
            value = value.astype(float)
            if not np.all(np.isfinite(value)):
                raise GranmechError(f"{self.path}: {key} contains NaN or infinite values")
        elif kind == "i":
            value = value.astype(np.int64)
        else:
            if value.dtype.kind != "b" and not np.all((value == 0) | (value == 1)):
                raise GranmechError(f"{self.path}: {key} must hold booleans (0 or 1)")
            value = value.astype(bool)
        return value

    def text(self, key) -> str:
        value = self.raw(key)
        if value.dtype.kind != "U" or value.ndim != 0:
            raise GranmechError(f"{self.path}: {key} must be a text entry, not a {value.dtype} array "
                                f"of shape {value.shape}")
        return str(value)


def _read_archive(arc: _Archive, path):
    from ..laws.base import ContactState

    if "format" not in arc or arc.raw("format").dtype.kind != "U" or arc.raw("format").ndim != 0 \
            or str(arc.raw("format")) != FORMAT_NAME:
        raise GranmechError(f"{path} is not a granmech packing file (no 'format' entry)")
    if "version" in arc:
        version = arc.raw("version")
        if version.dtype.kind not in "iu" or version.ndim != 0 or int(version) < 1:
            raise GranmechError(f"{path}: garbled format version {str(version)[:40]!r} (expected a whole "
                                f"number, {FORMAT_VERSION} for this granmech)")
        if int(version) > FORMAT_VERSION:
            raise GranmechError(f"{path}: format version {int(version)} is newer than this granmech reads "
                                f"({FORMAT_VERSION}); update granmech")
    missing = [k for k in ("positions", "radii", "cell") if k not in arc]
    if missing:
        raise GranmechError(f"{path}: missing array(s) {', '.join(missing)}")
    if arc.raw("positions").ndim != 2:
        raise GranmechError(f"{path}: positions has shape {arc.raw('positions').shape}, expected (N, 2) or "
                            "(N, 3)")
    positions = arc.array("positions", "f", (None, None), "particle centroids (m)")
    n, d = positions.shape
    if d not in (2, 3) or n < 1:
        raise GranmechError(f"{path}: positions has shape {positions.shape}, expected (N, 2) or (N, 3) "
                            "with N >= 1")
    radii = arc.array("radii", "f", (n,), "radii (m)")
    cell = arc.array("cell", "f", (d, d), "the lattice vectors (m)")
    origin = arc.array("origin", "f", (d,), "the cell corner (m)") if "origin" in arc else None
    periodic = bool(arc.array("periodic", "b", (), "a boolean")) if "periodic" in arc else True
    if np.any(radii <= 0):
        raise GranmechError(f"{path}: radii must be positive (smallest is {radii.min():g} m)")
    det = np.linalg.det(cell)
    # a cell whose volume is lost to rounding (or overflows) is as unusable as a singular one
    scale = np.prod(np.linalg.norm(cell, axis=0))
    if not (np.isfinite(det) and np.isfinite(scale) and abs(det) > 1e-12 * scale):
        raise GranmechError(f"{path}: the cell matrix is singular or degenerate (volume {abs(det):.3g} "
                            f"for lattice vectors of lengths {np.linalg.norm(cell, axis=0).tolist()} m)")
    try:
        packing = Packing.create(positions, radii, cell, periodic, origin)
    except GranmechError as exc:
        raise GranmechError(f"{path}: {exc}") from None
    if not np.all(np.isfinite(packing.positions)):
        raise GranmechError(f"{path}: positions cannot be wrapped into the cell (they are too far "
                            "from it for floating point)")
    meta = {}
    if "metadata" in arc:
        try:
            meta = json.loads(arc.text("metadata"))
        except json.JSONDecodeError as exc:
            raise GranmechError(f"{path}: the metadata entry is not valid JSON ({exc.msg})") from None
        if not isinstance(meta, dict):
            raise GranmechError(f"{path}: the metadata entry must be a JSON object, not {type(meta).__name__}")
        law = meta.get("law")
        if law is not None and not (isinstance(law, dict) and isinstance(law.get("name", ""), str)
                                    and isinstance(law.get("parameters", {}), dict)):
            raise GranmechError(f"{path}: the metadata's law entry must be {{\"name\": ..., \"parameters\": {{...}}}}")
    keys = state = None
    present = [k for k in _CONTACT_KEYS if k in arc]
    if present:
        absent = [k for k in _CONTACT_KEYS if k not in arc]
        if absent:
            raise GranmechError(f"{path}: incomplete contact state, missing {', '.join(absent)}; "
                                "the file is damaged: write it again")
        i = arc.array("contact_i", "i", (None,), "particle indices")
        c = i.shape[0]
        j = arc.array("contact_j", "i", (c,), "particle indices")
        shift = arc.array("contact_shift", "i", (c, d), "periodic image indices")
        fn = arc.array("normal_force", "f", (c,), "normal forces (N)")
        ft = arc.array("tangential_force", "f", (c, d), "tangential forces (N)")
        sliding = arc.array("sliding", "b", (c,), "booleans")
        lost = arc.array("lost", "b", (c,), "booleans")
        if c and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
            raise GranmechError(f"{path}: contact indices must be particle numbers 0 to {n - 1}")
        keys = np.concatenate([i[:, None], j[:, None], shift], axis=1)
        state = ContactState(fn, ft, sliding, lost)
    return PackingFile(packing, keys, state, meta)


def read(path) -> PackingFile:
    """Read a granmech .npz packing, checking every array's shape, type and values.

    Raises
    ------
    GranmechError
        For a file that is not a granmech .npz packing or is damaged; the message
        names the file and the problem.
    """
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    if magic not in _ZIP_MAGIC:
        raise GranmechError(f"{path} is not a granmech .npz packing (not a NumPy .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as data:
            return _read_archive(_Archive(data, path), path)
    except GranmechError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error,
            NotImplementedError, RuntimeError, OverflowError, MemoryError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise GranmechError(f"cannot read {path} as a granmech .npz packing (damaged or truncated?): "
                            f"{reason}") from None
