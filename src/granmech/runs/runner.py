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

import json
import math
import os

from .config import STOP_KEYS, RunConfig, canonical, config_from_dict, make_run_solver
from ..contacts import detect_contacts
from ..errors import GranmechError, RunError, require
from ..laws import check_torsion, make_law
from .loading import CompressionPath, DriverState, run_path
from ..runtime.locking import folder_lock
from ..mechanics.system import Increment
from ..packing import Packing
from ..runtime.threads import environment, one_blas_thread
from .folder import (write_json_atomic, check_fresh, holds_run, increment_path, packing_digest, read_json, remove_run,
                     save_state, increment_files, load_state, method_finished)
from .writer import Writer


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
        digest = read_json(run_info).get("packing_sha256")
        if digest != packing_digest(config):
            raise GranmechError(f"--resume: the packing is not the one the run in {os.path.normpath(config.folder)} "
                                "started from (its content differs); use --overwrite to start the run again")
    stored = read_json(stored_path)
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

    if holds_run(config.folder):
        if overwrite:
            remove_run(config.folder)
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
            check_fresh(mdir)
        elif files[0] != 0:
            raise GranmechError(f"{os.path.normpath(mdir)}: the start state 00000.npz was deleted: the run cannot "
                                "be resumed or analysed; use --overwrite to run it again")
    try:
        os.makedirs(config.folder, exist_ok=True)
        write_json_atomic(os.path.join(config.folder, "config.json"), canonical(config))
        write_json_atomic(os.path.join(config.folder, "run.json"), {"packing_sha256": packing_digest(config)})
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
            ss, ds = load_state(increment_path(mdir, files[-1]))
            segments = read_json(segments_file) if os.path.exists(segments_file) else [{"start": 0, "stop": stop}]
            last = segments[-1]
            if last["stop"] != json.loads(json.dumps(stop)) or last.get("environment") != env:
                segments.append({"start": ds.index, "stop": stop, "environment": env})
        else:
            if initial is None:
                initial = _initial(config, law, progress)
            ss, ds = start_state(*initial), None
            segments = [{"start": 0, "stop": stop, "environment": env}]
            os.makedirs(os.path.join(mdir, "increments"), exist_ok=True)
            save_state(increment_path(mdir, 0), ss, DriverState(),
                        Increment(ss.stress, ss.strain, 0.0, float("nan"), 0.0, 0.0, 0, 0.0, True, "start"))
        write_json_atomic(segments_file, segments)
        ended = method_finished(mdir)
        if ended is not None and ended.get("phase") == "done":  # the packing failed: final
            statuses[method] = ended["status"]
            continue
        if os.path.exists(status_file):
            os.remove(status_file)  # running again: unfinished until it ends
        solver = make_run_solver(canonical(config)["solver"], law, method, config.rotational, config.threads)
        say = (lambda m, f=None, _meth=method: progress(f"[{_meth}] {m}", f)) if progress else None
        writer = Writer(mdir, config.vtk, every, getattr(law, "friction_coefficient", None), say)
        try:
            ss, ds, _ = run_path(solver, ss, config.path, ds, on_increment=writer, progress=say)
        except RunError as exc:
            last = increment_files(mdir)[-1]
            write_json_atomic(status_file, {"status": f"error: {exc}", "increments": last, "phase": "error"})
            raise RunError(f"{method}: {exc} ({os.path.normpath(mdir)})") from None
        finally:
            writer.close()
        write_json_atomic(status_file, {"status": ds.status, "increments": ds.index, "phase": ds.phase})
        statuses[method] = ds.status
    return statuses
