"""Runs of a loading path from a TOML configuration, written increment by increment.

Configuration (``granmech run CONFIG.toml``)::

    [packing]
    file = "A.npz"            # a packing file, or:
    # preset = "A"            # generate a preset (Table 1) ...
    # seed = 0                # ... with this seed

    [law]
    name = "hertz-mindlin"    # or "bonded" (then kn, ks)
    shear_modulus = 2.1e9     # Pa
    poisson_ratio = 0.1
    friction_angle = 15.0     # degrees

    [rotational]              # optional rotational springs (Eqs. 5-6), off by default
    rolling = 0.0             # G_r, N m/rad (2D: per metre of thickness, N m/rad/m)
    torsional = 0.0           # G_n, N m/rad (3D only)

    [loading]
    confinement = 17250.0     # Pa, isotropic stress reached first
    control = "stress"        # axial control: "stress" (Pa) or "strain"
    increment = 1000.0        # Pa, or strain for control = "strain"
    max_stress_ratio = 5.0    # stop criteria (whichever first)
    max_axial_strain = 0.05
    max_increments = 2000
    continue_post_peak = false

    [solver]
    methods = ["simulation", "uniform-strain"]
    tolerance = 1e-6
    max_iterations = 30

    [output]
    folder = "runs/A"         # relative to the configuration file
    vtk = false

Output folder: ``config.toml`` (a copy), and per method ``<method>/history.csv`` (one
row per increment, appended and flushed as each increment finishes),
``<method>/increments/NNNNN.npz`` (the full state, written atomically, so that a crash
or Ctrl-C loses no finished increment), ``<method>/status.json`` at the end, and with
``vtk = true`` the ParaView series of :mod:`granmech.io.vtk`.  ``--resume`` continues
every method from its last increment file and gives the same result as an
uninterrupted run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from .contacts import ContactSet, contact_geometry, detect_contacts
from .errors import GranmechError, require
from .laws import RotationalSprings, make_law
from .laws.base import ContactState
from .loading import CompressionPath, DriverState, run_path
from .mechanics.assembly import particle_stress
from .mechanics.kinematics import macro_basis
from .mechanics.system import METHODS, Increment, IncrementSolver, SystemState
from .packing import Packing

_SECTIONS = {
    "packing": {"file", "preset", "seed"},
    "law": {"name", "kn", "ks", "shear_modulus", "poisson_ratio", "friction_angle"},
    "rotational": {"rolling", "torsional"},
    "loading": {f.name for f in fields(CompressionPath)},
    "solver": {"methods", "tolerance", "max_iterations"},
    "output": {"folder", "vtk"},
}


@dataclass(frozen=True)
class RunConfig:
    packing_file: str | None
    preset: str | None
    seed: int
    law_name: str
    law_parameters: dict
    path: CompressionPath
    methods: tuple
    tolerance: float
    max_iterations: int
    folder: str
    vtk: bool
    source: dict = field(default_factory=dict)
    rotational: RotationalSprings | None = None


def _bad(key: str, fix: str) -> GranmechError:
    return GranmechError(f"config: {key}: {fix}")


def load_config(path: str) -> RunConfig:
    """Read and validate a run configuration; every problem names its key and the fix."""
    if not os.path.exists(path):
        raise GranmechError(f"no such file: {path}")
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise GranmechError(f"config: {path} is not valid TOML ({exc})") from None
    base = os.path.dirname(os.path.abspath(path))
    return config_from_dict(raw, base)


def config_from_dict(raw: dict, base: str = ".") -> RunConfig:
    for section, value in raw.items():
        if section not in _SECTIONS:
            raise _bad(section, f"unknown section; use {', '.join(sorted(_SECTIONS))}")
        if not isinstance(value, dict):
            raise _bad(section, "must be a table ([section])")
        for key in value:
            if key not in _SECTIONS[section]:
                raise _bad(f"{section}.{key}", f"unknown key; use one of {', '.join(sorted(_SECTIONS[section]))}")
    pack = raw.get("packing", {})
    if ("file" in pack) == ("preset" in pack):
        raise _bad("packing", "give exactly one of packing.file or packing.preset")
    pfile = os.path.join(base, pack["file"]) if "file" in pack else None
    if pfile is not None and not os.path.exists(pfile):
        raise _bad("packing.file", f"no such file {pfile}")
    seed = pack.get("seed", 0)
    if not isinstance(seed, int):
        raise _bad("packing.seed", "must be an integer")
    law = dict(raw.get("law", {}))
    name = law.pop("name", None)
    if name not in ("bonded", "hertz-mindlin"):
        raise _bad("law.name", "must be \"bonded\" or \"hertz-mindlin\"")
    try:
        make_law(name, **law)
    except GranmechError as exc:
        raise _bad("law", str(exc)) from None
    rot_raw = raw.get("rotational", {})
    for key, value in rot_raw.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
            raise _bad(f"rotational.{key}", f"must be a non-negative number (N m/rad), got {value!r}")
    springs = RotationalSprings(float(rot_raw.get("torsional", 0.0)), float(rot_raw.get("rolling", 0.0)))
    loading = dict(raw.get("loading", {}))
    if "confinement" not in loading:
        raise _bad("loading.confinement", "missing: the isotropic stress (Pa) to reach first")
    if "increment" not in loading:
        raise _bad("loading.increment", "missing: the axial increment (Pa, or strain for control = \"strain\")")
    for key, value in loading.items():
        if key in ("control",):
            continue
        if key == "continue_post_peak":
            if not isinstance(value, bool):
                raise _bad(f"loading.{key}", "must be true or false")
            continue
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(float(value)) and not math.isinf(float(value)):
            raise _bad(f"loading.{key}", f"must be a number, got {value!r}")
    try:
        path = CompressionPath(**loading)
    except GranmechError as exc:
        raise _bad("loading", str(exc)) from None
    solver = raw.get("solver", {})
    methods = solver.get("methods", ["simulation", "uniform-strain"])
    if isinstance(methods, str):
        methods = [methods]
    if not methods or any(m not in METHODS for m in methods):
        raise _bad("solver.methods", f"must be a list drawn from {list(METHODS)}")
    tol = solver.get("tolerance", 1e-6)
    if not isinstance(tol, (int, float)) or not tol > 0:
        raise _bad("solver.tolerance", "must be a positive number")
    max_it = solver.get("max_iterations", 30)
    if not isinstance(max_it, int) or max_it < 1:
        raise _bad("solver.max_iterations", "must be a positive integer")
    out = raw.get("output", {})
    folder = out.get("folder")
    if not isinstance(folder, str) or not folder:
        raise _bad("output.folder", "missing: where to write the run")
    vtk = out.get("vtk", False)
    if not isinstance(vtk, bool):
        raise _bad("output.vtk", "must be true or false")
    return RunConfig(pfile, pack.get("preset"), seed, name, law, path, tuple(methods), float(tol), int(max_it),
                     os.path.join(base, folder), vtk, raw, springs)


# ---------------------------------------------------------------- state files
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
        np.savez(fh, **arrays)
    os.replace(tmp, path)


def load_state(path: str) -> tuple[SystemState, DriverState]:
    """Rebuild the system and driver state from an increment file (contact order kept)."""
    with np.load(path, allow_pickle=False) as z:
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


def _record_row(rec: Increment) -> dict:
    d = rec.stress.shape[0]
    _, labels, n_sym = macro_basis(d)
    row = {}
    for k, lab in enumerate(labels[:n_sym]):
        a, b = "xyz".index(lab[0]), "xyz".index(lab[1])
        row[f"stress_{lab}"] = float(rec.stress[a, b])
        row[f"strain_{lab}"] = float(rec.strain[a, b])
    row.update(volumetric_strain=rec.volumetric_strain, stress_ratio=rec.stress_ratio,
               sliding_fraction=rec.sliding_fraction, lost_fraction=rec.lost_fraction,
               iterations=rec.iterations, residual=rec.residual, converged=rec.converged, message=rec.message)
    return row


# ---------------------------------------------------------------- runs
def _initial(config: RunConfig, law, progress=None):
    if config.packing_file:
        from .io import read_packing

        pf = read_packing(config.packing_file)
        packing = pf.packing
    else:
        from .generation import generate_packing, make_radii
        from .presets import get_preset

        pre = get_preset(config.preset)
        radii = make_radii(pre.n_particles, pre.dim, pre.diameter, pre.size_ratio, pre.small_fraction)
        res = generate_packing(pre.n_particles, pre.dim, radii, law, config.path.confinement, seed=config.seed,
                               initial_fraction=pre.initial_fraction, progress=progress)
        packing = res.packing
    packing = Packing.create(packing.positions, packing.radii, packing.cell, packing.periodic, packing.origin,
                             wrap=True)
    contacts = detect_contacts(packing)
    require(contacts.n_contacts > 0, "the packing has no contacts")
    return packing, contacts, law.initial_state(contacts, packing.radii)


def run(config: RunConfig, resume: bool = False, progress=None, overwrite: bool = False) -> dict:
    """Run every method of ``config``; returns {method: status}."""
    from .mechanics.system import start_state

    law = make_law(config.law_name, **config.law_parameters)
    os.makedirs(config.folder, exist_ok=True)
    with open(os.path.join(config.folder, "config.json"), "w", encoding="utf-8") as fh:
        json.dump(config.source, fh, indent=1)
    initial = None
    statuses = {}
    for method in config.methods:
        mdir = os.path.join(config.folder, method)
        inc_dir = os.path.join(mdir, "increments")
        os.makedirs(inc_dir, exist_ok=True)
        files = sorted(f for f in os.listdir(inc_dir) if f.endswith(".npz"))
        hist = os.path.join(mdir, "history.csv")
        status_file = os.path.join(mdir, "status.json")
        if resume and files:
            ss, ds = load_state(os.path.join(inc_dir, files[-1]))
            _truncate_history(hist, ds.index)
            if os.path.exists(status_file):  # a finished path (status.json is written at its end)
                with open(status_file, encoding="utf-8") as fh:
                    done = json.load(fh)
                if done.get("phase") == "done" and done.get("increments") == ds.index:
                    ds = replace(ds, phase="done", status=done["status"])
        else:
            for f in files:
                os.remove(os.path.join(inc_dir, f))
            for path in (hist, status_file):
                if os.path.exists(path):
                    os.remove(path)
            if initial is None:
                initial = _initial(config, law, progress)
            ss, ds = start_state(*initial), None
            _save_state(os.path.join(inc_dir, "00000.npz"), ss, DriverState(),
                        Increment(ss.stress, ss.strain, 0.0, float("nan"), 0.0, 0.0, 0, 0.0, True, "start"))
        if ds is not None and ds.phase == "done":
            statuses[method] = ds.status
            continue
        solver = IncrementSolver(law, method, config.tolerance, config.max_iterations, rotational=config.rotational)
        writer = _Writer(mdir, hist, config.vtk)
        say = (lambda m, f=None, _meth=method: progress(f"[{_meth}] {m}", f)) if progress else None
        ss, ds, _ = run_path(solver, ss, config.path, ds, on_increment=writer, progress=say)
        writer.close()
        status = {"status": ds.status, "increments": ds.index, "phase": ds.phase}
        with open(status_file, "w", encoding="utf-8") as fh:
            json.dump(status, fh, indent=1)
        statuses[method] = ds.status
    return statuses


def _truncate_history(hist: str, index: int) -> None:
    if not os.path.exists(hist):
        return
    with open(hist, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= index]
    with open(hist, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows(keep)


class _Writer:
    """Writes each finished increment: state file, history row, optional VTK."""

    def __init__(self, mdir: str, hist: str, vtk: bool):
        self.mdir = mdir
        self.hist = hist
        self.vtk = vtk
        self.fh = None
        self.writer = None
        vdir = os.path.join(mdir, "vtk")
        self.series = sorted(int(f[10:15]) for f in os.listdir(vdir)
                             if f.startswith("particles_") and f.endswith(".vtp")) if os.path.isdir(vdir) else []

    def __call__(self, ss: SystemState, rec: Increment, ds: DriverState) -> None:
        _save_state(os.path.join(self.mdir, "increments", f"{ds.index:05d}.npz"), ss, ds, rec)
        row = {"increment": ds.index, "phase": ds.phase, **_record_row(rec)}
        if self.fh is None:
            new = not os.path.exists(self.hist) or os.path.getsize(self.hist) == 0
            self.fh = open(self.hist, "a", newline="", encoding="utf-8")
            self.writer = csv.DictWriter(self.fh, fieldnames=list(row))
            if new:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.fh.flush()
        if self.vtk:
            self._vtk(ss, rec, ds.index)

    def _vtk(self, ss, rec, index):
        from .io import vtk

        vdir = os.path.join(self.mdir, "vtk")
        os.makedirs(vdir, exist_ok=True)
        pk, cs, st = ss.packing, ss.contacts, ss.contact_state
        ps = particle_stress(cs, st.forces(cs.normal), pk.particle_volumes, pk.void_ratio)
        disp = rec.displacement if rec.displacement is not None else np.zeros_like(pk.positions)
        vtk.write_particles(os.path.join(vdir, f"particles_{index:05d}.vtp"), pk.positions, pk.radii, disp,
                            ss.rotation, ps)
        vtk.write_contacts(os.path.join(vdir, f"contacts_{index:05d}.vtp"), pk.positions, cs, st)
        self.series.append(index)
        for kind in ("particles", "contacts"):
            vtk.write_series(os.path.join(vdir, f"{kind}.pvd"),
                             [(f"{kind}_{k:05d}.vtp", k) for k in self.series])

    def close(self):
        if self.fh is not None:
            self.fh.close()
