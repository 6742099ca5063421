"""The paper's questions on a DEM run (``granmech analyze-dem``): its stress-strain path
from its own dumps, and the uniform strain model driven along the same strain path.

A run of LAMMPS (or LIGGGHTS) is read as two series of frames
(:mod:`granmech.io.dem_run`): the particles (matched by id from frame to frame) and the
contacts (the forces as dumped).  Per frame:

* the stress of the dumped contact forces (Eq. 13; LAMMPS's pair pressure tensor);
* the macroscopic strain from the box: the increment between two frames is
  ``-(sym(C_k C_{k-1}^-1) - I)`` (compression positive; ``C`` the cell, the box's edge
  vectors as columns), summed over the frames as a run of granmech sums its increments;
* the sliding fraction (contacts with ``|f_t| >= mu |f_n|``, to 1e-9) and the lost
  fraction (the first frame's contact pairs no longer touching);
* the uniform strain model's stress (Eqs. 7-16) after the same strain increments, from
  the first frame's packing with the given law (its initial state: the normal forces of
  the overlaps, as ``granmech moduli`` takes a packing), every strain component
  prescribed: where it departs from the DEM's stress is where uniform strain fails.

Output folder::

    DIR/stress_strain.csv                the DEM, one row per frame: the columns of a
                                         granmech run's stress_strain.csv, the timestep
                                         and the six stresses (Pa; the shear ones as
                                         LAMMPS's pressure tensor: (1/V) sum s_a f_b,
                                         a before b in x, y, z)
    DIR/uniform-strain/stress_strain.csv the uniform strain model along the same path
    DIR/frames.csv                       the contact network of each frame: contacts,
                                         coordination number, the fabric's axial over
                                         lateral component, rho (Eq. 23) statistics; and
                                         zeta (Eqs. 18-19) of the displacement field
                                         from the frame before; the spread of the particle
                                         stresses' Lambda (Eq. 22) and Eq. 21's check
    DIR/first_frame.json                 the first frame read as a packing: its Table 1
                                         quantities and its initial moduli by every
                                         hypothesis of granmech moduli --method all (Pa)
    DIR/report.html                      the curves of both (figures/fig2_stress_strain.*),
                                         the first frame's Table 1 row and moduli

Frames are streamed: one particle frame and one contact frame are in memory at a time.
"""

from __future__ import annotations

import csv
import os

import numpy as np

from ..errors import GranmechError
from ..io.dem_run import check_sequence, contact_frame, contact_stress, frame_index, particle_frame
from ..mechanics.kinematics import macro_basis
from ..mechanics.system import Control, start_state, stress_ratio

#: the columns of both tables: a granmech run's stress_strain.csv, then these
COLUMNS = ("increment", "axial_strain", "stress_ratio", "volumetric_strain", "sliding_fraction", "lost_fraction",
           "timestep", "stress_xx", "stress_yy", "stress_zz", "stress_yz", "stress_zx", "stress_xy")
#: the columns of frames.csv: the contact network of each frame
FRAME_COLUMNS = ("increment", "timestep", "contacts", "coordination_number", "fabric_axial_over_lateral", "rho_mean",
                 "rho_std", "rho_iqr", "tension_fraction", "zeta_mean", "zeta_std", "rotation_increment_mean",
                 "rotation_increment_std", "lambda_xx_std", "lambda_yy_std",
                 "lambda_zz_std", "lambda_xy_std", "particle_stress_mean_difference", "pressure_difference")
#: the components of Lambda (Eq. 22) whose spread frames.csv gives
LAMBDA_COMPONENTS = ((0, 0), (1, 1), (2, 2), (0, 1))
#: a contact slides at the Coulomb limit to this relative tolerance
SLIDING_TOLERANCE = 1e-9
#: a dumped contact's separation may differ from the particle dump's positions by this
#: fraction of the two radii (the round-off of LAMMPS's default 6 digits is ~1e-5 of it);
#: more, and the contacts are not those particles' (another run, another step, units)
SEPARATION_TOLERANCE = 1e-3
#: the uniform strain model follows a frame's strain in steps of at most this (any
#: component), halved down to MIN_STEP_STRAIN where one does not converge
MAX_STEP_STRAIN = 1e-4
MIN_STEP_STRAIN = 1e-7


def strain_increment(cell_before: np.ndarray, cell_after: np.ndarray) -> np.ndarray:
    """The small strain of a box change, compression positive, (d, d): ``-(sym(F) - I)``
    with ``F = C_after C_before^-1`` (the cells' edge vectors as columns)."""
    f = cell_after @ np.linalg.inv(cell_before)
    return -(0.5 * (f + f.T) - np.eye(f.shape[0]))


def _control(d_strain: np.ndarray) -> Control:
    """Every symmetric strain component prescribed (engineering shear), the rotations free."""
    dim = d_strain.shape[0]
    basis, labels, n_sym = macro_basis(dim)
    values = {}
    for k, label in enumerate(labels[:n_sym]):
        a, b = "xyz".index(label[0]), "xyz".index(label[1])
        values[label] = d_strain[a, b] * (1.0 if a == b else 2.0)
    return Control.mixed(dim, {}, values)


def _follow(solver, ss, d_strain: np.ndarray, frame: int):
    """A hypothesis's state after the strain ``d_strain``, taken in steps of at most
    :data:`MAX_STEP_STRAIN` (any component), a step halved where it does not converge (an
    increment reaches only so far from its start state); ``(state, None)``, or ``(the
    state it reached, why it stops)`` where even the smallest step does not converge (the
    path fails there, as a run's does: failure is data)."""
    parts = max(1, int(np.ceil(np.abs(d_strain).max() / MAX_STEP_STRAIN)))
    queue = [d_strain / parts] * parts
    while queue:
        step = queue.pop(0)
        nxt, rec = solver.step(ss, _control(step))
        if rec.converged:
            ss = nxt
        elif np.abs(step).max() > MIN_STEP_STRAIN:
            queue[:0] = [0.5 * step, 0.5 * step]
        else:
            return ss, (f"fails before frame {frame} (steps of {np.abs(step).max():.2g} do not converge): "
                        f"{rec.message}")
    return ss, None


def _row(index: int, timestep: int, stress: np.ndarray, strain: np.ndarray, sliding: float, lost: float) -> dict:
    d = stress.shape[0]
    full = np.zeros((3, 3))
    full[:d, :d] = stress
    return {"increment": index, "axial_strain": float(strain[d - 1, d - 1]), "stress_ratio": stress_ratio(stress),
            "volumetric_strain": float(np.trace(strain)), "sliding_fraction": sliding, "lost_fraction": lost,
            "timestep": timestep, "stress_xx": full[0, 0], "stress_yy": full[1, 1], "stress_zz": full[2, 2],
            "stress_yz": full[1, 2], "stress_zx": full[0, 2], "stress_xy": full[0, 1]}


def _write(path: str, rows: list[dict], columns=COLUMNS) -> str:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([repr(float(r[c])) if isinstance(r[c], float) else r[c] for c in columns])
    return path


def displacement_between(before, after) -> np.ndarray:
    """The displacement of every particle from one frame to the next (N, d), m: from its
    position in ``before`` to its nearest periodic image in ``after`` (the box's
    deformation included, so the field holds its affine part)."""
    s0, s1 = before.fractional_positions, after.fractional_positions
    ds = s1 - s0
    if before.periodic:
        ds -= np.round(ds)
    return (s0 + ds) @ after.cell.T - s0 @ before.cell.T


def _pressure_difference(pressure: dict | None, step: int, stress: np.ndarray) -> float:
    """max |sigma - p| over the six components (LAMMPS's order xx yy zz xy xz yz) relative
    to the largest normal p, of a frame; NaN without a pressure file."""
    if pressure is None:
        return float("nan")
    if step not in pressure:
        raise GranmechError(f"the pressure file has no line for timestep {step} (a frame of the dumps): write it "
                            "at the dumps' steps")
    p = pressure[step]
    ours = np.array([stress[0, 0], stress[1, 1], stress[2, 2], stress[0, 1], stress[0, 2], stress[1, 2]])
    return float(np.abs(ours - p).max() / max(np.abs(p[:3]).max(), 1e-300))


def frame_contacts(pf, cf):
    """A frame's dumped contacts as a granmech :class:`~granmech.contacts.ContactSet` (in
    the dump's order; i the first atom, j the second at the periodic image the dump's
    separation says) and the forces on j, (C, d) N."""
    from ..contacts import ContactSet

    pk, d = pf.packing, pf.packing.dim
    i, j = np.searchsorted(pf.ids, cf.id1), np.searchsorted(pf.ids, cf.id2)
    branch = -cf.separation[:, :d]  # (from i to j)
    frac = np.linalg.solve(pk.cell, (branch - (pk.positions[j] - pk.positions[i])).T).T
    shift = np.rint(frac).astype(np.int64)
    off = np.linalg.norm((frac - shift) @ pk.cell.T, axis=1) / (pk.radii[i] + pk.radii[j])
    if off.size and off.max() > SEPARATION_TOLERANCE:  # (never a stress of another run's contacts)
        c = int(np.argmax(off))
        raise GranmechError(f"frame {pf.index}: the contact dump's separation of atoms {cf.id1[c]} and {cf.id2[c]} is "
                            f"{off[c]:.2g} of their radii sum off the particle dump's positions: the two dumps are not "
                            "of the same run at the same step (or not in the same units)")
    dist = np.linalg.norm(branch, axis=1)
    overlap = pk.radii[i] + pk.radii[j] - dist
    cs = ContactSet(i, j, shift, branch, branch / dist[:, None], overlap, pk.radii[i] - 0.5 * overlap,
                    pk.radii[j] - 0.5 * overlap, pk.n_particles)
    return cs, -(cf.normal_force + cf.tangential_force)[:, :d]


def _lambda_stats(pf, contacts, carrying, stress: np.ndarray) -> dict:
    """Lambda of Eq. 22 over the force-carrying particles of a frame (``contacts``: its
    :func:`frame_contacts`, None where it has none; ``carrying`` its
    :func:`_carrying`; the standard deviation of each component) and Eq. 21's check: the
    volume-weighted mean of the particle stresses (Eq. 20) against the frame's stress,
    relative to its largest."""
    from ..analysis import stress_deviation
    from ..mechanics.assembly import particle_stress

    d = pf.packing.dim
    keys = [f"lambda_{'xyz'[a]}{'xyz'[b]}_std" for a, b in LAMBDA_COMPONENTS]
    if contacts is None:
        return {**{k: float("nan") for k in keys}, "particle_stress_mean_difference": float("nan")}
    cs, force = contacts
    pk = pf.packing
    ps = particle_stress(cs, force, pk.particle_volumes, pk.void_ratio)
    mean = np.einsum("n,nab->ab", pk.particle_volumes * (1.0 + pk.void_ratio), ps) / pk.volume
    lam = stress_deviation(ps, stress)[carrying]
    out = {k: (float(lam[:, a, b].std()) if max(a, b) < d else float("nan"))
           for k, (a, b) in zip(keys, LAMBDA_COMPONENTS)}
    out["particle_stress_mean_difference"] = float(np.abs(mean - stress).max() / np.abs(stress).max())
    return out


def _zeta_stats(before, after) -> dict:
    """zeta of Eqs. 18-19 over the frame's displacement field (from the frame before):
    its mean and standard deviation, %; NaN at the first frame."""
    from ..analysis import zeta

    if before is None:
        return {"zeta_mean": float("nan"), "zeta_std": float("nan")}
    z = zeta(before.positions, displacement_between(before, after))
    return {"zeta_mean": float(z.mean()), "zeta_std": float(z.std())}


def _carrying(pf, contacts):
    """The force-carrying particles of a frame (bool, (N,)), or None where the frame has
    no contact: the particles the statistics of Lambda and the rotations are over."""
    from ..analysis import force_carrying

    if contacts is None:
        return None
    cs = contacts[0]
    return force_carrying(cs.i, cs.j, np.zeros(len(cs.i), dtype=bool), pf.packing.n_particles)


def _rotation_stats(before, after, carrying, timestep_size: float | None) -> dict:
    """The particle rotations from the frame before (Fig. 6's quantity), over the
    force-carrying particles: their mean and standard deviation, rad (2D the signed
    rotation about z, 3D its magnitude).  From the dumped rotation vectors where both
    frames have them (their difference), else from the angular velocities sampled at the
    two frames times the time between them (``timestep_size`` s per step: the trapezoid
    estimate, exact for an angular velocity linear in time); NaN without either
    (``carrying``: :func:`_carrying` of ``after``)."""
    nan = {"rotation_increment_mean": float("nan"), "rotation_increment_std": float("nan")}
    if before is None or carrying is None:
        return nan
    if before.rotation is not None and after.rotation is not None:
        turn = after.rotation - before.rotation
    elif before.omega is not None and after.omega is not None and timestep_size is not None:
        turn = 0.5 * (before.omega + after.omega) * (after.timestep - before.timestep) * timestep_size
    else:
        return nan
    value = (turn[:, 2] if after.packing.dim == 2 else np.linalg.norm(turn, axis=1))[carrying]
    if not value.size:
        return nan
    return {"rotation_increment_mean": float(value.mean()), "rotation_increment_std": float(value.std())}


def _frame_row(pf, contacts, mu: float) -> dict:
    """The contact network of a frame (``contacts``: its :func:`frame_contacts`, None
    where it has none): contacts, coordination number, the fabric's axial over lateral
    component (Fig. 3b's anisotropy), rho of Eq. 23 (mean, standard deviation,
    interquartile range) and the share of contacts in tension (damping)."""
    from ..analysis import contact_force_ratio, fabric_tensor

    d = pf.packing.dim
    c = 0 if contacts is None else contacts[0].n_contacts
    row = {"increment": pf.index, "timestep": pf.timestep, "contacts": c,
           "coordination_number": 2.0 * c / pf.packing.n_particles}
    if contacts is None:
        return {**row, **{k: float("nan") for k in FRAME_COLUMNS[4:9]}}
    cs, force = contacts  # (normals from atom 1 to 2; the forces on atom 2: granmech's convention)
    unit = cs.normal
    fn = np.einsum("ca,ca->c", force, unit)
    rho = contact_force_ratio(unit, fn, force - fn[:, None] * unit, mu if np.isfinite(mu) else None)
    ok = rho[np.isfinite(rho)]
    fabric = fabric_tensor(unit)
    q25, q75 = np.percentile(ok, [25, 75]) if ok.size else (np.nan, np.nan)
    return {**row, "fabric_axial_over_lateral": float(fabric[d - 1, d - 1] / fabric[0, 0]),
            "rho_mean": float(ok.mean()) if ok.size else float("nan"),
            "rho_std": float(ok.std()) if ok.size else float("nan"), "rho_iqr": float(q75 - q25),
            "tension_fraction": float(np.mean(fn < 0))}


def analyze_dem(particles: str, contacts: str, out: str, law, columns: dict | None = None,
                progress=None, liggghts=None, pressure: str | None = None, methods=("uniform-strain",),
                moduli="auto", workers: int | None = None, scheduler: str | None = None, note=None,
                timestep_size: float | None = None) -> dict:
    """The DEM run's stress-strain table and the uniform strain model along its path.

    Parameters
    ----------
    particles, contacts : str
        The ``dump custom`` and ``dump local`` files of one run (:mod:`granmech.io.dem_run`).
    out : str
        The output folder (module docstring).
    law : contact law
        The uniform strain model's law (its friction coefficient also decides which of
        the DEM's contacts slide).
    columns : dict, optional
        The contact dump's column names (:data:`granmech.io.dem_run.CONTACT_COLUMNS`).
    liggghts : sequence of str, optional
        The keywords of the LIGGGHTS ``compute pair/gran/local`` the contact dump holds
        instead (:func:`granmech.io.dem_run.contact_frames`).
    pressure : str, optional
        The code's own pressure tensor, a text file of lines ``step pxx pyy pzz pxy pxz
        pyz`` (Pa; e.g. LAMMPS's ``compute pressure NULL pair`` by ``fix print``): each
        frame's dumped-contact stress is compared with it (frames.csv's
        ``pressure_difference``, relative to the largest normal stress).

    methods : sequence of str
        The hypotheses driven along the run's strain path (:data:`PATH_METHODS`; default
        the uniform strain model alone), one folder each.
    moduli : str or sequence of str
        The hypotheses whose initial moduli the first frame gets (:func:`moduli_methods`:
        ``"auto"``, every one but the simulation method's above
        :data:`SIMULATION_MODULI_PARTICLES` particles and the particle and pair
        hypotheses' above :data:`LOCAL_MODULI_PARTICLES`; ``"all"``; or names).
    workers, scheduler : optional
        The frames on Dask (:class:`granmech.runtime.backends.DaskBackend`, as ``granmech
        sweep``): a local cluster of ``workers`` processes, or the scheduler at
        ``scheduler`` (its workers see the dumps at the same paths).  One task per frame,
        one for the hypotheses along the path (sequential by nature: it runs beside the
        frames); Dask's messages go to ``DIR/dask.log``.  Default: every task in this
        process, one after another.  The results are the same either way.
    note : callable, optional
        ``note(text)`` hears a note on the workers (more asked for than there are cores).
    timestep_size : float, optional
        The run's timestep, s: the particle rotations between two frames from their
        angular velocities (frames.csv's ``rotation_increment_*``) where the dump has no
        rotation vectors (LAMMPS's spheres have none).

    Returns
    -------
    dict
        ``"frames"``, ``"files"``, the rows of the tables (``"dem"``, ``"paths"`` by method,
        ``"uniform_strain"`` that of uniform strain), the DEM's strain tensor at each
        frame (``"strains"``, (d, d) each), ``"stages"``, and ``"note"``: what the
        friction and law checks noted (``_friction_check``, ``_law_check``), or None.
    """
    from ..runtime.locking import folder_lock

    methods = tuple(dict.fromkeys(methods))
    bad = [m for m in methods if m not in PATH_METHODS]
    if bad or not methods:
        raise GranmechError(f"method {bad[0] if bad else ''!r} cannot follow a run's strain path: give one or more of "
                            f"{', '.join(PATH_METHODS)}")
    moduli_methods(moduli, 0)  # (bad names refused before a frame is read)
    if timestep_size is not None and not (np.isfinite(timestep_size) and timestep_size > 0):
        raise GranmechError(f"--timestep-size must be a positive number of seconds, got {timestep_size!r}")
    backend = None
    if workers is not None or scheduler is not None:
        from ..runtime.backends import DaskBackend

        backend = DaskBackend(scheduler, workers, log=os.path.join(os.fspath(out), "dask.log"))
        if note is not None and backend.note:
            note(backend.note)
    with folder_lock(os.fspath(out), "DEM analysis"):  # (one writer: a second process is refused)
        return _analyze_dem(os.fspath(particles), os.fspath(contacts), os.fspath(out), law, columns, progress,
                            liggghts, _pressure_table(pressure) if pressure is not None else None, methods,
                            moduli, backend, timestep_size)


def _pressure_table(path) -> dict:
    """{step: (pxx, pyy, pzz, pxy, pxz, pyz)} of a pressure file (lines that are not seven
    numbers -- a title, comments -- are skipped)."""
    table = {}
    try:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                words = line.split()
                try:
                    values = [float(w) for w in words]
                except ValueError:
                    continue
                if len(values) == 7 and values[0] == int(values[0]):
                    table[int(values[0])] = np.array(values[1:])
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not table:
        raise GranmechError(f"{path}: no line of seven numbers (step pxx pyy pzz pxy pxz pyz): not a pressure file")
    return table


#: the hypotheses that follow a run's strain path (every strain component prescribed).
#: The simulation method is not among them: Newton along a DEM run's strain, every step
#: halved where the network rearranges, ran past 10 minutes on the committed 200 spheres
PATH_METHODS = ("uniform-strain", "particle", "pair")


def _check_frames(pf, cf, particles: str, contacts: str) -> None:
    """The two dumps' frames k belong together (one line each way they do not; that the
    dumps hold as many frames is the driver's check)."""
    if pf.timestep != cf.timestep:
        raise GranmechError(f"{contacts}: frame {cf.index} is timestep {cf.timestep}, {particles}'s frame "
                            f"{pf.index} is {pf.timestep}: the two dumps must be written at the same steps")
    unknown = np.setdiff1d(np.concatenate([cf.id1, cf.id2]), pf.ids)
    if unknown.size:
        raise GranmechError(f"{contacts}: frame {cf.index} has a contact of atom {unknown[0]}, which "
                            f"{particles} does not hold: the contact dump is not this run's")


def _state_row(pf, ss) -> dict:
    """A path method's row at a frame: its stress, strain and contact fractions."""
    c = ss.contacts.n_contacts
    return _row(pf.index, pf.timestep, np.asarray(ss.stress), np.asarray(ss.strain),
                float(ss.contact_state.sliding.mean()) if c else 0.0, float(ss.contact_state.lost.mean()) if c else 0.0)


def pair_keys(cf, base: int) -> np.ndarray:
    """The contact pairs of a contact frame as sorted distinct integers (``lo * base + hi``
    of the two atom ids, ``base`` above every id): a frame's lost pairs by one set
    difference of two arrays, not of a million Python tuples."""
    lo, hi = np.minimum(cf.id1, cf.id2), np.maximum(cf.id1, cf.id2)
    return np.unique(lo * np.int64(base) + hi)


def _frame_task(task: dict, first_keys: np.ndarray) -> dict:
    """The DEM's own quantities at one frame (a task: the frames are independent): its
    stress (Eq. 13) and cell, the sliding and lost fractions, and frames.csv's row (the
    displacement field from the frame before for zeta); ``{"index", "error"}`` where a
    file does not read (the driver reports the earliest frame's)."""
    k, mu = task["k"], task["mu"]
    particles, contacts = task["particles"], task["contacts"]
    try:
        pf = particle_frame(task["pframes"], k)
        before = particle_frame(task["pframes"], k - 1) if k else None
        if before is not None:
            check_sequence(task["pframes"], before, pf)
        cf = contact_frame(task["cframes"], k, task["columns"], task["liggghts"])
        _check_frames(pf, cf, particles, contacts)
        d = pf.packing.dim
        full_stress = contact_stress(cf, d)
        contacts_k = frame_contacts(pf, cf) if len(cf.id1) else None
        carrying = _carrying(pf, contacts_k)
        fn = np.linalg.norm(cf.normal_force, axis=1)
        ft = np.linalg.norm(cf.tangential_force, axis=1)
        sliding = float(np.mean(ft >= mu * fn * (1 - SLIDING_TOLERANCE))) if fn.size and np.isfinite(mu) else 0.0
        kept = np.intersect1d(first_keys, pair_keys(cf, task["base"]), assume_unique=True).size
        row = {**_frame_row(pf, contacts_k, mu), **_zeta_stats(before.packing if before is not None else None, pf.packing),
               **_rotation_stats(before, pf, carrying, task["timestep_size"]),
               **_lambda_stats(pf, contacts_k, carrying, full_stress[:d, :d]),
               "pressure_difference": _pressure_difference(task["pressure"], pf.timestep, full_stress)}
    except GranmechError as exc:
        return {"index": k, "error": str(exc)}
    return {"index": k, "timestep": pf.timestep, "cell": pf.packing.cell, "stress": full_stress[:d, :d],
            "sliding": sliding, "lost": float(first_keys.size - kept) / max(first_keys.size, 1), "row": row,
            "mobilised": float(np.max(ft[fn > 0] / fn[fn > 0], initial=0.0))}


def _path_task(task: dict) -> dict:
    """The hypotheses driven along the run's strain path (a task: one after another over
    the frames, each from the state the last left): their rows by method, and why each
    stopped where it did; ``{"index", "error"}`` where a frame does not read."""
    from ..engines.newton import IncrementSolver
    from ..hypotheses.registry import tangent_state

    say = task.get("progress") or (lambda message, fraction=None: None)
    frames, law, methods = task["pframes"], task["law"], task["methods"]
    paths, status, states, cell = {m: [] for m in methods}, {}, None, None
    for k in range(len(frames)):
        try:
            pf = particle_frame(frames, k)
        except GranmechError as exc:
            return {"index": k, "error": str(exc)}
        if states is None:
            start = start_state(*tangent_state(pf.packing, None, None, law))
            states = {m: (IncrementSolver(law, method=m), start) for m in methods}
        else:
            d_strain = strain_increment(cell, pf.packing.cell)
            for m in [m for m in states if m not in status]:
                solver, ss = states[m]
                ss, why = _follow(solver, ss, d_strain, pf.index)
                states[m] = (solver, ss)
                if why is not None:
                    status[m] = why
        cell = pf.packing.cell
        for m, (_, ss) in states.items():
            if m not in status:
                paths[m].append(_state_row(pf, ss))
        say(f"along the path, frame {k} of {len(frames)}: " + ", ".join(
            f"stress ratio {paths[m][-1]['stress_ratio']:.3f} ({m})" for m in methods if m not in status),
            (k + 1) / len(frames))
    return {"index": len(frames), "paths": paths, "status": status}


def _analyze_dem(particles: str, contacts: str, out: str, law, columns, progress, liggghts, pressure,
                 methods=("uniform-strain",), moduli="auto", backend=None, timestep_size=None) -> dict:
    from ..runtime.backends import SerialBackend

    say = progress or (lambda message, fraction=None: None)
    backend = backend or SerialBackend()
    pframes, cframes = frame_index(particles, "particles"), frame_index(contacts, "contacts")
    if len(pframes) != len(cframes):  # (never a silently partial answer)
        more, fewer = (particles, contacts) if len(pframes) > len(cframes) else (contacts, particles)
        raise GranmechError(f"{fewer} ends at frame {min(len(pframes), len(cframes)) - 1}, {more} goes on: the two "
                            "dumps must hold the same frames")
    first = particle_frame(pframes, 0)
    first_contacts = contact_frame(cframes, 0, columns, liggghts)
    _check_frames(first, first_contacts, particles, contacts)
    base = int(first.ids.max()) + 1
    if base > 2 ** 31:
        raise GranmechError(f"{particles}: atom ids up to {base - 1}: granmech matches contact pairs by ids below "
                            "2^31 (LAMMPS's default tagint)")
    mu = float(getattr(law, "friction_coefficient", np.inf))
    common = {"particles": particles, "contacts": contacts, "pframes": pframes, "cframes": cframes}
    serial = isinstance(backend, SerialBackend)
    path = {**common, "kind": "path", "law": law, "methods": methods, "progress": say if serial else None}
    tasks = [{**common, "kind": "frame", "k": k, "mu": mu, "base": base, "columns": columns, "liggghts": liggghts,
              "pressure": pressure, "timestep_size": timestep_size} for k in range(len(pframes))]
    # the path, sequential and the longest, first on a cluster (beside the frames); last
    # in one process, so that a bad frame or a friction that is not the run's stops the
    # analysis before it
    tasks = tasks + [path] if serial else [path] + tasks
    done, results, path_result = 0, {}, None
    for index, result in backend.map_unordered(_task, tasks, shared=pair_keys(first_contacts, base)):
        if tasks[index]["kind"] == "path":
            path_result = result
            if not serial:
                say("the hypotheses along the path: done", None)
            continue
        results[result["index"]] = result
        done += 1
        if "error" in result and serial:  # (the frames in order: this is the earliest)
            raise GranmechError(result["error"])
        if "error" not in result:
            _friction_check(mu, result["mobilised"])  # (refused at once: not after hours of the path)
            say(f"the run's frames, {done} of {len(pframes)} done: frame {result['index']}, timestep "
                f"{result['timestep']}, stress ratio {stress_ratio(result['stress']):.3f} (DEM)", done / len(pframes))
    failed = [r for r in (*results.values(), path_result) if "error" in r]
    if failed:
        raise GranmechError(min(failed, key=lambda r: r["index"])["error"])
    frames = [results[k] for k in range(len(pframes))]
    note = _friction_check(mu, max(f["mobilised"] for f in frames))
    note = " Also: ".join(n for n in (note, _law_check(path_result, frames[0], law)) if n) or None
    return _outputs(out, particles, contacts, law, methods, moduli, first.packing, path_result, frames, note)


#: the dumped |f_t| / f_n may exceed the given friction coefficient by this (relative)
#: before the friction given is refused as not the run's (LAMMPS's own Coulomb return
#: leaves 1e-12; tan 15 deg against in.triaxial's 0.268 is 1.9e-4)
FRICTION_TOLERANCE = 1e-3


#: the hypotheses' start may make a mean stress this far (relative) from the run's first
#: frame before a note says the law given is not the run's (the YADE run: 0.27 %, its
#: tangential forces, which the start does not have)
START_TOLERANCE = 0.05


def _law_check(path: dict, first: dict, law) -> str | None:
    """A note where the law given, on the first frame's overlaps, makes another mean
    stress than the run's dumped contacts (more than :data:`START_TOLERANCE`): the
    hypotheses then start from another state than the run's (another law, other
    constants -- or LAMMPS's 2D contacts, which are the spheres' laws)."""
    rows = next(iter(path["paths"].values()), [])
    if not rows:
        return None
    d = first["stress"].shape[0]
    ours = np.mean([rows[0][f"stress_{'xyz'[a] * 2}"] for a in range(d)])
    run = float(np.trace(first["stress"])) / d
    if run > 0 and abs(ours / run - 1.0) > START_TOLERANCE:
        return (f"the {law.name} law given makes a mean stress of {ours:.4g} on the first frame's overlaps, the run's "
                f"contacts {run:.4g}: the hypotheses start from another state than the run's (are the law and its "
                "constants the run's?)")
    return None


def _friction_check(mu: float, mobilised: float) -> str | None:
    """Whether the friction coefficient given is the run's, from the largest dumped
    ``|f_t| / f_n`` over every frame: beyond ``mu`` (more than :data:`FRICTION_TOLERANCE`)
    the forces lie outside the given law's cone, which no frame of the run can -- refused;
    1 % or more below it, a note (no contact reached the given cone: the sliding fractions
    are zero, or the friction given is too large)."""
    if not np.isfinite(mu):
        return None
    if mobilised > mu * (1 + FRICTION_TOLERANCE):
        raise GranmechError(f"the dumped contacts carry |f_t| up to {mobilised:.6g} f_n, beyond the friction "
                            f"coefficient given, {mu:.6g} (tan {np.degrees(np.arctan(mu)):.4g} deg): give the run's "
                            "friction (--friction-angle); the sliding fractions are counted at it")
    if mobilised < mu * (1 - 1e-2):
        return (f"no dumped contact reaches the given friction's cone (the largest |f_t| / f_n is {mobilised:.4g}, "
                f"the friction coefficient given {mu:.4g}): no contact is counted as sliding; is --friction-angle "
                "the run's?")
    return None


def _task(task: dict, first_keys: np.ndarray) -> dict:
    return _path_task(task) if task["kind"] == "path" else _frame_task(task, first_keys)


def _outputs(out: str, particles: str, contacts: str, law, methods, moduli, first, path: dict,
             frames: list[dict], note: str | None = None) -> dict:
    """The tables, first_frame.json and the report from the tasks' results."""
    dem_rows, strains, strain, cell = [], [], None, None
    for f in frames:
        d = f["cell"].shape[0]
        strain = np.zeros((d, d)) if strain is None else strain + strain_increment(cell, f["cell"])
        cell = f["cell"]
        dem_rows.append(_row(f["index"], f["timestep"], f["stress"], strain, f["sliding"], f["lost"]))
        strains.append(strain)
    frame_rows = [f["row"] for f in frames]
    paths, status = path["paths"], path["status"]
    files = [_write(os.path.join(out, "stress_strain.csv"), dem_rows)]
    files += [_write(os.path.join(out, m, "stress_strain.csv"), rows) for m, rows in paths.items()]
    files.append(_write(os.path.join(out, "frames.csv"), frame_rows, FRAME_COLUMNS))
    result = {"frames": len(dem_rows), "files": files, "dem": dem_rows, "paths": paths,
              "status": {m: status.get(m, "followed every frame") for m in methods},
              "uniform_strain": paths.get("uniform-strain"), "strains": strains, "contacts": frame_rows,
              "note": note}
    result["stages"] = dem_stages(dem_rows, paths)
    files.append(_write_json(os.path.join(out, "stages.json"), result["stages"]))
    result.update(_first_frame(first, law, moduli))
    files.append(_write_json(os.path.join(out, "first_frame.json"),
                             {"packing": result["packing"], "moduli": result["moduli"]}))
    files += _report(out, particles, contacts, law, result)
    return result


def dem_stages(dem_rows: list[dict], paths: dict) -> dict:
    """The paper's four stages on the DEM's own curve (:func:`~granmech.study.run_analysis.
    stage_ratios`: 1 the isotropic start, 3 the onset of dilation, 4 95 % of the peak, 2
    midway; read on the frames after the first, the run's start), the frame of the run at
    each (the first that reaches its stress ratio), and the frame where each hypothesis
    along the path reaches it (absent: never).  Frames far apart place a stage only to
    the frame."""
    from .run_analysis import stage_increments, stage_ratios

    def phased(rows):  # (the first frame the start, as a run's confinement; the others the test)
        return [{**r, "phase": "confinement" if k == 0 else "compression"} for k, r in enumerate(rows)]

    if len(dem_rows) < 2:
        return {"stress_ratios": {"1": 1.0}, "frames": {name: {"1": 0} for name in ("DEM", *paths)}}
    ratios = stage_ratios(phased(dem_rows))
    return {"stress_ratios": {str(k): v for k, v in ratios.items()},
            "frames": {name: {str(k): v for k, v in stage_increments(phased(rows), ratios).items()}
                       for name, rows in (("DEM", dem_rows), *paths.items())}}


def _stage_table(result: dict, dim: int) -> str:
    """The report's table of the run at the paper's stages (frames.csv's statistics)."""
    from .pages import html_table

    stages, net, dem = result["stages"], result["contacts"], result["dem"]
    rows = []
    for stage, ratio in stages["stress_ratios"].items():
        k = stages["frames"]["DEM"].get(stage)
        if k is None:
            continue
        f, d = net[k], dem[k]
        reached = ", ".join(f"{m} at frame {frames[stage]}" if stage in frames else f"{m} never"
                            for m, frames in stages["frames"].items() if m != "DEM")
        rows.append([stage, ratio, k, 100 * d["axial_strain"], d["sliding_fraction"], d["lost_fraction"],
                     f["coordination_number"], f["fabric_axial_over_lateral"], f["rho_mean"], f["zeta_std"],
                     f["rotation_increment_std"], f[f"lambda_{'xyz'[dim - 1] * 2}_std"], reached])
    return html_table(["stage", "stress ratio", "frame", "axial strain (%)", "sliding", "lost", "Z",
                       "fabric axial/lateral", "rho mean", "zeta std (%)", "rotation std (rad)",
                       "Lambda axial std", "the hypotheses reach it"], rows)


#: ``moduli="auto"`` leaves out the simulation method's moduli of a first frame of more
#: particles than this: they need the whole particle tangent factorized (0.5 s at 1000
#: spheres, 48 s at 8000 -- 51 million entries in its Cholesky factor -- and out of reach
#: at 10^5); the kinematic hypotheses' cost grows with the particles
SIMULATION_MODULI_PARTICLES = 5000
#: ... and those of the particle and pair hypotheses above this many: they assemble the
#: whole tangent for their Ritz combination (measured on 1.25e5 tiled spheres: 1.7 GB and
#: 6.6 s for pair, 0.9 GB and 3.5 s for particle; at 10^6, a 14-15 GB peak)
LOCAL_MODULI_PARTICLES = 200_000


def moduli_methods(moduli, n_particles: int) -> tuple[tuple[str, ...], dict]:
    """The hypotheses whose moduli a first frame of ``n_particles`` gets, and why the
    others are left out: ``moduli`` is ``"auto"`` (every one, the simulation method up to
    :data:`SIMULATION_MODULI_PARTICLES`, the particle and pair hypotheses up to
    :data:`LOCAL_MODULI_PARTICLES`), ``"all"``, or names (``granmech moduli
    --method``'s)."""
    from ..hypotheses.registry import METHODS, method_names

    if moduli == "auto":
        limits = {"simulation": (SIMULATION_MODULI_PARTICLES, "the whole particle tangent would be factorized"),
                  "particle": (LOCAL_MODULI_PARTICLES, "the whole tangent would be assembled"),
                  "pair": (LOCAL_MODULI_PARTICLES, "the whole tangent would be assembled")}
        left_out = {m: f"not computed: {n_particles} particles, more than {limit} ({why}); give --moduli all to "
                       "compute it" for m, (limit, why) in limits.items() if n_particles > limit}
        return tuple(m for m in METHODS if m not in left_out), left_out
    try:
        names = method_names(moduli) if isinstance(moduli, str) else tuple(moduli)
    except GranmechError as exc:
        raise GranmechError(f"--moduli: {exc}") from None
    bad = [m for m in names if m not in METHODS]
    if bad or not names:
        raise GranmechError(f"--moduli: no hypothesis {bad[0] if bad else ''!r}; give auto, all, or names among "
                            f"{', '.join(METHODS)}")
    return names, {m: "not computed: not among --moduli" for m in METHODS if m not in names}


def _first_frame(first, law, moduli="auto") -> dict:
    """The first frame read as a packing: its Table 1 quantities and its initial moduli by
    the hypotheses of ``granmech moduli --method all`` (Pa; :func:`moduli_methods` says
    which), at the tangent the command takes (the law's initial state on the detected
    contacts)."""
    from ..hypotheses.registry import METHODS, estimate_moduli, tangent_state
    from .report_info import packing_info

    pk, cs, state = tangent_state(first, None, None, law)
    chosen, left_out = moduli_methods(moduli, pk.n_particles)
    result = {}
    for method in METHODS:
        if method not in chosen:
            result[method] = {"error": left_out[method]}
            continue
        try:
            result[method] = dict(estimate_moduli(pk, cs, state, law, method).moduli)
        except GranmechError as exc:  # (a hypothesis that has no answer here says why)
            result[method] = {"error": str(exc)}
    return {"packing": packing_info(pk, cs, state), "moduli": result}


def _write_json(path: str, value) -> str:
    import json

    with open(path, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=1, default=float)
    return path


def _pressure_sentence(frames: list[dict]) -> str:
    diffs = [f["pressure_difference"] for f in frames if np.isfinite(f["pressure_difference"])]
    if not diffs:
        return "<p>No pressure file given: the stress is that of the dumped contacts alone.</p>"
    worst = max(diffs)
    verdict = ("the dumped forces are those of the code's stress" if worst <= 1e-9 else
               "more than round-off: were the frames dumped at the end of a running step (docs/dem.md)?")
    return (f"<p>The stress of the dumped contacts against the code's own pressure tensor: largest relative "
            f"difference {worst:.2g} over {len(diffs)} frames ({verdict}).</p>")


def _report(out: str, particles: str, contacts: str, law, result: dict) -> list[str]:
    """``DIR/report.html``: the curves of the run and of uniform strain (Fig. 2 of the
    paper's kind), the first frame's Table 1 row and moduli; the figure's files."""
    import html

    from .figures import fig2_stress_strain
    from .pages import embed, html_table, write_html

    keys = ("increment", "axial_strain", "stress_ratio", "volumetric_strain")
    curves = {name: {k: np.array([r[k] for r in rows]) for k in keys}
              for name, rows in (("DEM", result["dem"]), *result["paths"].items())}
    dim = result["packing"].get("dim", 3)
    figure = fig2_stress_strain(curves, os.path.join(out, "figures"), dim=dim,
                                title="The DEM run (dashed) and the hypotheses along its strain path")
    info = result["packing"]
    table1 = html_table(["particles", "contact pairs", "coordination number", "void ratio", "rattlers"],
                        [[info["n_particles"], info["n_contact_pairs"], info["coordination_number"],
                          info["void_ratio"], info["rattlers"]]])
    names = sorted({k for m in result["moduli"].values() for k in m if k != "error"})
    shown = [k for k in ("E_xx", "E_yy", "E_zz", "G_yz", "G_zx", "G_xy") if k in names]
    rows = [[method] + ([m["error"]] + [""] * (len(shown) - 1) if "error" in m else [m[k] / 1e6 for k in shown])
            for method, m in result["moduli"].items()]
    last_dem = result["dem"][-1]
    last = ", ".join(f"{rows[-1]['stress_ratio']:.4g} under {m}" + ("" if len(rows) == result["frames"] else
                                                                   f" (at frame {len(rows) - 1}, where it failed)")
                     for m, rows in result["paths"].items())
    parts = [f"<h1>granmech analyze-dem</h1><p>{html.escape(os.path.basename(particles))} and "
             f"{html.escape(os.path.basename(contacts))}: {result['frames']} frames, {law.name} law for the "
             f"hypotheses.  At the last frame (axial strain {100 * last_dem['axial_strain']:.3g} %) the "
             f"stress ratio is {last_dem['stress_ratio']:.4g} in the run, {last}; "
             f"{100 * last_dem['sliding_fraction']:.3g} % of the run's contacts slide.</p>",
             "<p>" + "; ".join(f"{html.escape(m)}: {html.escape(s)}" for m, s in result["status"].items()) + "."
             + (" (Where a hypothesis fails is a threshold event -- its smallest increment losing too many "
                "contacts at once -- that round-off can move by a few frames: read it as about there; "
                "docs/dem.md.)" if any(s != "followed every frame" for s in result["status"].values()) else "")
             + "</p>",
             _pressure_sentence(result["contacts"]),
             f"<p><b>Note:</b> {html.escape(result['note'])}</p>" if result.get("note") else "",
             "<h2>Stress-strain path: the run and the hypotheses along its strain</h2>", embed(figure[0]),
             "<h2>The paper's stages on the run's curve</h2><p>Stage 1 the isotropic start, 3 the onset of "
             "dilation, 4 95 % of the peak stress ratio, 2 midway (stages.json); each at the first frame that "
             "reaches its stress ratio, with the statistics of frames.csv there.</p>", _stage_table(result, dim),
             "<h2>The contact network, frame by frame</h2><p>rho of Eq. 23; fabric: the contact-normal "
             "fabric tensor's axial over lateral component; zeta (Eqs. 18-19) of the displacement field from "
             "the frame before; Lambda (Eq. 22) of the particle stresses (frames.csv).</p>",
             html_table(["frame", "timestep", "contacts", "Z", "fabric axial/lateral", "rho mean", "rho IQR",
                         "zeta std (%)", "rotation std (rad)", "Lambda axial std"],
                        [[r["increment"], r["timestep"], r["contacts"], r["coordination_number"],
                          r["fabric_axial_over_lateral"], r["rho_mean"], r["rho_iqr"], r["zeta_std"],
                          r["rotation_increment_std"], r[f"lambda_{'xyz'[dim - 1] * 2}_std"]]
                         for r in result["contacts"]]),
             "<h2>The first frame as a packing (Table 1)</h2>", table1,
             "<h2>Initial moduli of the first frame by hypothesis (MPa)</h2>",
             html_table(["method", *shown], rows)]
    return [*figure, write_html(os.path.join(out, "report.html"), "granmech analyze-dem", parts)]


__all__ = ["COLUMNS", "FRAME_COLUMNS", "LOCAL_MODULI_PARTICLES", "PATH_METHODS", "SIMULATION_MODULI_PARTICLES", "analyze_dem", "dem_stages",
           "moduli_methods", "displacement_between", "frame_contacts", "strain_increment"]
