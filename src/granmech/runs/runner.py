"""Runs of a loading path from a TOML configuration, written increment by increment.

Configuration (``granmech run CONFIG.toml``): see :mod:`granmech.runs.config` (every key
with its type, range, unit and default) and ``examples/``.

Output folder:

* ``config.json`` -- the fully resolved configuration of the run (every default
  written out), the reference a ``--resume`` is checked against;
* per method ``<method>/history.csv`` -- one row per increment, appended and flushed
  as each increment finishes;
* ``<method>/increments/NNNNN.npz`` -- the full state (compressed), written atomically
  and the commit point of an increment: the history row and the VTK frame of an
  increment are repaired from it on resume.  Kept: the start (00000), the first
  increment, every ``output.checkpoint_every``-th, the last, the first of every
  segment (where a resume changed the stop criteria or the environment), and the
  ones analyses materialised (a resume removes those past the last checkpoint, and a
  killed session's leftovers); any other increment is recomputed exactly from the
  checkpoint before it (:func:`materialize`, the same code as ``--resume``, checked
  against its history row).  The 100-sphere YADE triaxial test to 5 % wrote 246 MB
  when every increment was kept;
* ``<method>/segments.json`` -- the stop criteria in force from each increment on
  (a resume may change them, and only them), and the ``environment`` that computed
  the increments from there (:func:`granmech.runtime.threads.environment`: the BLAS thread
  count and the library versions; a session in another starts a segment): what a
  replay must match.  Folders of earlier versions have no ``environment``;
* ``<method>/status.json`` -- written when the method's path has ended (a stop
  criterion, failure, or an error); a method without it is unfinished;
* with ``vtk = true``, the ParaView series of :mod:`granmech.io.vtk`.

A run over an existing one is refused unless ``overwrite`` (``--overwrite``) replaces
it or ``resume`` (``--resume``) continues it; ``--resume`` gives, after any
interruption (Ctrl-C, a kill), the history and final state of an uninterrupted run,
bit for bit.  A resume also repairs a history cut short or edited by hand: every row
that is missing, not finite, or differs from its increment file is computed again
from the increment file before it and checked against the next one.  One process
writes a run folder at a time (:mod:`granmech.runtime.locking`): a second ``run``,
``--resume``, ``--overwrite`` or ``analyze`` of it is refused, naming the first.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import asdict, replace

import numpy as np

from ..analysis import contact_states
from .config import STOP_KEYS, RunConfig, canonical, config_from_dict, make_run_solver
from ..contacts import ContactSet, contact_geometry, detect_contacts
from ..errors import GranmechError, RunError, require
from ..laws import RotationalSprings, check_torsion, make_law
from ..laws.base import ContactState
from .loading import CompressionPath, DriverState, run_path
from ..runtime.locking import folder_lock
from ..mechanics.assembly import particle_stress
from ..mechanics.kinematics import macro_basis
from ..engines.newton import PATH_METHODS as METHODS  # (every method's folder)
from ..mechanics.system import Increment, SystemState
from ..packing import Packing
from ..runtime.threads import environment, environment_differences, one_blas_thread

__all__ = ["run", "load_state", "materialize", "method_finished", "increment_files", "contact_fractions"]


# ---------------------------------------------------------------- state files
def _atomic_json(path: str, value) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=1)
    os.replace(tmp, path)


def _read_json(path: str):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise GranmechError(f"cannot read {os.path.normpath(path)}: {(exc.strerror or str(exc)).lower()}") from None
    except ValueError:
        raise GranmechError(f"{os.path.normpath(path)} is damaged (not valid JSON): it was not written by "
                            "granmech, or changed since") from None


def _save_state(path: str, ss: SystemState, ds: DriverState, rec: Increment) -> None:
    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    arrays = dict(positions=pk.positions, radii=pk.radii, cell=pk.cell, origin=pk.origin,
                  periodic=np.array(pk.periodic), contact_i=cs.i, contact_j=cs.j, contact_shift=cs.shift,
                  normal_force=st.normal_force, tangential_force=st.tangential_force, sliding=st.sliding,
                  lost=st.lost, stress=ss.stress, strain=ss.strain, initial_volume=np.array(ss.initial_volume),
                  rotation=ss.rotation, driver=np.array(json.dumps(asdict(ds))),
                  record=np.array(json.dumps(_record_row(rec))))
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


def _stored_row(path: str) -> dict:
    """The history row an increment file records (as the writer wrote it)."""
    with np.load(path, allow_pickle=False) as z:
        ds = json.loads(str(z["driver"]))
        return {"increment": ds["index"], "phase": ds["phase"], **json.loads(str(z["record"]))}


def _record_row(rec: Increment) -> dict:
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


def _active_keys(contacts: ContactSet, state: ContactState) -> set:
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
    now = _active_keys(ss.contacts, st)
    total = max(len(start), 1)
    out = {"sliding_of_start": float((st.sliding & active).sum()) / total,
           "lost_since_start": len(start - now) / total}
    if friction_coefficient is not None and np.isfinite(friction_coefficient) and friction_coefficient > 0:
        states = contact_states(st.normal_force, st.tangential_force, st.sliding, friction_coefficient)
        out["at_cone_fraction"] = states["at_cone"]
        out.update({f"mobilisation_{k}": v for k, v in enumerate(states["mobilisation"])})
    return out


# ---------------------------------------------------------------- run folders
def _increment_path(mdir: str, index: int) -> str:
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
    status = _read_json(path)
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


def _holds_run(folder: str) -> bool:
    if not os.path.isdir(folder):
        return False
    if os.path.exists(os.path.join(folder, "config.json")):
        return True
    return any(os.path.isdir(os.path.join(folder, m, "increments")) for m in METHODS)


def _remove_run(folder: str) -> None:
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


def _check_fresh(mdir: str) -> None:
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


def _packing_digest(config: RunConfig) -> str | None:
    """SHA-256 of the packing file of a run (None for a generated preset)."""
    import hashlib

    if config.packing_file is None:
        return None
    with open(config.packing_file, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _changed_keys(stored: dict, new: dict) -> list[str]:
    a, b = _flatten(stored), _flatten(new)
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def _stop_criteria(path: CompressionPath) -> dict:
    return {key.split(".")[1]: getattr(path, key.split(".")[1]) for key in STOP_KEYS}


#: Keys a resume does not compare as written: the run folder is the one resumed, and
#: the packing file is compared by its content (``run.json``), so that a run folder
#: that moved, or a configuration that names the same files by other paths, resumes
_PATH_KEYS = ("output.folder", "packing.file")


def _check_resume(config: RunConfig) -> None:
    """Refuse a resume whose configuration differs from the run's beyond its stop criteria."""
    stored_path = os.path.join(config.folder, "config.json")
    if not os.path.exists(stored_path):
        return
    run_info = os.path.join(config.folder, "run.json")
    if os.path.exists(run_info):
        digest = _read_json(run_info).get("packing_sha256")
        if digest != _packing_digest(config):
            raise GranmechError(f"--resume: the packing is not the one the run in {os.path.normpath(config.folder)} "
                                "started from (its content differs); use --overwrite to start the run again")
    stored = _read_json(stored_path)
    if "file" in stored.get("packing", {}):  # (older versions wrote a seed for files too)
        stored["packing"].pop("seed", None)
    try:  # a run of an older version stored its configuration as written: resolve it
        stored = json.loads(json.dumps(canonical(config_from_dict(stored, os.path.dirname(config.folder)))))
    except (GranmechError, TypeError, AttributeError):
        pass
    new = json.loads(json.dumps(canonical(config)))
    changed = [k for k in _changed_keys(stored, new) if k not in STOP_KEYS + _PATH_KEYS]
    if changed:
        raise GranmechError(f"--resume: the configuration differs from the run in {config.folder} in "
                            f"{', '.join(changed)}; only {', '.join(STOP_KEYS)} may change on resume "
                            "(use --overwrite to start the run again)")


def _same_law(pf, config: RunConfig) -> bool:
    """Whether a packing file records the run's law (name and parameters)."""
    stored = pf.metadata.get("law")
    stored = dict(stored) if isinstance(stored, dict) else {}
    if stored.pop("name", None) != config.law_name:
        return False
    if isinstance(stored.get("parameters"), dict):  # (granmech pack's form; reproduce writes them flat)
        stored = stored["parameters"]
    given = {k: v for k, v in config.law_parameters.items() if k != "tangential"}
    try:
        return all(math.isclose(float(stored[k]), float(v), rel_tol=1e-12) for k, v in given.items())
    except (KeyError, TypeError, ValueError):
        return False


def _dimension(config: RunConfig) -> int:
    """The dimension of the run's packing: its preset's, or its file's."""
    if config.packing_file:
        from ..io import read_packing

        return read_packing(config.packing_file).packing.dim
    from ..generation.presets import get_preset

    return get_preset(config.preset).dim


def _initial(config: RunConfig, law, progress=None):
    if config.packing_file:
        from ..io import read_packing

        pf = read_packing(config.packing_file)
        packing = pf.packing
    else:
        from ..generation.compaction import generate_packing
        from ..generation.presets import get_preset

        pre = get_preset(config.preset)
        radii = pre.radii(config.seed)
        maker = pre.geometry_law() if pre.protocol == "frictional" else law
        res = generate_packing(pre.n_particles, pre.dim, radii, maker, config.path.confinement, seed=config.seed,
                               initial_fraction=pre.initial_fraction, progress=progress, protocol=pre.protocol)
        packing = res.packing
    packing = Packing.create(packing.positions, packing.radii, packing.cell, packing.periodic, packing.origin,
                             wrap=True)
    contacts = detect_contacts(packing)
    from ..generation.compaction import carry_state

    if not config.packing_file and maker == law:  # the generated state, tangential forces included
        return packing, contacts, carry_state(law, contacts, packing.radii, res)
    if config.packing_file and pf.state is not None and pf.contact_keys is not None and _same_law(pf, config):
        # a file's tangential forces (a packing compacted with friction) belong to its law
        return packing, contacts, carry_state(law, contacts, packing.radii, (pf.contact_keys, pf.state))
    where = config.packing_file or f"preset {config.preset}"
    require(contacts.n_contacts > 0, f"{where}: the packing has no contacts")
    return packing, contacts, law.initial_state(contacts, packing.radii)


@one_blas_thread()
def run(config: RunConfig, resume: bool = False, progress=None, overwrite: bool = False) -> dict:
    """Run every method of ``config``; returns {method: status}.

    Raises :class:`GranmechError` when ``config.folder`` holds a run and neither
    ``resume`` nor ``overwrite`` is set, or when a resume changes more than the stop
    criteria; :class:`~granmech.errors.RunError` when an increment cannot be trusted
    (after writing the increments before it and the method's ``status.json``).
    The run folder is locked while the run works (:func:`granmech.runtime.locking.folder_lock`):
    a second process on it is refused, naming the first.
    """
    require(not (resume and overwrite), "--resume continues a run and --overwrite replaces it: give one")
    law = make_law(config.law_name, **config.law_parameters)
    if config.rotational is not None and config.rotational.torsional > 0:  # before anything is written
        check_torsion(config.rotational.torsional, _dimension(config), "rotational.torsional")
    shown = os.path.normpath(config.folder)
    if os.path.exists(config.folder) and not os.path.isdir(config.folder):
        raise GranmechError(f"output.folder {shown} is a file, not a folder: choose another output.folder")
    created = not os.path.exists(config.folder)
    try:
        with folder_lock(config.folder, "run"):  # (one writer: a second process is refused)
            return _run_locked(config, law, resume, progress, overwrite)
    finally:
        if created and os.path.isdir(config.folder) and not os.listdir(config.folder):
            os.rmdir(config.folder)  # (refused before it wrote anything: no empty folder left)


def _run_locked(config: RunConfig, law, resume: bool, progress, overwrite: bool) -> dict:
    """:func:`run`, with the run folder locked."""
    from ..mechanics.system import start_state

    if _holds_run(config.folder):
        if overwrite:
            _remove_run(config.folder)
        elif resume:
            _check_resume(config)
        else:
            raise GranmechError(f"{os.path.normpath(config.folder)} holds a run already: add --resume to "
                                "continue it, or --overwrite to replace it")
    shown = os.path.normpath(config.folder)
    for method in config.methods:  # before anything is written
        mdir = os.path.join(config.folder, method)
        files = increment_files(mdir)
        if not files:
            _check_fresh(mdir)
        elif files[0] != 0:
            raise GranmechError(f"{os.path.normpath(mdir)}: the start state 00000.npz was deleted: the run cannot "
                                "be resumed or analysed; use --overwrite to run it again")
    try:
        os.makedirs(config.folder, exist_ok=True)
        _atomic_json(os.path.join(config.folder, "config.json"), canonical(config))
        _atomic_json(os.path.join(config.folder, "run.json"), {"packing_sha256": _packing_digest(config)})
    except OSError as exc:
        raise GranmechError(f"cannot write the run folder {shown}: {(exc.strerror or str(exc)).lower()}") from None
    every = config.checkpoint_every
    initial = None
    env = environment()
    statuses = {}
    for method in config.methods:
        mdir = os.path.join(config.folder, method)
        files = increment_files(mdir)
        segments_file = os.path.join(mdir, "segments.json")
        status_file = os.path.join(mdir, "status.json")
        stop = _stop_criteria(config.path)
        if files:
            # (history rows past the last file -- its later files deleted -- are dropped
            # by the writer and computed again, identically)
            ss, ds = load_state(_increment_path(mdir, files[-1]))
            segments = _read_json(segments_file) if os.path.exists(segments_file) else [{"start": 0, "stop": stop}]
            last = segments[-1]
            if last["stop"] != json.loads(json.dumps(stop)) or last.get("environment") != env:
                segments.append({"start": ds.index, "stop": stop, "environment": env})
        else:
            if initial is None:
                initial = _initial(config, law, progress)
            ss, ds = start_state(*initial), None
            segments = [{"start": 0, "stop": stop, "environment": env}]
            os.makedirs(os.path.join(mdir, "increments"), exist_ok=True)
            _save_state(_increment_path(mdir, 0), ss, DriverState(),
                        Increment(ss.stress, ss.strain, 0.0, float("nan"), 0.0, 0.0, 0, 0.0, True, "start"))
        _atomic_json(segments_file, segments)
        ended = method_finished(mdir)
        if ended is not None and ended.get("phase") == "done":  # the packing failed: final
            statuses[method] = ended["status"]
            continue
        if os.path.exists(status_file):
            os.remove(status_file)  # running again: unfinished until it ends
        solver = make_run_solver(canonical(config)["solver"], law, method, config.rotational, config.threads)
        say = (lambda m, f=None, _meth=method: progress(f"[{_meth}] {m}", f)) if progress else None
        writer = _Writer(mdir, config.vtk, every, getattr(law, "friction_coefficient", None), say)
        try:
            ss, ds, _ = run_path(solver, ss, config.path, ds, on_increment=writer, progress=say)
        except RunError as exc:
            last = increment_files(mdir)[-1]
            _atomic_json(status_file, {"status": f"error: {exc}", "increments": last, "phase": "error"})
            raise RunError(f"{method}: {exc} ({os.path.normpath(mdir)})") from None
        finally:
            writer.close()
        _atomic_json(status_file, {"status": ds.status, "increments": ds.index, "phase": ds.phase})
        statuses[method] = ds.status
    return statuses


class _Writer:
    """Writes each finished increment: VTK frame, state file (the commit), history row.

    On creation it repairs the method folder after an interruption at any moment:
    history rows past the last increment file are dropped (a torn last line too), a
    row the last file holds but the history lacks is appended, VTK frames past it are
    removed, its missing frame is written, and the ``.pvd`` series rebuilt.
    """

    def __init__(self, mdir: str, vtk: bool, every: int, friction_coefficient: float | None = None,
                 progress=None):
        self.mdir = mdir
        self.mu = friction_coefficient
        self.hist = os.path.join(mdir, "history.csv")
        self.vtk = vtk
        self.every = every
        self.fh = None
        self.writer = None
        self.previous = None  # the file this session wrote last (deleted if no checkpoint)
        files = increment_files(mdir)
        self.start = _active_keys(*_contacts_of(_increment_path(mdir, 0)))
        last = files[-1]
        if last > 0:
            self._repair_history(files, progress)
            self._remove_strays(files)
        if vtk:
            self._repair_vtk(last)

    def row(self, ss: SystemState, rec: Increment, ds: DriverState) -> dict:
        """The history row of an increment."""
        return {"increment": ds.index, "phase": ds.phase, **_record_row(rec),
                **contact_fractions(self.start, ss, self.mu)}

    # ------------------------------------------------------------ repair
    def _repair_history(self, files: list[int], progress=None) -> None:
        """Make the history hold exactly one row for every increment 1 .. the last file.

        Kept: the rows that parse, are finite, and -- where the increment has a file --
        equal the row the file records.  Dropped: rows past the last file (their
        increments are computed again), a torn last line, duplicates.  Every increment
        without a kept row (a history cut short, a row edited by hand) is computed again
        from the increment file before it (:func:`_replay`, the resume's own code), and
        each replay is checked against the row of the file it reaches, bit for bit;
        a replay that differs stops the resume (:class:`~granmech.errors.RunError`)."""
        last = files[-1]
        ss, _ = load_state(_increment_path(self.mdir, last))
        header = list({**_stored_row(_increment_path(self.mdir, last)), **contact_fractions(self.start, ss, self.mu)})
        rows = []
        if os.path.exists(self.hist):
            with open(self.hist, newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        if rows and rows[0] and rows[0][0] == "increment":
            self._check_header(rows[0], header)
        numeric = [k for k, name in enumerate(header) if name not in ("phase", "message", "converged")]
        kept = {}
        for r in rows[1:]:
            if len(r) != len(header) or not r[0].isdigit() or not 1 <= int(r[0]) <= last:
                continue
            try:
                if not all(math.isfinite(float(r[k])) for k in numeric):
                    continue
            except ValueError:
                continue
            kept.setdefault(int(r[0]), r)
        for index in files[1:]:  # (an increment with a file: its row is the file's record)
            path = _increment_path(self.mdir, index)
            stored = _stored_row(path)
            recorded = dict(zip(header, kept[index])) if index in kept else None
            if recorded is None or any(_csv_text(stored[k]) != recorded[k] for k in stored):
                ss_k, _ = load_state(path)
                row = {**stored, **contact_fractions(self.start, ss_k, self.mu)}
                kept[index] = [_csv_text(row[k]) for k in header]
        missing = [k for k in range(1, last + 1) if k not in kept]
        if missing:
            self._rebuild_rows(files, missing, header, kept, progress)
        tmp = self.hist + ".tmp"
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerows([header] + [kept[k] for k in range(1, last + 1)])
        os.replace(tmp, self.hist)

    def _rebuild_rows(self, files: list[int], missing: list[int], header: list, kept: dict, progress) -> None:
        """The rows of ``missing`` increments, computed again from the files before them."""
        if progress is not None:
            progress(f"the history lacks {len(missing)} rows ({_ranges(missing)}): computing them again from the "
                     "increment files")
        wanted = set(missing)
        for start, end in zip(files, files[1:]):
            if not wanted & set(range(start + 1, end + 1)):
                continue
            found = {}

            def keep(ss_k, rec, ds_k):
                if ds_k.index in wanted:
                    row = self.row(ss_k, rec, ds_k)
                    kept[ds_k.index] = [_csv_text(row[k]) for k in header]
                if ds_k.index == end:
                    found["end"] = (rec, ds_k)

            _, segment = _replay(self.mdir, start, end, keep)
            if "end" not in found:
                raise RunError(f"{os.path.normpath(self.mdir)}: recomputing increments {start + 1}-{end} to repair "
                               "the history did not reach the next increment file")
            rec, ds_k = found["end"]
            _check_replayed(self.mdir, end, start, segment, ds_k, rec, _stored_row(_increment_path(self.mdir, end)))

    def _remove_strays(self, files: list[int]) -> None:
        """Remove the increment files a killed session left that the run does not keep:
        those after the last checkpoint before the last file, other than the last
        itself and the start of a segment (a session's stop criteria start there)."""
        last = files[-1]
        path = os.path.join(self.mdir, "segments.json")
        starts = {s["start"] for s in _read_json(path)} if os.path.exists(path) else set()
        floor = max((k for k in files if k < last and (k <= 1 or is_checkpoint(k, self.every))), default=0)
        for k in files:
            if floor < k < last and k > 1 and not is_checkpoint(k, self.every) and k not in starts:
                os.remove(_increment_path(self.mdir, k))
        if last > 1 and not is_checkpoint(last, self.every) and last not in starts:
            self.previous = (last, _increment_path(self.mdir, last))  # (deleted once the next one is written)

    def _check_header(self, found: list, header: list) -> None:
        """A history of other columns (another version's, or edited) is neither appended
        to nor rewritten."""
        if found != header:
            raise RunError(f"{os.path.normpath(self.hist)} has other columns than this version writes "
                           "(written by another version, or edited): run again with --overwrite")

    def _repair_vtk(self, last: int) -> None:
        vdir = os.path.join(self.mdir, "vtk")
        os.makedirs(vdir, exist_ok=True)
        for name in os.listdir(vdir):
            stem = name.rsplit(".", 1)[0]
            if name.endswith(".tmp") or (stem[-5:].isdigit() and int(stem[-5:]) > last):
                os.remove(os.path.join(vdir, name))
        if last > 0 and not all(os.path.exists(os.path.join(vdir, f"{k}_{last:05d}.vtp"))
                                for k in ("particles", "contacts")):
            ss, _ = load_state(_increment_path(self.mdir, last))
            with np.load(_increment_path(self.mdir, last), allow_pickle=False) as z:
                disp = z["increment_displacement"] if "increment_displacement" in z.files else None
            self._frame(ss, disp, last)
        self._series()

    # ------------------------------------------------------------ writing
    def __call__(self, ss: SystemState, rec: Increment, ds: DriverState) -> None:
        if self.vtk:
            self._frame(ss, rec.displacement, ds.index)
        path = _increment_path(self.mdir, ds.index)
        _save_state(path, ss, ds, rec)
        if self.previous is not None and not is_checkpoint(self.previous[0], self.every):
            os.remove(self.previous[1])
        self.previous = (ds.index, path)
        row = self.row(ss, rec, ds)
        if self.fh is None:
            new = not os.path.exists(self.hist) or os.path.getsize(self.hist) == 0
            if not new:
                with open(self.hist, newline="", encoding="utf-8") as fh:
                    self._check_header(next(csv.reader(fh), []), list(row))
            self.fh = open(self.hist, "a", newline="", encoding="utf-8")
            self.writer = csv.writer(self.fh)
            if new:
                self.writer.writerow(list(row))
        self.writer.writerow([_csv_text(v) for v in row.values()])
        self.fh.flush()
        if self.vtk:
            self._series()

    def _frame(self, ss: SystemState, displacement, index: int) -> None:
        from ..io import vtk

        vdir = os.path.join(self.mdir, "vtk")
        os.makedirs(vdir, exist_ok=True)
        pk, cs, st = ss.packing, ss.contacts, ss.contact_state
        ps = particle_stress(cs, st.forces(cs.normal), pk.particle_volumes, pk.void_ratio)
        disp = displacement if displacement is not None else np.zeros_like(pk.positions)
        vtk.write_particles(os.path.join(vdir, f"particles_{index:05d}.vtp"), pk.positions, pk.radii, disp,
                            ss.rotation, ps)
        vtk.write_contacts(os.path.join(vdir, f"contacts_{index:05d}.vtp"), pk.positions, cs, st)

    def _series(self) -> None:
        from ..io import vtk

        vdir = os.path.join(self.mdir, "vtk")
        for kind in ("particles", "contacts"):
            frames = sorted(int(f[len(kind) + 1:-4]) for f in os.listdir(vdir)
                            if f.startswith(kind + "_") and f.endswith(".vtp"))
            vtk.write_series(os.path.join(vdir, f"{kind}.pvd"), [(f"{kind}_{k:05d}.vtp", k) for k in frames])

    def close(self):
        if self.fh is not None:
            self.fh.close()
            self.fh = None


def _ranges(indices: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    out, first = [], None
    for k, value in enumerate(indices):
        if first is None:
            first = value
        if k + 1 == len(indices) or indices[k + 1] != value + 1:
            out.append(f"{first}-{value}" if value > first else str(first))
            first = None
    return ", ".join(out)


def _csv_text(value) -> str:
    """A history cell as ``csv.DictWriter`` writes it (``str``: floats round-trip)."""
    return "" if value is None else str(value)


def _contacts_of(path: str) -> tuple[ContactSet, ContactState]:
    ss, _ = load_state(path)
    return ss.contacts, ss.contact_state


# ---------------------------------------------------------------- materialise
@one_blas_thread()
def materialize(mdir: str, index: int) -> str:
    """The increment file of ``index``, recomputed from the checkpoint before it if the
    run did not keep it; returns its path.

    The replay is the resume: the driver state and system state of the checkpoint,
    the run's ``config.json`` and the stop criteria in force (``segments.json``), run
    to ``index``.  The recomputed increment must equal its history row, bit for bit;
    otherwise :class:`~granmech.errors.RunError`, which names what differs between the
    environment the segment records and this one (BLAS threads, versions), if
    anything does.  The file is then kept.
    """
    path = _increment_path(mdir, index)
    if os.path.exists(path):
        return path
    files = [k for k in increment_files(mdir) if k < index]
    require(bool(files), f"{mdir}: no increment file before {index} to recompute it from")
    rows = {int(r["increment"]): r for r in _history_rows(mdir)}
    require(index in rows, f"{mdir}: the run has no increment {index}")
    found = {}

    def keep(ss_k, rec, ds_k):
        if ds_k.index == index:
            found["state"] = (ss_k, rec, ds_k)

    start, segment = _replay(mdir, files[-1], index, keep)
    if "state" not in found:
        raise RunError(f"{mdir}: recomputing increment {index} from {start} did not reach it")
    ss_k, rec, ds_k = found["state"]
    _check_replayed(mdir, index, start, segment, ds_k, rec, rows[index])
    _save_state(path, ss_k, ds_k, rec)
    return path


def _replay(mdir: str, start: int, index: int, on_increment) -> tuple[int, dict]:
    """Run a method again from its increment file ``start`` to increment ``index``,
    calling ``on_increment(ss, rec, ds)`` for each, as the run did: its
    ``config.json``, and the stop criteria of the segment ``start`` lies in (a segment
    starts at an increment file, so ``start`` .. ``index`` between two files lies in
    one).  Returns ``(start, segment)``."""
    run_dir, method = os.path.split(os.path.normpath(mdir))
    solver, path_cfg = _solver_and_path(_read_json(os.path.join(run_dir, "config.json")), method)
    segments = _read_json(os.path.join(mdir, "segments.json"))
    segment = [s for s in segments if s["start"] <= start][-1]
    path_cfg = replace(path_cfg, **{**segment["stop"], "max_increments": index})
    ss, ds = load_state(_increment_path(mdir, start))
    run_path(solver, ss, path_cfg, ds, on_increment=on_increment)
    return start, segment


def _check_replayed(mdir: str, index: int, start: int, segment: dict, ds_k: DriverState, rec: Increment,
                    stored: dict) -> None:
    """Refuse a replayed increment that differs from what the run recorded of it
    (``stored``: its history row, or the row its increment file keeps), naming what
    differs between the environment the segment records and this one, if anything."""
    row = {"increment": str(ds_k.index), "phase": ds_k.phase,
           **{k: _csv_text(v) for k, v in _record_row(rec).items()}}
    differ = [k for k, v in row.items() if _csv_text(stored.get(k)) != v]
    if not differ:
        return
    head = (f"{mdir}: increment {index} recomputed from {start} differs from the run's record of it in "
            f"{', '.join(differ[:4])}{', ...' if len(differ) > 4 else ''}")
    if "environment" not in segment:
        raise RunError(f"{head}; the run folder was changed or comes from another version (it records "
                       "no environment to compare)")
    changed = environment_differences(segment["environment"], environment())
    if changed:
        raise RunError(f"{head}: the run computed it with {'; '.join(changed)}, and a replay is bit for bit "
                       "only in the run's environment")
    raise RunError(f"{head}, in the environment the run records (BLAS threads, versions): the run folder "
                   "was changed, or granmech's code was")


def _solver_and_path(stored: dict, method: str):
    """The solver and path of a method from a run's ``config.json`` (no packing needed)."""
    law_cfg = dict(stored.get("law", {}))
    law = make_law(law_cfg.pop("name"), **law_cfg)
    rot = stored.get("rotational", {})
    springs = RotationalSprings(float(rot.get("torsional", 0.0)), float(rot.get("rolling", 0.0)))
    # (a run folder written before solver.inertial_number existed ran at 1e-4)
    solver = make_run_solver({"inertial_number": 1e-4, **stored.get("solver", {})}, law, method, springs)
    return solver, CompressionPath(**{k: (float(v) if v in ("inf", "-inf") else v)
                                      for k, v in stored["loading"].items()})


def _history_rows(mdir: str) -> list[dict]:
    with open(os.path.join(mdir, "history.csv"), newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
