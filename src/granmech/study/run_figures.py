"""Every figure of a run folder (:mod:`granmech.runs.runner`): :func:`plot_run` reads
the tables and stages of :func:`granmech.study.run_analysis.analyze_run` (computed first
when missing) and the stored increments, and draws the figures of
:mod:`granmech.study.figures` into ``<run>/figures/`` by default.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Mapping

import numpy as np

from ..analysis import force_carrying, stress_deviation
from ..errors import GranmechError, require
from .run_analysis import analyze_run, read_stress_strain, run_friction_coefficient
from .plotting import METHOD_ORDER, _stage_name
from .figures import (fig2_stress_strain, fig3a_contacts, fig3b_normals, fig4_displacements, fig5_zeta, fig6_rotations,
                      fig7_lambda, fig9_rho)


# ---------------------------------------------------------------- run folders
def _stage_groups(stages: Mapping[int, int]) -> list[tuple[str, int, tuple[int, ...]]]:
    """Distinct increments of the stages: (label, increment, stage numbers), in stage order."""
    by_increment: dict[int, list[int]] = {}
    for stage in sorted(stages):
        by_increment.setdefault(int(stages[stage]), []).append(stage)
    groups = []
    for index, numbers in sorted(by_increment.items(), key=lambda kv: kv[1][0]):
        groups.append((f"{_stage_name(numbers)} (increment {index})", index, tuple(numbers)))
    return groups


class _MethodRun:
    """The analysed tables, stages and stored increments of one method of a run."""

    def __init__(self, run_dir: str, method: str):
        self.method = method
        self.dir = os.path.join(run_dir, method)
        self.table = read_stress_strain(self.dir)
        with open(os.path.join(self.dir, "stages.json"), encoding="utf-8") as fh:
            stages = json.load(fh)
        self.stages = {int(k): int(v["increment"]) for k, v in stages.items()}
        # the increment whose fields (displacements, rotation increments) a stage shows:
        # stage 1's state is the isotropic one, its fields those leaving it
        self.fields = {int(k): int(v.get("field_increment", v["increment"])) for k, v in stages.items()}
        # the probe increment from a stage's state (run_analysis.probe_field), where it has one
        self.probes = {int(k): os.path.join(self.dir, v["probe"]) for k, v in stages.items() if v.get("probe")}
        self._states: dict = {}

    def path(self, index: int) -> str:
        """The increment file of ``index`` (recomputed from its checkpoint if the run did
        not keep it: :func:`granmech.runs.replay.materialize`)."""
        from ..runs.replay import materialize

        return materialize(self.dir, index)

    def state(self, index: int):
        from ..runs.folder import load_state

        if index not in self._states:
            self._states[index] = load_state(self.path(index))[0]
        return self._states[index]

    @property
    def dim(self) -> int:
        return self.state(self.stages[min(self.stages)]).packing.dim

    def increment_field(self, index: int) -> tuple[int, dict] | None:
        """(increment, its fields) of the increment ending at ``index``, or leaving it at
        the start state; None where the run stored none (or a zero field)."""
        for k in (index, index + 1) if index == 0 else (index,):
            if k > int(self.table["increment"][-1]):
                break
            with np.load(self.path(k), allow_pickle=False) as z:
                if "increment_displacement" in z.files and np.any(z["increment_displacement"]):
                    keep = self.carrying(k)  # rattlers left out
                    disp = z["increment_displacement"][keep]
                    rot = z["increment_rotation"][keep] if "increment_rotation" in z.files else None
                    # the increment's displacements, at the positions it started from
                    return k, {"positions": self.state(k).packing.positions[keep] - disp, "displacement": disp,
                               "rotation": rot}
        return None

    def probe_field(self, stage: int) -> dict | None:
        """The fields of a stage's probe increment (rattlers at the stage's state left
        out), or None where the stage has no probe (or its file is missing)."""
        path = self.probes.get(stage)
        if path is None or not os.path.exists(path):
            return None
        keep = self.carrying(self.stages[stage])
        with np.load(path, allow_pickle=False) as z:
            disp = z["increment_displacement"][keep]
            rot = z["increment_rotation"][keep] if "increment_rotation" in z.files else None
            positions = z["positions"][keep]
        return {"positions": positions - disp, "displacement": disp, "rotation": rot}

    def carrying(self, index: int) -> np.ndarray:
        """Particles with a force-carrying contact at ``index`` (the others, rattlers,
        are left out of the particle statistics)."""
        ss = self.state(index)
        return force_carrying(ss.contacts.i, ss.contacts.j, ss.contact_state.lost, ss.packing.n_particles)

    def contacts(self, index: int) -> dict:
        ss = self.state(index)
        return {"normal": ss.contacts.normal, "normal_force": ss.contact_state.normal_force,
                "tangential_force": ss.contact_state.tangential_force}

    def lambdas(self, index: int) -> np.ndarray:
        from ..mechanics.assembly import particle_stress

        ss = self.state(index)
        pk, cs, st = ss.packing, ss.contacts, ss.contact_state
        ps = particle_stress(cs, st.forces(cs.normal), pk.particle_volumes, pk.void_ratio)
        return stress_deviation(ps, ss.stress)[self.carrying(index)]


def _method_runs(run_dir: str) -> dict[str, _MethodRun]:
    require(os.path.isdir(run_dir), f"no such run folder: {run_dir}")
    found = [m for m in sorted(os.listdir(run_dir)) if os.path.isdir(os.path.join(run_dir, m, "increments"))]
    require(found, f"{run_dir}: no method folders with increments (is this a granmech run folder?)")
    methods = [m for m in METHOD_ORDER if m in found] + [m for m in found if m not in METHOD_ORDER]
    needed = ("stress_strain.csv", "stages.json")
    if any(not os.path.exists(os.path.join(run_dir, m, f)) for m in methods for f in needed):
        try:
            analyze_run(run_dir)
        except FileNotFoundError as exc:
            raise GranmechError(f"{run_dir}: cannot analyze the run: {exc.filename} is missing") from None
    runs = {m: _MethodRun(run_dir, m) for m in methods}
    for mr in runs.values():  # every increment the figures read, before drawing any
        for index in sorted(set(mr.stages.values()) | set(mr.fields.values())):
            mr.path(index)
    return runs


def _field_groups(mr: _MethodRun) -> list[tuple[str, dict]]:
    """(label, fields) of every stage's increment field, stages on the same increment merged."""
    fields, field_index, probed = {}, {}, {}
    for stage in sorted(mr.stages):
        probe = mr.probe_field(stage)
        if probe is not None:  # stages on one increment share its probe
            probed.setdefault(mr.stages[stage], (probe, []))[1].append(stage)
            continue
        hit = mr.increment_field(mr.fields[stage])
        if hit is None:
            warnings.warn(f"{mr.dir}: no increment field at stage {stage} (increment {mr.fields[stage]}); "
                          "left out of Figs. 4-6", stacklevel=3)
            continue
        field_index[stage], fields[hit[0]] = hit
    out = [(label, fields[index], numbers[0]) for label, index, numbers in _stage_groups(field_index)]
    out += [(f"{_stage_name(numbers)} (probe from increment {index})", probe, numbers[0])
            for index, (probe, numbers) in probed.items()]
    return [(label, field) for label, field, _ in sorted(out, key=lambda item: item[2])]


def plot_run(run_dir: str, out_dir: str | None = None) -> list[str]:
    """Draw every figure of a run folder; returns the files written.

    Reads ``<method>/stress_strain.csv`` and ``<method>/stages.json`` (running
    :func:`granmech.study.run_analysis.analyze_run` first when one is missing) and the
    stored increments of the stages.  Writes, each as .png, .svg and .csv:
    ``fig2_stress_strain``, ``fig3a_contacts``, ``fig3b_normals`` (stages 1 and 4),
    ``fig4_displacements``, ``fig5_zeta``, ``fig6_rotations``, ``fig7_lambda`` and
    ``fig9_rho`` (stages 1-4).  Figs. 3b-9 are of the simulation (or, in a run without
    one, the first method); Fig. 9 draws the uniform-strain run's rho at the same
    stage number over it.

    Parameters
    ----------
    run_dir : str
        A run folder (:mod:`granmech.runs.runner`).
    out_dir : str, optional
        Where to write; default ``<run_dir>/figures``.

    Returns
    -------
    list of str
        Paths of the files written.

    Raises
    ------
    GranmechError
        No such run folder, no method folders, or a stage's increment file missing;
        a run folder another process writes (:func:`granmech.runtime.locking.folder_lock`:
        the figures may compute and keep a stage's increment file).
    """
    if not os.path.isdir(run_dir):
        return _plot_run(run_dir, out_dir)  # (its one-line error)
    from ..runtime.locking import folder_lock

    with folder_lock(run_dir, "run"):
        return _plot_run(run_dir, out_dir)


def _plot_run(run_dir: str, out_dir: str | None) -> list[str]:
    """:func:`plot_run`, with the run folder locked."""
    runs = _method_runs(run_dir)
    out_dir = out_dir if out_dir is not None else os.path.join(run_dir, "figures")
    primary = next(iter(runs.values()))
    dim = primary.dim
    groups = _stage_groups(primary.stages)
    written = fig2_stress_strain({m: r.table for m, r in runs.items()}, out_dir, dim=dim,
                                 marks={", ".join(map(str, nums)): index for _, index, nums in groups})
    written += fig3a_contacts({m: r.table for m, r in runs.items()}, out_dir)
    ends = _stage_groups({s: primary.stages[s] for s in (min(primary.stages), max(primary.stages))})
    written += fig3b_normals({label: primary.contacts(index)["normal"][~primary.state(index).contact_state.lost]
                              for label, index, _ in ends}, out_dir, method=primary.method)
    fields = _field_groups(primary)
    if fields:
        written += fig4_displacements(dict(fields), out_dir, method=primary.method)
        written += fig5_zeta(dict(fields), out_dir, method=primary.method)
        rotations = {label: f["rotation"] for label, f in fields if f["rotation"] is not None}
        if rotations:
            written += fig6_rotations(rotations, out_dir, method=primary.method)
    written += fig7_lambda({label: primary.lambdas(index) for label, index, _ in groups}, out_dir,
                           method=primary.method)
    reference, ref_method = {}, None
    if primary.method == "simulation" and "uniform-strain" in runs:
        ref_method = runs["uniform-strain"]
        for label, _, numbers in groups:
            index = ref_method.stages.get(numbers[0])
            if index is not None:
                reference[label] = {**ref_method.contacts(index), "increment": index}
    written += fig9_rho({label: primary.contacts(index) for label, index, _ in groups}, out_dir,
                        friction_coefficient=run_friction_coefficient(run_dir), reference=reference,
                        method=primary.method)
    return written
