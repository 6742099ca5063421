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


def read(path) -> PackingFile:
    from ..laws.base import ContactState

    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data or str(data["format"]) != FORMAT_NAME:
                raise GranmechError(f"{path} is not a granmech packing file (no 'format' entry)")
            missing = [k for k in ("positions", "radii", "cell") if k not in data]
            if missing:
                raise GranmechError(f"{path}: missing array(s) {', '.join(missing)}")
            packing = Packing.create(data["positions"], data["radii"], data["cell"],
                                     bool(data["periodic"]) if "periodic" in data else True,
                                     data["origin"] if "origin" in data else None)
            meta = json.loads(str(data["metadata"])) if "metadata" in data else {}
            keys = state = None
            if "contact_i" in data:
                keys = np.concatenate([data["contact_i"][:, None], data["contact_j"][:, None],
                                       data["contact_shift"]], axis=1).astype(np.int64)
                state = ContactState(np.asarray(data["normal_force"], float),
                                     np.asarray(data["tangential_force"], float),
                                     np.asarray(data["sliding"], bool), np.asarray(data["lost"], bool))
    except GranmechError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise GranmechError(f"cannot read {path} as a granmech .npz packing: {exc}") from None
    return PackingFile(packing, keys, state, meta)
