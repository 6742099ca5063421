"""granmech's Python API: plain functions and small objects over NumPy arrays and pandas
DataFrames, for notebooks and scripts (the conventions of ASE and MDAnalysis).

    >>> import granmech
    >>> res = granmech.generate_packing("C", n=60, seed=1)          # doctest: +SKIP
    >>> m = granmech.moduli(res, "hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2,
    ...                     friction_angle=15.0, method="simulation")  # doctest: +SKIP
    >>> m.E, m.G                                                    # doctest: +SKIP

Every function is what a command of ``granmech`` does (the same checks, the same
one-line :class:`~granmech.errors.GranmechError` for a bad input): ``read_packing``
(``info``), ``generate_packing`` (``pack``), ``moduli`` (``moduli``), ``run`` and
``open_run`` (``run``, ``analyze``), ``reproduce`` and ``sweep``.  Units are SI
throughout; 2D quantities are per metre of thickness.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from .errors import GranmechError

__all__ = ["read_packing", "generate_packing", "moduli", "run", "open_run", "Run", "reproduce", "sweep"]


# ------------------------------------------------------------------ packings
def read_packing(path: str, frame: int | None = None):
    """A packing file: ``.npz`` (granmech's), YADE text, LAMMPS/LIGGGHTS dump or data file.

    Parameters
    ----------
    path : str
        The format is chosen from the extension (:data:`granmech.io.FORMATS`).
    frame : int, optional
        The frame of a dump with several (default: the last).

    Returns
    -------
    granmech.io.native.PackingFile
        ``.packing`` (:class:`~granmech.packing.Packing`), ``.state`` (the stored contact
        state, if any), ``.metadata``.
    """
    from .io import read_packing as _read

    return _read(os.fspath(path), frame)


def _packing_spec(preset, given: dict, law, name):
    """(preset or None, the sizes and pressure with the given values over the preset's,
    the law): the part of :func:`generate_packing` that reads its arguments."""
    from .generation.presets import get_preset

    pre = get_preset(str(preset).upper()) if preset is not None else None
    if pre is not None:
        spec = pre.spec()
        law = law if law is not None else pre.geometry_law()
    else:
        needed = ("n", "dim", "diameter", "pressure") + (("law",) if law is None else ())
        missing = [k for k in needed if (law if k == "law" else given[k]) is None]
        if missing:
            raise GranmechError(f"give {name('preset')} 'A', 'B' or 'C', or all of "
                                f"{', '.join(map(name, needed[:-1]))} and {name(needed[-1])} "
                                f"(missing: {', '.join(map(name, missing))})")
        spec = {"size_ratio": 1.0, "small_fraction": 0.0, "polydispersity": 0.0}
    spec.update({k: v for k, v in given.items() if v is not None})  # explicit values override the preset
    ratio, frac = float(spec["size_ratio"]), float(spec["small_fraction"])
    if given["size_ratio"] is not None and ratio != 1.0 and given["small_fraction"] is None and frac == 0.0:
        raise GranmechError(f"{name('size_ratio')} does nothing without {name('small_fraction')} (the number "
                            "fraction of small particles, in [0, 1])")
    if given["small_fraction"] is not None and frac != 0.0 and given["size_ratio"] is None and ratio == 1.0:
        raise GranmechError(f"{name('small_fraction')} does nothing without {name('size_ratio')} (the small/large "
                            "diameter ratio, in (0, 1)): every particle would have the same size")
    return pre, spec, law


def generate_packing(preset: str | None = None, *, n: int | None = None, seed: int = 0, dim: int | None = None,
                     diameter: float | None = None, size_ratio: float | None = None,
                     small_fraction: float | None = None, polydispersity: float | None = None,
                     pressure: float | None = None, law=None, protocol: str | None = None, check_cost: bool = True,
                     threads: int | None = None, progress=None, option=None):
    """A random periodic packing at an isotropic confining stress (``granmech pack``).

    Parameters
    ----------
    preset : {'A', 'B', 'C'}, optional
        One of the paper's packings (Table 1): its sizes, pressure and protocol; any
        other argument given overrides the preset's.  Without a preset give ``n``,
        ``dim``, ``diameter`` (m; of the large particles), ``pressure`` (Pa) and ``law``,
        and for two sizes ``size_ratio`` (small/large diameter, in (0, 1)) and
        ``small_fraction`` (number fraction of small particles): one-size disks pack
        into a crystal.  ``polydispersity``: a uniform spread of the diameters.
    seed : int
        Same seed, same packing (bit for bit).
    law : contact law, optional
        Its normal force-overlap relation compacts the packing (default: the preset's
        geometry law; required without a preset).
    protocol : {'frictionless', 'frictional'}, optional
        Default: the preset's, else frictionless; 'frictional' needs a law with friction.
    check_cost : bool
        Refuse a generation estimated past an hour or the memory (before any work).
    threads : int, optional
        Threads of the compiled loops (default every usable core; the same bits on any).
    option : callable, optional
        How a message names a parameter (default: its keyword; the CLI: its flag).

    Returns
    -------
    granmech.generation.confinement.ConfinementResult
        ``.packing``, ``.contacts``, ``.state``, ``.stress`` (Pa), ``.rattlers``;
        ``.info["spec"]`` the resolved sizes, pressure and protocol.

    Raises
    ------
    GranmechError
        One line, before any work: a missing or contradictory size, too few particles
        for a periodic cell, a pressure the law cannot hold, a frictional protocol
        without friction, a generation past the time or memory limit.
    """
    from .generation.compaction import generate_packing as _generate, make_radii
    from .generation.feasibility import check_confinement, check_generation_cost, minimum_particles

    name = option or (lambda key: key)
    given = {"dim": dim, "n": n, "diameter": diameter, "size_ratio": size_ratio, "small_fraction": small_fraction,
             "polydispersity": polydispersity, "pressure": pressure}
    pre, spec, law = _packing_spec(preset, given, law, name)
    dim, n, diameter, pressure = int(spec["dim"]), int(spec["n"]), float(spec["diameter"]), float(spec["pressure"])
    ratio, frac, spread = float(spec["size_ratio"]), float(spec["small_fraction"]), float(spec["polydispersity"])
    protocol = protocol or (pre.protocol if pre is not None else "frictionless")
    if check_cost:  # (before any work: the estimate from the measured cost per particle)
        check_generation_cost(n, dim, protocol)

    def radii_of(count: int):
        return make_radii(count, dim, diameter, ratio, frac, spread,
                          rng=None if spread == 0 else np.random.default_rng(seed))

    radii = radii_of(n)
    phi0 = pre.initial_fraction if pre is not None else None
    least = minimum_particles(dim, radii_of, phi0, protocol)  # (before any work, exactly for these sizes)
    if n < least:
        raise GranmechError(f"{name('n')} {n}: a periodic cell needs at least {least} of these particles (in the "
                            "cell of fewer a particle would meet its own periodic image)")
    # the pressure against the contact stiffness, before any work (the same check as the
    # generation's, with the mean diameter)
    check_confinement(law, pressure, 2.0 * float(np.mean(radii)), dim,
                      what=name("pressure") if given["pressure"] is not None or pre is None
                      else f"preset {pre.name}'s pressure")
    if protocol == "frictional" and not (0 < getattr(law, "friction_coefficient", np.inf) < np.inf):
        raise GranmechError(f"{name('protocol')} frictional compacts with friction: give a hertz-mindlin law "
                            "with a friction angle (and load the packing with any law in a run)")
    result = _generate(n, dim, radii, law, pressure, seed=seed, initial_fraction=phi0, progress=progress,
                       protocol=protocol, threads=threads)
    result.info["spec"] = dict(spec, preset=pre.name if pre is not None else None, protocol=protocol, seed=seed)
    return result


def _law(law, parameters: dict):
    """A law object from an object or a name and its parameters."""
    from .laws import make_law

    if isinstance(law, str):
        return make_law(law, **parameters)
    if parameters:
        raise GranmechError(f"law parameters ({', '.join(parameters)}) go with a law's name, not a law object")
    if not hasattr(law, "stiffness"):
        raise GranmechError(f"law must be a contact law or its name ('bonded', 'hertz-mindlin'), got {law!r}")
    return law


def moduli(packing, law, method: str = "uniform-strain", *, contacts=None, state=None, rotational=None,
           contact_tolerance: float | None = None, **law_parameters):
    """The initial moduli of a packing under one micromechanical hypothesis.

    Parameters
    ----------
    packing : Packing, PackingFile or ConfinementResult
        What :func:`read_packing` or :func:`generate_packing` returns, or a
        :class:`~granmech.packing.Packing`; a stored contact state of the same law is
        used, otherwise the law's initial state on the detected contacts.
    law : contact law or str
        A law object, or its name (``"bonded"``, ``"hertz-mindlin"``) with its parameters
        as keywords (``kn``, ``ks`` in N/m; ``shear_modulus`` Pa, ``poisson_ratio``,
        ``friction_angle`` degrees).
    method : str
        ``uniform-strain`` (the paper's model, Eq. 8), ``simulation`` (every particle in
        equilibrium, Eqs. 32-33), ``particle``, ``pair``, ``static`` (docs/hypotheses.md).
    contacts, state : optional
        The contact set and state to take the tangent at.
    rotational : RotationalSprings, optional
        Contact couples (Eqs. 5-6).

    Returns
    -------
    granmech.mechanics.moduli.ModuliResult
        ``.tensor`` C_ijkl (Pa, shape (d, d, d, d)), ``.voigt`` (Pa), ``.E``, ``.G``,
        ``.nu`` and ``.moduli`` (the engineering moduli by name).
    """
    from .hypotheses.registry import estimate_moduli, tangent_state

    the_law = _law(law, law_parameters)
    pk, cs, st = tangent_state(packing, contacts, state, the_law, contact_tolerance)
    return estimate_moduli(pk, cs, st, the_law, method, rotational=rotational)


# ------------------------------------------------------------------ runs
def run(config, *, base: str = ".", resume: bool = False, overwrite: bool = False, threads: int | None = None,
        engine: str | None = None, tangential: str | None = None, progress=None, option=None) -> Run:
    """Run a loading path from a configuration; returns the finished run (:class:`Run`).

    Parameters
    ----------
    config : str, dict or RunConfig
        A TOML file (``granmech run CONFIG.toml``), the same sections as a dict (paths
        relative to ``base``), or a :class:`~granmech.runs.config.RunConfig`.
    resume, overwrite : bool
        As ``granmech run --resume`` / ``--overwrite``.
    threads, engine, tangential : optional
        Override the configuration's ``solver.threads`` (the compiled loops' threads),
        ``solver.engine`` and the hertz-mindlin ``law.tangential``.
    option : callable, optional
        How a message names a parameter (default: its keyword; the CLI: its flag).
    """
    import dataclasses

    from .runs.config import RunConfig, config_from_dict, load_config
    from .runs.runner import run as _run

    if isinstance(config, (str, os.PathLike)):
        cfg = load_config(os.fspath(config))
    elif isinstance(config, dict):
        cfg = config_from_dict(config, os.fspath(base))
    elif isinstance(config, RunConfig):
        cfg = config
    else:
        raise GranmechError(f"config must be a TOML file, a dict of its sections or a RunConfig, "
                            f"got {type(config).__name__}")
    if engine is not None:
        cfg = dataclasses.replace(cfg, engine=engine)
    if threads is not None:
        cfg = dataclasses.replace(cfg, threads=threads)
    if tangential is not None:
        if cfg.law_name != "hertz-mindlin":
            name = option or (lambda key: key)
            raise GranmechError(f"{name('tangential')} is a parameter of the hertz-mindlin law; the "
                                f"configuration's law is {cfg.law_name}")
        cfg = dataclasses.replace(cfg, law_parameters={**cfg.law_parameters, "tangential": tangential})
    statuses = _run(cfg, resume=resume, progress=progress, overwrite=overwrite)
    return Run(os.fspath(cfg.folder), tuple(sorted(statuses)), _config_json(cfg.folder), dict(statuses))


@dataclass(frozen=True)
class Run:
    """A run folder (:func:`open_run`): its configuration, history, stages and states.

    Attributes
    ----------
    folder : str
    methods : tuple of str
        The methods the run followed the path with (``simulation``, ``uniform-strain``...),
        one sub-folder each.
    config : dict
        The fully resolved configuration (``config.json``).
    statuses : dict
        How each method's path ended (its ``status.json``), "unfinished" where it has
        not.
    """

    folder: str
    methods: tuple
    config: dict
    statuses: dict = field(default_factory=dict)

    @property
    def history(self):
        """Every increment of every method, one row each: a pandas DataFrame with the
        columns of ``history.csv`` (stresses Pa, strains, fractions) after ``method``."""
        import pandas as pd

        frames = []
        for method in self.methods:
            frame = pd.read_csv(os.path.join(self.folder, method, "history.csv"))
            frame.insert(0, "method", method)
            frames.append(frame)
        return pd.concat(frames, ignore_index=True)

    @property
    def stages(self):
        """The stages 1-4 of the paper's figures, as ``granmech analyze`` defines them:
        their stress ratios read once off the simulation's curve (the first method's
        where there is none; :func:`~granmech.study.run_analysis.stage_ratios`), then
        each method's first increment at them (stage 1: the isotropic state, the end of
        the confinement).  A DataFrame of ``method``, ``stage``, ``target_stress_ratio``,
        ``increment`` and the ``stress_ratio`` reached there."""
        import pandas as pd

        from .mechanics.system import stress_ratio
        from .runs.folder import method_finished
        from .study.run_analysis import _history, stage_increments, stage_ratios

        reference = "simulation" if "simulation" in self.methods else self.methods[0]
        ref_dir = os.path.join(self.folder, reference)
        ratios = stage_ratios(_history(ref_dir), method_finished(ref_dir) is not None)
        rows = []
        for method in self.methods:
            history = _history(os.path.join(self.folder, method))
            reached = {int(r["increment"]): float(r["stress_ratio"]) for r in history}
            for stage, index in stage_increments(history, ratios).items():
                ratio = reached[index] if index in reached else stress_ratio(self.state(index, method).stress)
                rows.append((method, int(stage), float(ratios[stage]), int(index), ratio))
        return pd.DataFrame(rows, columns=["method", "stage", "target_stress_ratio", "increment", "stress_ratio"])

    def state(self, increment: int, method: str | None = None):
        """The system state after ``increment`` (recomputed from the checkpoint before
        it where the run did not keep it, bit for bit): positions, contacts, contact
        state, stress (Pa), strain, rotations (:class:`~granmech.mechanics.system.SystemState`).
        ``method`` may be left out when the run has one."""
        from .runs.folder import load_state
        from .runs.replay import materialize

        if method is None:
            if len(self.methods) != 1:
                raise GranmechError(f"{self.folder}: the run has the methods {', '.join(self.methods)}; "
                                    "say which (method=...)")
            method = self.methods[0]
        if method not in self.methods:
            raise GranmechError(f"{self.folder}: no method {method!r} (the run has {', '.join(self.methods)})")
        index = int(increment)
        return load_state(materialize(os.path.join(self.folder, method), index))[0]


def open_run(folder: str) -> Run:
    """A run folder written by :func:`run` or ``granmech run``.

    Raises
    ------
    GranmechError
        For a folder that is not a run's.
    """
    from .study.run_analysis import _methods

    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise GranmechError(f"no such run folder: {folder}")
    methods, _ = _methods(folder)
    if not methods:
        raise GranmechError(f"{os.path.normpath(folder)} is not a granmech run folder (no <method>/increments): "
                            "give the output folder of granmech run")
    from .runs.folder import method_finished

    config = _config_json(folder)
    statuses = {m: (method_finished(os.path.join(folder, m)) or {}).get("status", "unfinished") for m in methods}
    return Run(folder, tuple(methods), config, statuses)


def _config_json(folder: str) -> dict:
    """A run folder's ``config.json`` ({} where there is none)."""
    path = os.path.join(folder, "config.json")
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


# ------------------------------------------------------------------ the study, ensembles
def reproduce(out: str, *, quick: bool = False, particles: int | None = None, seed: int = 0, seeds=None, sizes=None,
              paper_z: bool = False, workers: int | None = None, scheduler: str | None = None, engine: str = "auto",
              resume: bool = False, overwrite: bool = False, progress=None, note=None, option=None) -> dict:
    """The whole study (every table and figure of the paper, the claims' verdicts) into
    ``out``, as ``granmech reproduce``; the report is ``out/report.html``.

    Parameters
    ----------
    seeds : str or iterable of int, optional
        The study as an ensemble, one study per seed ("0-7", or [0, 1, 2]), on a local
        Dask cluster of ``workers`` processes or at ``scheduler``; with ``paper_z``, also
        at the paper's coordination number.
    sizes : str or iterable, optional
        The study at several sizes ("paper,1000", or [None, 1000]: None the presets').
    particles : int, optional
        This many particles in every packing.
    note, option : callable, optional
        ``note(text)`` hears a note (workers capped to the cores); ``option(key)`` names
        a parameter in messages (default: its keyword; the CLI: its flag).

    Returns
    -------
    dict
        The study's summary (``out/summary.json``: ``"claims"``, ``"report"``, ...); with
        ``seeds`` the ensemble's (each claim's verdict frequencies), with ``sizes`` the
        comparison by size (``"claims"``, ``"sizes"``).
    """
    from .runtime.folders import make_output_folder

    name = option or (lambda key: key)
    out = os.fspath(out)
    if particles is not None:  # (packing C, spheres, is the dearest: as granmech pack estimates it)
        from .generation.feasibility import check_generation_cost

        check_generation_cost(particles, 3, fix=f"use fewer {name('particles')}")
    if seeds is not None:
        return _reproduce_seeds(out, seeds, sizes, quick, particles, paper_z, workers, scheduler, engine, resume,
                                overwrite, progress, note, name)
    for key, value in (("workers", workers), ("scheduler", scheduler)):
        if value is not None:
            raise GranmechError(f"{name(key)} runs the seeds of an ensemble: give {name('seeds')} LIST (e.g. "
                                f"{name('seeds')} 0-7)")
    if paper_z:
        raise GranmechError(f"{name('paper_z')} works on the seeds of an ensemble: give {name('seeds')} LIST (e.g. "
                            f"{name('seeds')} 0-3)")
    if sizes is not None:  # (checked before the output folder is made)
        from .study.sizes import reproduce_sizes

        if particles is not None:
            raise GranmechError(f"{name('sizes')} and {name('particles')} exclude each other: {name('sizes')} names "
                                f"every size, e.g. {name('sizes')} paper,1000")
        sizes = _sizes(sizes)
        make_output_folder(out, name("out"))
        return reproduce_sizes(out, sizes, quick=quick, seed=seed, progress=progress, engine=engine, resume=resume,
                               overwrite=overwrite)
    from .study.reproduce import reproduce as _reproduce

    make_output_folder(out, name("out"))
    return _reproduce(out, quick=quick, particles=particles, seed=seed, progress=progress, engine=engine,
                      resume=resume, overwrite=overwrite)


def _sizes(sizes) -> list:
    """``sizes`` of :func:`reproduce` as a list (None: the presets' numbers), checked."""
    from .study.sizes import parse_sizes

    if not isinstance(sizes, str):
        sizes = ",".join("paper" if s is None else str(s) for s in sizes)
    return parse_sizes(sizes)


def _reproduce_seeds(out, seeds, sizes, quick, particles, paper_z, workers, scheduler, engine, resume, overwrite,
                     progress, note, name) -> dict:
    """:func:`reproduce` over seeds (and sizes): the ensemble of :mod:`granmech.ensembles.seeds`."""
    from .ensembles.seeds import parse_seeds, reproduce_seeds, reproduce_seeds_sizes
    from .runtime.folders import make_output_folder

    seeds = parse_seeds(seeds if isinstance(seeds, str) else ",".join(str(s) for s in seeds))
    if workers is not None and scheduler is None:
        from .runtime.parallel import local_workers

        workers, capped = local_workers(workers)
        if note is not None and capped:
            note(capped)
    if sizes is not None:
        if particles is not None or paper_z:
            raise GranmechError(f"{name('sizes')} with {name('seeds')} names every size itself: leave out "
                                f"{name('particles')} and {name('paper_z')}")
        sizes = _sizes(sizes)
        make_output_folder(out, name("out"))
        return reproduce_seeds_sizes(out, sizes, seeds, quick=quick, engine=engine, workers=workers,
                                     scheduler=scheduler, resume=resume, progress=progress, overwrite=overwrite)
    make_output_folder(out, name("out"))
    return reproduce_seeds(out, seeds, quick=quick, particles=particles, engine=engine, workers=workers,
                           scheduler=scheduler, resume=resume, progress=progress, at_paper_z=paper_z,
                           overwrite=overwrite)


def sweep(path: str, *, workers: int | None = None, scheduler: str | None = None, resume: bool = False,
          progress=None, note=None):
    """A sweep file's cases on Dask (``granmech sweep``): a local cluster of ``workers``
    processes, or the scheduler at ``scheduler``; returns the outcome (``.total``,
    ``.computed``, ``.failed``, ``.files``).  ``note(text)``, if given, hears a note on the
    workers (e.g. more asked for than there are cores); Dask's own messages go to the
    sweep folder's ``dask.log``, never to stderr."""
    from .ensembles.sweep import run_sweep
    from .ensembles.sweep_file import load_sweep
    from .runtime.backends import DaskBackend

    backend = DaskBackend(scheduler, workers)
    spec = load_sweep(os.fspath(path))
    backend.log = os.path.join(spec.folder, "dask.log")
    if note is not None and getattr(backend, "note", ""):
        note(backend.note)
    return run_sweep(spec, backend, resume=resume, progress=progress)
