"""A run folder's files (the layout is described in :mod:`granmech.runs.runner`): the
state of an increment (``increments/NNNNN.npz``, written atomically: the commit point),
its history row, the contact fractions against the start, which increments are kept
(:func:`is_checkpoint`), and whether a method has finished (:func:`method_finished`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict

import numpy as np

from ..analysis import contact_states
from .config import RunConfig
from ..contacts import ContactSet, contact_geometry
from ..errors import GranmechError
from ..runtime.interrupts import compiled
from ..laws.base import ContactState
from .loading import DriverState
from ..mechanics.kinematics import macro_basis
from ..engines.newton import PATH_METHODS as METHODS
from ..mechanics.system import Increment, SystemState
from ..packing import Packing


# ---------------------------------------------------------------- state files
def write_json_atomic(path: str, value) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=1)
    os.replace(tmp, path)


def read_json(path: str):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise GranmechError(f"cannot read {os.path.normpath(path)}: {(exc.strerror or str(exc)).lower()}") from None
    except ValueError:
        raise GranmechError(f"{os.path.normpath(path)} is damaged (not valid JSON): it was not written by "
                            "granmech, or changed since") from None


def save_state(path: str, ss: SystemState, ds: DriverState, rec: Increment) -> None:
    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    arrays = dict(positions=pk.positions, radii=pk.radii, cell=pk.cell, origin=pk.origin,
                  periodic=np.array(pk.periodic), contact_i=cs.i, contact_j=cs.j, contact_shift=cs.shift,
                  normal_force=st.normal_force, tangential_force=st.tangential_force, sliding=st.sliding,
                  lost=st.lost, stress=ss.stress, strain=ss.strain, initial_volume=np.array(ss.initial_volume),
                  rotation=ss.rotation, driver=np.array(json.dumps(asdict(ds))),
                  record=np.array(json.dumps(record_row(rec))))
    if st.moment is not None:
        arrays["moment"] = st.moment
    if ss.predictor is not None:
        for key, value in zip(("q", "e", "load"), ss.predictor):
            arrays["predictor_" + key] = value
    for key in ("displacement", "held"):
        value = getattr(rec, key)
        if value is not None:
            arrays["increment_" + key] = value
    if rec.rotation is not None:
        arrays["increment_rotation"] = rec.rotation
    tmp = path + ".tmp"
    # the commit point of an increment, whole or not at all: a Ctrl-C while it is written
    # (inside zipfile, it left a half-open archive whose cleanup raised ValueError over the
    # interrupt: exit 1 and a traceback) is raised once the file is in place
    with compiled():
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)


def load_state(path: str) -> tuple[SystemState, DriverState]:
    """Rebuild the system and driver state from an increment file (contact order kept)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return _state_from(z)
    except GranmechError:
        raise
    except OSError as exc:
        raise GranmechError(f"cannot read the increment file {os.path.normpath(path)}: "
                            f"{(exc.strerror or str(exc)).lower()}") from None
    except Exception:  # noqa: BLE001 -- whatever a damaged archive raises, one line
        raise GranmechError(f"{os.path.normpath(path)} is damaged (not a complete granmech increment file); "
                            "delete it and resume (it is computed again from the checkpoint before it), "
                            "or rerun with --overwrite") from None


def _state_from(z) -> tuple[SystemState, DriverState]:
    pk = Packing.create(z["positions"], z["radii"], z["cell"], bool(z["periodic"]), z["origin"], wrap=False)
    i, j, shift = z["contact_i"], z["contact_j"], z["contact_shift"]
    branch, normal, overlap, arm_i, arm_j = contact_geometry(pk.positions, pk.radii, pk.cell, i, j, shift)
    cs = ContactSet(i, j, shift, branch, normal, overlap, arm_i, arm_j, pk.n_particles)
    st = ContactState(z["normal_force"], z["tangential_force"], z["sliding"], z["lost"],
                      z["moment"] if "moment" in z.files else None)
    # (files of older versions hold the control increment in raw units instead of
    # the load: they resume without a predictor for one increment)
    predictor = (tuple(z["predictor_" + key] for key in ("q", "e", "load"))
                 if "predictor_load" in z.files else None)
    ss = SystemState(pk, cs, st, z["stress"], z["strain"], float(z["initial_volume"]), z["rotation"],
                     predictor)
    ds = DriverState(**json.loads(str(z["driver"])))
    return ss, ds


def stored_row(path: str) -> dict:
    """The history row an increment file records (as the writer wrote it)."""
    with np.load(path, allow_pickle=False) as z:
        ds = json.loads(str(z["driver"]))
        return {"increment": ds["index"], "phase": ds["phase"], **json.loads(str(z["record"]))}


def record_row(rec: Increment) -> dict:
    d = rec.stress.shape[0]
    _, labels, n_sym = macro_basis(d)
    row = {}
    for k, lab in enumerate(labels[:n_sym]):
        a, b = "xyz".index(lab[0]), "xyz".index(lab[1])
        row[f"stress_{lab}"] = float(rec.stress[a, b])
        row[f"strain_{lab}"] = float(rec.strain[a, b])
    row.update(volumetric_strain=rec.volumetric_strain, stress_ratio=rec.stress_ratio,
               sliding_fraction=rec.sliding_fraction, lost_fraction=rec.lost_fraction, new_fraction=rec.new_fraction,
               iterations=rec.iterations, residual=rec.residual, converged=rec.converged, message=rec.message)
    if not math.isnan(rec.unbalanced_ratio):  # a relaxation engine's record
        row.update(unbalanced_ratio=rec.unbalanced_ratio, inertial_number=rec.inertial_number,
                   polish_iterations=rec.polish_iterations)
    return row


def active_keys(contacts: ContactSet, state: ContactState) -> set:
    """The keys (i, j, shift) of the contacts that carry force."""
    keys = np.concatenate([contacts.i[:, None], contacts.j[:, None], contacts.shift], axis=1)
    return {tuple(k) for k in keys[~state.lost].tolist()}


def contact_fractions(start: set, ss: SystemState, friction_coefficient: float | None = None) -> dict:
    """The contact evolution of Fig. 3a at ``ss``, and its contact states, as history columns.

    ``sliding_of_start`` and ``lost_since_start`` are fractions of the total, the
    paper's "percentage of contacts": of the start's force-carrying contacts
    (``start``, their keys): the contacts that carry force and slide; the start's
    contacts that carry none -- counted by keys, since a lost contact that separates
    leaves the contact list.  With a friction coefficient (frictional laws) also the
    state's ``at_cone_fraction`` and ``mobilisation_0`` ... ``mobilisation_9``
    (:func:`granmech.analysis.contact_states`, of its contacts with a normal force).
    """
    st = ss.contact_state
    active = ~st.lost
    now = active_keys(ss.contacts, st)
    total = max(len(start), 1)
    out = {"sliding_of_start": float((st.sliding & active).sum()) / total,
           "lost_since_start": len(start - now) / total}
    if friction_coefficient is not None and np.isfinite(friction_coefficient) and friction_coefficient > 0:
        states = contact_states(st.normal_force, st.tangential_force, st.sliding, friction_coefficient)
        out["at_cone_fraction"] = states["at_cone"]
        out.update({f"mobilisation_{k}": v for k, v in enumerate(states["mobilisation"])})
    return out


# ---------------------------------------------------------------- run folders
def increment_path(mdir: str, index: int) -> str:
    return os.path.join(mdir, "increments", f"{index:05d}.npz")


def increment_files(mdir: str) -> list[int]:
    """Indices of the increment files a method folder holds, ascending."""
    inc_dir = os.path.join(mdir, "increments")
    if not os.path.isdir(inc_dir):
        return []
    return sorted(int(f[:-4]) for f in os.listdir(inc_dir) if f.endswith(".npz") and f[:-4].isdigit())


def is_checkpoint(index: int, every: int) -> bool:
    """Whether an increment file is kept by the spacing rule (the start, the first
    increment -- the field leaving the start -- and every ``every``-th)."""
    return index <= 1 or index % every == 0


def method_finished(mdir: str) -> dict | None:
    """The ``status.json`` of a method whose path has ended, or None if unfinished."""
    path = os.path.join(mdir, "status.json")
    if not os.path.exists(path):
        return None
    status = read_json(path)
    files = increment_files(mdir)
    return status if files and status.get("increments") == files[-1] else None


#: What a run writes into a method folder (everything else there is the user's)
_METHOD_FILES = ("history.csv", "status.json", "segments.json", "stress_strain.csv", "stages.json")


def _ours(folder: str, name: str) -> bool:
    """Whether ``folder/name`` is a file granmech writes (increments, VTK, figures)."""
    stem = name[:-4] if name.endswith(".tmp") else name
    kind = os.path.basename(folder)
    if kind == "increments":
        return stem.endswith(".npz") and stem[:-4].isdigit()
    if kind == "vtk":
        return stem.startswith(("particles", "contacts")) and stem.endswith((".vtp", ".pvd"))
    if kind == "figures":
        return stem.startswith("fig") and stem.endswith((".png", ".svg", ".csv"))
    return stem in _METHOD_FILES


def holds_run(folder: str) -> bool:
    if not os.path.isdir(folder):
        return False
    if os.path.exists(os.path.join(folder, "config.json")):
        return True
    return any(os.path.isdir(os.path.join(folder, m, "increments")) for m in METHODS)


def remove_run(folder: str) -> None:
    """Delete the files a run wrote into ``folder``, and nothing else (a folder is
    removed once it is empty)."""
    def clear(path: str) -> None:
        if not os.path.isdir(path):
            return
        for name in os.listdir(path):
            full = os.path.join(path, name)
            if os.path.isdir(full) and name in ("increments", "vtk"):
                clear(full)
            elif os.path.isfile(full) and _ours(path, name):
                os.remove(full)
        if not os.listdir(path):
            os.rmdir(path)

    for name in (*METHODS, "figures"):  # (figures: plot_run's default folder)
        clear(os.path.join(folder, name))
    for name in ("config.json", "run.json", "initial_moduli.json", "stages.json"):
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            os.remove(path)


def check_fresh(mdir: str) -> None:
    """Refuse to start a method in a folder that holds the files of a run that is gone
    (its increment files deleted) or files of its names that are not a run's; other
    files (the user's) stay beside the run."""
    if not os.path.isdir(mdir):
        return
    if os.path.exists(os.path.join(mdir, "history.csv")):
        raise GranmechError(f"{os.path.normpath(mdir)} has a history but no increment files (00000.npz and "
                            "the checkpoints were deleted): it cannot be resumed; use --overwrite to run it again")
    vdir = os.path.join(mdir, "vtk")
    found = [name for name in os.listdir(mdir) if os.path.isfile(os.path.join(mdir, name)) and _ours(mdir, name)]
    found += [f"vtk/{name}" for name in (os.listdir(vdir) if os.path.isdir(vdir) else []) if _ours(vdir, name)]
    if found:
        raise GranmechError(f"{os.path.normpath(mdir)} holds {', '.join(sorted(found)[:3])}"
                            f"{', ...' if len(found) > 3 else ''} of a run that is gone: use --overwrite, "
                            "or choose another output.folder")


def packing_digest(config: RunConfig) -> str | None:
    """SHA-256 of the packing file of a run (None for a generated preset)."""
    import hashlib

    if config.packing_file is None:
        return None
    with open(config.packing_file, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def csv_text(value) -> str:
    """A history cell as ``csv.DictWriter`` writes it (``str``: floats round-trip)."""
    return "" if value is None else str(value)
