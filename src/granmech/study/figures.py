"""Figures of the paper (Figs. 2-7, 9-10), from plain arrays or from a run folder.

One function per figure takes plain arrays (mappings of arrays, keyed by method or by
stage label), draws it with matplotlib and writes it into ``out_dir`` as
``NAME.png`` (150 dpi), ``NAME.svg`` and ``NAME.csv`` -- the numbers drawn, so that a
figure can be replotted elsewhere -- and returns those three paths:

========================  ==================================================  =========
function (file NAME)      what                                                paper
========================  ==================================================  =========
:func:`fig2_stress_strain`  stress ratio and volumetric strain vs axial strain  Fig. 2
:func:`fig3a_contacts`      % contacts sliding and lost vs stress ratio         Fig. 3a
:func:`fig3b_normals`       rose diagrams of active contact normals             Fig. 3b
:func:`fig4_displacements`  incremental displacements and their linear fit      Fig. 4
:func:`fig5_zeta`           distribution of zeta (Eqs. 18-19)                   Fig. 5
:func:`fig6_rotations`      distribution of particle rotation increments        Fig. 6
:func:`fig7_lambda`         distributions of Lambda_ij (Eq. 22)                 Fig. 7
:func:`fig9_rho`            rho (Eq. 23) against the contact normal direction   Figs. 9-10
:func:`fig_hypotheses`      initial moduli of the hypotheses vs the simulation  (none)
========================  ==================================================  =========

:func:`granmech.study.run_figures.plot_run` draws all of them for a run folder
(:mod:`granmech.runs.runner`), from the tables and stages of
:func:`granmech.study.run_analysis.analyze_run` (computed first when missing) and the
stored increments, into ``<run>/figures/`` by default.

Conventions of the driver: axial is y in 2D and z in 3D; 3D vector fields and
directions are shown projected on the x-z plane (the plane of the axial direction).
Figs. 3b-9 show the simulation (the uniform-strain method when the run has no
simulation); Fig. 9 draws the uniform-strain run's rho at the same stage over it.  An
increment field (displacements, rotation increments) at a stage is the field of the
increment that ends there; a stage at the start state (increment 0), which ends no
increment, shows the field of the first increment, leaving it; the labels name the
increment used.  Stages that fall on the same increment (a path shorter than
the paper's) share one curve, labelled e.g. "stages 3, 4 (increment 6)".

The figures are built on :class:`matplotlib.figure.Figure` objects, never through
pyplot, so that nothing is left open and no global figure state changes.  Their text
is at least :data:`MIN_TEXT_PX` tall once the study's report shows them (scaled down to
:data:`REPORT_WIDTH_PX` when wider; :func:`shown_text_px`): wide figures wrap their
panels into rows instead (Fig. 9: two per row; Fig. 7: one per row).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..analysis import contact_force_ratio, fabric_tensor, linear_fit, polar_histogram, rising_branch, zeta
from ..errors import require
from .plotting import (_STYLE, _arrays, _axial, _direction_ticks, _distributions, _figure, _finite_values, _nonempty,
                       _per_particle_rows, _plane, _save, _vectors)


# ---------------------------------------------------------------- Fig. 2, 3a: per-increment curves
def _curves(curves: Mapping, keys: tuple[str, ...], what: str) -> dict[str, list[np.ndarray]]:
    _nonempty(curves, what)
    return {m: _arrays(c, keys, f"{what}: {m}") for m, c in curves.items()}


def _mark_stages(ratio_ax, primary, marks: Mapping[str, int]) -> None:
    """Fig. 2's stage marks on the primary curve ``(increment, axial, ratio, volumetric)``."""
    inc, ea, ratio, _ = primary
    placed = []
    for label, index in marks.items():
        hit = np.flatnonzero(inc == index)
        if hit.size:
            point = (100 * ea[int(hit[0])], ratio[int(hit[0])])
        elif index == 0:
            point = (0.0, 1.0)  # the isotropic start, before the first increment
        else:
            continue
        ratio_ax.plot(*point, "k+", markersize=9)
        placed.append((label, point))
    # each label above its stage, on a leader line, staggered so that stages crowded
    # at small strains (a stiff start) stay legible
    x_end = max((p[0] for _, p in placed), default=0.0)
    for n, (label, point) in enumerate(placed):
        right = x_end > 0 and point[0] > 0.6 * x_end
        ratio_ax.annotate(label, point, textcoords="offset points", ha="right" if right else "left",
                          va="bottom", xytext=(-14 if right else 14, 14 + 13 * n), fontsize=9,
                          arrowprops={"arrowstyle": "-", "color": "0.4", "linewidth": 0.7})


def fig2_stress_strain(curves: Mapping[str, Mapping], out_dir: str, *, dim: int = 2,
                       marks: Mapping[str, int] | None = None,
                       title: str = "Stress-strain behaviour (symbols: uniform strain, line: simulation)") -> list[str]:
    """Fig. 2: stress ratio and volumetric strain against axial strain, every method.

    Parameters
    ----------
    curves : mapping method -> mapping
        Per method, arrays of shape (M,) (one entry per increment): ``increment``,
        ``axial_strain``, ``stress_ratio`` (sigma_axial / sigma_lateral) and
        ``volumetric_strain``; strains as fractions (-), compression positive.
    out_dir : str
    dim : {2, 3}
        Names the axial direction (y in 2D, z in 3D) in the labels.
    marks : mapping label -> increment, optional
        Increments marked (e.g. the stages) on the simulation's curve, or the first
        method's when there is no simulation.
    title : str
        The figure's title (the default names the paper's two methods).

    Returns
    -------
    list of str
        ``fig2_stress_strain.png``, ``.svg`` and ``.csv`` (one row per method and
        increment: strains in %).
    """
    data = _curves(curves, ("increment", "axial_strain", "stress_ratio", "volumetric_strain"), "fig2")
    ax_lab = _axial(dim)
    lat = "xx"
    fig, axes = _figure(1, 2, margins=(0.9, 0.25, 0.6, 0.5))
    ratio_ax, vol_ax = axes[0]
    rows = []
    for method, (inc, ea, ratio, ev) in data.items():
        style = _STYLE.get(method, {"linestyle": "--", "marker": ""})
        ratio_ax.plot(100 * ea, ratio, label=method, **style)
        vol_ax.plot(100 * ea, 100 * ev, label=method, **style)
        rows += [[method, int(i), 100 * a, r, 100 * v] for i, a, r, v in zip(inc, ea, ratio, ev)]
    primary = "simulation" if "simulation" in data else next(iter(data))
    if marks:
        _mark_stages(ratio_ax, data[primary], marks)
    # a curve that runs far past the primary one (the uniform strain model hardening
    # without failure) would squeeze it against the axis: show the primary's range
    # and say where the other ends
    reach = 100 * float(np.max(data[primary][1]))
    beyond = {m: (100 * float(np.max(ea)), float(ratio[np.argmax(ea)]))
              for m, (_, ea, ratio, _) in data.items() if m != primary and 100 * float(np.max(ea)) > 3 * reach}
    if beyond and reach > 0:
        for ax, column, floor in ((ratio_ax, 2, 1.0), (vol_ax, 3, 0.0)):
            shown = np.concatenate([(100.0 if column == 3 else 1.0) * c[column][100 * c[1] <= 1.3 * reach]
                                    for c in data.values()] + [np.array([floor])])
            low, high = float(shown.min()), float(shown.max())
            pad = 0.08 * max(high - low, 1e-12)
            ax.set_xlim(0.0, 1.3 * reach)
            ax.set_ylim(low - pad, high + pad)
        note = "; ".join(f"{m} continues to {e:.3g} % (stress ratio {r:.3g}): see the CSV"
                         for m, (e, r) in beyond.items())
        ratio_ax.text(0.02, 0.02, note, transform=ratio_ax.transAxes, fontsize="x-small", va="bottom")
    ratio_ax.set_xlabel(rf"axial strain $\varepsilon_{{{ax_lab}}}$ (%)")
    ratio_ax.set_ylabel(rf"stress ratio $\sigma_{{{ax_lab}}}/\sigma_{{{lat}}}$ (-)")
    vol_ax.set_xlabel(rf"axial strain $\varepsilon_{{{ax_lab}}}$ (%)")
    vol_ax.set_ylabel(r"volumetric strain $\varepsilon_v$ (%, compression +)")
    for ax in (ratio_ax, vol_ax):
        ax.legend(fontsize="small")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    header = ["method", "increment", "axial_strain_percent", "stress_ratio", "volumetric_strain_percent"]
    return _save(fig, out_dir, "fig2_stress_strain", header, rows)


def fig3a_contacts(curves: Mapping[str, Mapping], out_dir: str) -> list[str]:
    """Fig. 3a: percentage of contacts sliding and lost against the stress ratio.

    Parameters
    ----------
    curves : mapping method -> mapping
        Per method, arrays of shape (M,): ``increment``, ``stress_ratio`` (-),
        ``sliding_fraction`` and ``lost_fraction`` (fractions of the total: the
        contacts carrying force at the start, -).
    out_dir : str

    Returns
    -------
    list of str
        ``fig3a_contacts.png``, ``.svg`` and ``.csv`` (percentages).
    """
    data = _curves(curves, ("increment", "stress_ratio", "sliding_fraction", "lost_fraction"), "fig3a")
    fig, axes = _figure(1, 1, panel=(5.0, 3.6), margins=(0.8, 0.25, 0.6, 0.4))
    ax = axes[0, 0]
    rows = []
    for method, (inc, ratio, sliding, lost) in data.items():
        style = _STYLE.get(method, {"linestyle": "--", "marker": ""})
        ax.plot(ratio, 100 * sliding, color="C0", label=f"{method}: sliding", **style)
        ax.plot(ratio, 100 * lost, color="C3", label=f"{method}: lost", **style)
        rows += [[method, int(i), r, 100 * s, 100 * c] for i, r, s, c in zip(inc, ratio, sliding, lost)]
    ax.set_xlabel("stress ratio (axial / lateral) (-)")
    ax.set_ylabel("contacts (%)")
    ax.set_ylim(0.0, max(5.0, 1.1 * max(100 * max(s.max(), c.max()) for _, _, s, c in data.values())))
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("Contacts sliding and lost (% of the contacts at the start)")
    return _save(fig, out_dir, "fig3a_contacts", ["method", "increment", "stress_ratio", "sliding_percent",
                                                  "lost_percent"], rows)


# ---------------------------------------------------------------- Fig. 3b: contact normals
def fig3b_normals(normals: Mapping[str, np.ndarray], out_dir: str, *, method: str = "simulation",
                  bins: int = 36) -> list[str]:
    """Fig. 3b: rose diagrams of the directions of active contact normals per stage.

    Each contact counts at theta and theta + 180 deg (a normal is an axis).  The
    fractions are of the first stage's active contacts: they sum to 1 at the first
    stage and to N_k / N_1 at stage k, so that contacts lost along a direction show as
    a shorter rose there, not as a redistribution.  The title gives the principal
    values of the fabric tensor ``<n (x) n>`` (:func:`granmech.analysis.fabric_tensor`).

    Parameters
    ----------
    normals : mapping stage label -> ndarray, shape (C, d)
        Unit normals of the active contacts.  For d = 3 the rose is of their
        projections on the x-z plane; the fabric tensor is the full 3D one.
    out_dir : str
    method : str
        Named in the title.
    bins : int
        Direction bins over 360 deg.

    Returns
    -------
    list of str
        ``fig3b_normals.png``, ``.svg`` and ``.csv`` (stage, bin edges in degrees,
        fraction, number of active contacts).
    """
    _nonempty(normals, "fig3b")
    arrays = {label: _vectors(n, f"fig3b: {label}") for label, n in normals.items()}
    dim = next(iter(arrays.values())).shape[1]
    fig, axes = _figure(1, len(arrays), panel=(3.4, 3.4), polar=True,
                        margins=(0.7, 0.7, 0.4, 1.25 if dim == 2 else 1.5), gaps=(1.4, 0.0))
    rows = []
    first = len(next(iter(arrays.values())))
    for ax, (label, n) in zip(axes[0], arrays.items()):
        a, b = _plane(n.shape[1])
        edges, fraction = polar_histogram(n[:, [a, b]], bins=bins)
        fraction = fraction * len(n) / max(first, 1)  # of the first stage's contacts: losses show
        ax.bar(edges[:-1], fraction, width=np.diff(edges), align="edge", edgecolor="k", linewidth=0.4)
        principal = np.sort(np.linalg.eigvalsh(fabric_tensor(n)))[::-1]
        where = "" if n.shape[1] == 2 else "\n(x-z projection of the 3D normals)"
        ax.set_title(f"{label}: {len(n)} contacts{where}\nfabric principal values "
                     + ", ".join(f"{v:.3f}" for v in principal), fontsize="small")
        _direction_ticks(ax, n.shape[1])
        ax.tick_params(axis="y", labelsize="x-small")
        ax.set_rlabel_position(67.5)
        rows += [[label, np.degrees(lo), np.degrees(hi), f, len(n)]
                 for lo, hi, f in zip(edges[:-1], edges[1:], fraction)]
    fig.suptitle(f"Contact normal distribution, active contacts ({method}); radius: fraction of the "
                 f"first stage's contacts per {360 / bins:g}° bin (-)", fontsize="medium")
    return _save(fig, out_dir, "fig3b_normals",
                 ["stage", "theta_low_deg", "theta_high_deg", "fraction", "active_contacts"], rows)


# ---------------------------------------------------------------- Figs. 4, 5: displacement fields
def _fields(fields: Mapping, what: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    _nonempty(fields, what)
    out = {}
    for label, entry in fields.items():
        pos, disp = _arrays(entry, ("positions", "displacement"), f"{what}: {label}")
        _vectors(pos, f"{what}: {label}: positions")
        require(pos.shape == disp.shape, f"{what}: {label}: positions {pos.shape} and displacement "
                f"{disp.shape} must have the same shape")
        out[label] = (pos, disp)
    return out


def fig4_displacements(fields: Mapping[str, Mapping], out_dir: str, *, method: str = "simulation") -> list[str]:
    """Fig. 4: incremental displacement field and its least-squares linear fit (Eq. 17).

    One row per stage: the field (left) and the fit of
    :func:`granmech.analysis.linear_fit` (right), drawn at the same arrow scale,
    which differs between stages (as in the paper).

    Parameters
    ----------
    fields : mapping stage label -> mapping
        ``positions`` (N, d): particle centroids at the start of the increment (m);
        ``displacement`` (N, d): the increment's displacements (m).  For d = 3 the
        x-z projection is drawn (the fit is the full 3D one).
    out_dir : str
    method : str
        Named in the titles.

    Returns
    -------
    list of str
        ``fig4_displacements.png``, ``.svg`` and ``.csv`` (stage, particle, positions,
        displacements and fitted displacements, every component, m).
    """
    data = _fields(fields, "fig4")
    fig, axes = _figure(len(data), 2, panel=(3.8, 3.8), margins=(0.9, 0.25, 0.6, 0.9), gaps=(0.9, 1.0))
    rows = []
    for row_axes, (label, (pos, disp)) in zip(axes, data.items()):
        d = pos.shape[1]
        a, b = _plane(d)
        _, fitted = linear_fit(pos, disp)
        peak = max(np.abs(disp[:, [a, b]]).max(), np.abs(fitted[:, [a, b]]).max())
        spacing = np.sqrt(np.ptp(pos[:, a]) * np.ptp(pos[:, b]) / len(pos))
        scale = peak / (1.5 * spacing) if peak > 0 else 1.0  # the longest arrow: 1.5 particle spacings
        for ax, field, name in zip(row_axes, (disp, fitted), (method, "linear LS fit (Eq. 17)")):
            ax.quiver(pos[:, a], pos[:, b], field[:, a], field[:, b], angles="xy", scale_units="xy", scale=scale,
                      width=0.004)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)" if d == 2 else "z (m)")
            ax.set_title(f"{label}: {name}\nlongest arrow {peak:.3g} m" + ("" if d == 2 else ", x-z projection"),
                         fontsize="small")
        rows += [[label, n, *p, *u, *f] for n, (p, u, f) in enumerate(zip(pos, disp, fitted))]
    fig.suptitle("Incremental displacement fields and their linear least-squares approximation")
    comps = "xyz"[: next(iter(data.values()))[0].shape[1]]
    header = ["stage", "particle", *comps, *(f"du_{c}" for c in comps), *(f"fit_{c}" for c in comps)]
    return _save(fig, out_dir, "fig4_displacements", header, rows)


def fig5_zeta(fields: Mapping[str, Mapping], out_dir: str, *, method: str = "simulation",
              bins: int = 20) -> list[str]:
    """Fig. 5: frequency distribution (% of particles) of zeta (Eqs. 18-19) per stage.

    Parameters
    ----------
    fields : mapping stage label -> mapping
        As for :func:`fig4_displacements`: ``positions`` (N, d) at the start of the
        increment (m) and its ``displacement`` (N, d) (m).
    out_dir : str
    method : str
    bins : int
        Common bins over all stages.

    Returns
    -------
    list of str
        ``fig5_zeta.png``, ``.svg`` and ``.csv`` (stage, particle, zeta in %).
    """
    data = _fields(fields, "fig5")
    values = {label: zeta(pos, disp) for label, (pos, disp) in data.items()}
    fig, axes = _figure(1, 1, panel=(5.5, 3.6), margins=(0.8, 0.25, 0.6, 0.4))
    _distributions(axes[0, 0], values, r"displacement variation coefficient $\zeta$ (%)", bins, unit="%")
    axes[0, 0].set_title(f"Distribution of zeta, Eqs. 18-19 ({method})")
    return _save(fig, out_dir, "fig5_zeta", ["stage", "particle", "zeta_percent"],
                 _per_particle_rows({k: [v] for k, v in values.items()}))


# ---------------------------------------------------------------- Figs. 6, 7: per-particle distributions
def fig6_rotations(rotations: Mapping[str, np.ndarray], out_dir: str, *, method: str = "simulation",
                   bins: int = 20) -> list[str]:
    """Fig. 6: frequency distribution (% of particles) of the particle rotation increments.

    Parameters
    ----------
    rotations : mapping stage label -> ndarray
        Rotation increments (rad): shape (N,) or (N, 1) -- the signed rotation about z
        of disks -- or (N, 3), of which the magnitude is shown.  All stages alike.
    out_dir : str
    method : str
    bins : int

    Returns
    -------
    list of str
        ``fig6_rotations.png``, ``.svg`` and ``.csv`` (stage, particle, rotation in rad).
    """
    _nonempty(rotations, "fig6")
    arrays = {label: np.asarray(r, dtype=float) for label, r in rotations.items()}
    shapes = {a.shape[1:] for a in arrays.values()}
    require(len(shapes) == 1 and shapes <= {(), (1,), (3,)},
            f"fig6: rotations must all have shape (N,), (N, 1) (2D) or (N, 3) (3D), got {sorted(shapes)}")
    spatial = shapes == {(3,)}
    values = _finite_values({label: np.linalg.norm(a, axis=1) if spatial else a.ravel()
                             for label, a in arrays.items()}, "fig6")
    xlabel = (r"rotation increment magnitude $|\Delta\omega|$ (rad)" if spatial
              else r"rotation increment $\Delta\omega_z$ (rad, counter-clockwise +)")
    fig, axes = _figure(1, 1, panel=(5.5, 3.6), margins=(0.8, 0.25, 0.6, 0.4))
    _distributions(axes[0, 0], values, xlabel, bins, unit=" rad")
    # the paper's "rotations omega" at a stage are read as the rotations of the stage's
    # load increment: at stage 1 (the isotropic state) accumulated rotations are zero
    # by definition, while the paper's Fig. 6 shows a spread there
    axes[0, 0].set_title(f"Distribution of particle rotation increments at each stage's load step ({method})",
                         fontsize="medium")
    return _save(fig, out_dir, "fig6_rotations", ["stage", "particle", "rotation_rad"],
                 _per_particle_rows({k: [v] for k, v in values.items()}))


def fig7_lambda(lambdas: Mapping[str, np.ndarray], out_dir: str, *, method: str = "simulation",
                bins: int = 20) -> list[str]:
    """Fig. 7: distributions of the particle stress deviations Lambda_ij (Eq. 22).

    One panel per component, one above the other: xx, yy, xy in 2D; xx, zz, xz in 3D
    (the axial plane); each stage's mean and standard deviation beside it.

    Parameters
    ----------
    lambdas : mapping stage label -> ndarray, shape (N, d, d)
        Lambda of every particle (:func:`granmech.analysis.stress_deviation`) (-).
    out_dir : str
    method : str
    bins : int

    Returns
    -------
    list of str
        ``fig7_lambda.png``, ``.svg`` and ``.csv`` (stage, particle, the three
        components).
    """
    _nonempty(lambdas, "fig7")
    arrays = {label: np.asarray(v, dtype=float) for label, v in lambdas.items()}
    dims = {a.shape[1:] for a in arrays.values()}
    require(len(dims) == 1 and dims.pop() in ((2, 2), (3, 3)),
            "fig7: Lambda must have shape (N, d, d) with d = 2 or 3, the same for every stage")
    d = next(iter(arrays.values())).shape[1]
    a, b = _plane(d)
    comps = [(a, a), (b, b), (a, b)]
    names = ["xyz"[i] + "xyz"[j] for i, j in comps]
    fig, axes = _figure(3, 1, panel=(5.6, 2.6), margins=(0.8, 3.7, 0.6, 0.85), gaps=(0.0, 0.85))
    columns = {}
    for ax, (i, j), name in zip(axes[:, 0], comps, names):
        values = _finite_values({label: v[:, i, j] for label, v in arrays.items()}, f"fig7: {name}")
        _distributions(ax, values, rf"$\Lambda_{{{name}}}$ (-)", bins, outside=True)
        ax.set_title(rf"$\Lambda_{{{name}}}$ ({method})")
        for label, v in values.items():
            columns.setdefault(label, []).append(v)
    fig.suptitle("Distribution of particle stress deviations, Eq. 22")
    return _save(fig, out_dir, "fig7_lambda", ["stage", "particle", *(f"lambda_{n}" for n in names)],
                 _per_particle_rows(columns))


# ---------------------------------------------------------------- Fig. 9 (10): contact force ratio
def _rho(entry: Mapping, where: str, friction_coefficient: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(angle of the normal in the drawing plane (rad), rho) of the contacts of one stage."""
    normal, fn, ft = _arrays(entry, ("normal", "normal_force", "tangential_force"), where)
    _vectors(normal, f"{where}: normal")
    require(ft.shape == normal.shape, f"{where}: tangential_force {ft.shape} must have the shape of normal "
            f"{normal.shape}")
    a, b = _plane(normal.shape[1])
    theta = np.mod(np.arctan2(normal[:, b], normal[:, a]), 2 * np.pi)
    return theta, contact_force_ratio(normal, fn, ft, friction_coefficient)


def rho_radius(rho) -> np.ndarray:
    """The radius at which :func:`fig9_rho` draws rho: a symmetric log scale.

    ``rho`` itself for ``|rho| <= 1`` (the paper's range, between its circles at
    rho = -1 and +1) and ``sign(rho) (1 + log10 |rho|)`` beyond, so that the bonded
    contacts whose f_n tends to 0 (rho of hundreds, Eq. 23) stay on the figure without
    squeezing the others onto one circle.  Continuous and increasing; NaN stays NaN.
    """
    rho = np.asarray(rho, dtype=float)
    size = np.abs(rho)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(size <= 1.0, rho, np.sign(rho) * (1.0 + np.log10(np.maximum(size, 1.0))))


def _signed(value: float) -> str:
    """A tick label of rho: 0, +1, -10, +100, then powers of ten."""
    if value == 0:
        return "0"
    sign = "+" if value > 0 else "\N{MINUS SIGN}"
    exponent = round(np.log10(abs(value)))
    return sign + (f"{abs(value):g}" if exponent <= 2 else f"10$^{{{exponent}}}$")


def _rho_panel(ax, label: str, theta, rho, ref, ref_entry: Mapping, levels, limits, dim: int, method: str,
               reference_method: str) -> list:
    """One stage's polar panel of :func:`fig9_rho` (``ref``: the reference's (theta, rho)
    or None); returns its CSV rows."""
    circle = np.linspace(0, 2 * np.pi, 181)
    rows = []
    for level in levels:
        ax.plot(circle, np.full_like(circle, rho_radius(level)), color="0.5", linewidth=0.7,
                linestyle="--" if abs(level) <= 1 else ":")
    ok = np.isfinite(rho)
    ax.plot(np.concatenate([theta[ok], theta[ok] + np.pi]), np.tile(rho_radius(rho[ok]), 2), "o",
            markersize=2.5, color="C0", label=method)
    rows += [[method, label, c, np.degrees(theta[c]), rho[c]] for c in np.flatnonzero(ok)]
    title = f"{label}\n{int(ok.sum())} of {len(rho)} contacts with $f_n > 0$"
    if ok.any():  # (a contact sliding on the Coulomb cone is at |rho| = 1 up to round-off)
        title += (f", {int(np.sum(np.abs(rho[ok]) > 1 + 1e-9))} with |ρ| > 1\n"
                  f"ρ from {rho[ok].min() + 0.0:.3g} to {rho[ok].max() + 0.0:.3g}")
    if ref is not None:
        rt, rr = ref
        rok = np.isfinite(rr)
        both_t = np.concatenate([rt[rok], rt[rok] + np.pi])
        ax.plot(both_t, np.tile(rho_radius(rr[rok]), 2), ".", color="C3", markersize=3, label=reference_method)
        rows += [[reference_method, label, c, np.degrees(rt[c]), rr[c]] for c in np.flatnonzero(rok)]
        inc = ref_entry.get("increment")
        if inc is not None:
            title += f"; {reference_method}: increment {inc}"
    ax.set_rlim(*limits)
    ax.set_rticks([float(rho_radius(v)) for v in levels], [_signed(v) for v in levels], fontsize="x-small")
    for tick in ax.get_yticklabels():  # legible over the points
        tick.set_bbox({"facecolor": "white", "alpha": 0.75, "edgecolor": "none", "pad": 0.6})
    ax.yaxis.set_zorder(4)
    ax.yaxis.grid(False)  # the circles drawn above stand for it
    ax.set_rlabel_position(112.5)
    _direction_ticks(ax, dim)
    ax.set_title(title, fontsize="small")
    return rows


def fig9_rho(contacts: Mapping[str, Mapping], out_dir: str, *, friction_coefficient: float | None = None,
             reference: Mapping[str, Mapping] | None = None, method: str = "simulation",
             reference_method: str = "uniform-strain") -> list[str]:
    """Figs. 9-10: contact force ratio rho (Eq. 23) against the contact normal direction.

    Polar plots, one per stage (two per row): the radius is rho on the symmetric log
    scale of :func:`rho_radius` -- linear between the dashed circles at rho = -1, 0,
    +1 (the paper's), logarithmic beyond, with dotted circles at +-10, +-100, ... --
    so that a few bonded contacts near f_n = 0, whose rho runs into the hundreds, do
    not push every other contact onto one circle; each title gives the range of rho
    and how many contacts lie beyond |rho| = 1.  Every contact is drawn at the
    direction of its normal and the opposite one (rho is the same seen from either
    particle).  ``reference`` (the uniform-strain run) is drawn over them as smaller
    points of another colour: its rho depends on the direction almost alone, so they
    trace a line (the paper's continuous curve).  Contacts with f_n <= 0 -- lost, or
    bonded contacts in tension -- have no rho
    (:func:`granmech.analysis.contact_force_ratio`) and are left out.

    Parameters
    ----------
    contacts : mapping stage label -> mapping
        ``normal`` (C, d) unit normals, ``normal_force`` (C,) (N; N/m in 2D),
        ``tangential_force`` (C, d) (N; N/m in 2D), as stored in the increments.  In
        3D the direction drawn is that of the normal's x-z projection and f_s = |f_t|.
    out_dir : str
    friction_coefficient : float, optional
        tan phi_mu for frictional contacts; None for bonded ones, where rho = f_s / f_n
        (Eq. 23, Fig. 10).
    reference : mapping stage label -> mapping, optional
        Same keys for the reference method at the same stages (labels must be among
        those of ``contacts``); an optional ``increment`` names its increment.
    method, reference_method : str

    Returns
    -------
    list of str
        ``fig9_rho.png``, ``.svg`` and ``.csv`` (method, stage, contact, direction of
        the normal in degrees, rho -- every value, unscaled; each contact once).
    """
    _nonempty(contacts, "fig9")
    reference = reference or {}
    unknown = [k for k in reference if k not in contacts]
    require(not unknown, f"fig9: reference stages {unknown} are not among the stages {list(contacts)}")
    data = {label: _rho(e, f"fig9: {label}", friction_coefficient) for label, e in contacts.items()}
    ref = {label: _rho(e, f"fig9: reference {label}", friction_coefficient) for label, e in reference.items()}
    finite = np.concatenate([r[np.isfinite(r)] for _, r in (*data.values(), *ref.values())] + [np.zeros(1)])
    lo, hi = min(-2.0, float(rho_radius(finite.min())) - 0.4), max(1.5, float(rho_radius(finite.max())) + 0.25)
    if friction_coefficient is None:
        quantity = r"$\rho = f_s/f_n$ (bonded contacts, Eq. 23)"
    else:
        quantity = rf"$\rho = f_s/(f_n \tan\phi_\mu)$, $\tan\phi_\mu$ = {friction_coefficient:.3g} (Eq. 23)"
    dim = np.asarray(next(iter(contacts.values()))["normal"]).shape[1]
    ncols = min(2, len(data))
    nrows = -(-len(data) // ncols)
    fig, axes = _figure(nrows, ncols, panel=(3.4, 3.4), polar=True,
                        margins=(0.75, 0.75, 0.75, 1.85 if dim == 2 else 2.05), gaps=(1.5, 1.35))
    # the ticks of the radius: rho = -1, 0, +1 and the powers of ten beyond, inside the range
    decades = [10.0 ** k for k in range(1, 9)]
    levels = [v for v in (*(-d for d in decades[::-1]), -1.0, 0.0, 1.0, *decades)
              if lo + 0.3 < rho_radius(v) < hi - 0.15 or abs(v) <= 1]
    rows = []
    for ax, (label, (theta, rho)) in zip(axes.flat, data.items()):
        rows += _rho_panel(ax, label, theta, rho, ref.get(label), reference.get(label, {}), levels, (lo, hi), dim,
                           method, reference_method)
    for ax in list(axes.flat)[len(data):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    for ax in list(axes.flat)[1:len(data)]:  # a reference drawn at a later stage only
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", markerscale=2.5,
               frameon=False)
    where = "" if dim == 2 else "\ndirection: x-z projection of the normal; $f_s = |f_t|$ (unsigned)"
    fig.suptitle(f"Contact force ratio {quantity}{where}\nradius: ρ (-), linear between the dashed circles "
                 "ρ = −1, 0, +1,\nlogarithmic beyond (dotted circles at ±10, ±100, ...); the CSV holds every value",
                 fontsize="medium")
    return _save(fig, out_dir, "fig9_rho", ["method", "stage", "contact", "theta_deg", "rho"], rows)


# ---------------------------------------------------------------- beyond the paper
#: the estimates drawn against the simulation by :func:`fig_hypotheses`, in their order
HYPOTHESIS_ESTIMATES = ("uniform-strain", "static", "particle", "pair")


def fig_hypotheses(results: Mapping[str, Mapping[str, Mapping]], out_dir: str, *,
                   methods: tuple[str, ...] = HYPOTHESIS_ESTIMATES, name: str = "hypotheses_moduli") -> list[str]:
    """Initial moduli of the kinematic hypotheses relative to the simulation's.

    One panel per packing, one bar group per stiffness modulus (E_*, G_*), one bar per
    method: ``100 (est - sim) / sim``.  A method without a ``relative_difference``
    (it raised, e.g. ``static`` with sliding contacts) has no bars; its panel says so.

    Parameters
    ----------
    results : mapping, packing name -> method -> record
        A record holds ``relative_difference`` (modulus -> (est - sim)/sim) or ``error``.
    out_dir : str
    methods : tuple of str
        The methods drawn, in that order.

    Returns
    -------
    list of str
        NAME.png, NAME.svg and NAME.csv (packing, method, modulus, relative_difference_percent).
    """
    _nonempty(results, "packings")
    names = list(results)
    ncols = min(2, len(names))
    nrows = -(-len(names) // ncols)
    fig, axes = _figure(nrows, ncols, panel=(5.2, 3.0), margins=(0.9, 0.25, 0.6, 0.45), gaps=(0.8, 0.9))
    colors = {"uniform-strain": "C0", "static": "C3", "particle": "C2", "pair": "C1"}
    rows = []
    for k, packing in enumerate(names):
        ax = axes.flat[k]
        recs = results[packing]
        keys = []
        for m in methods:
            for key in (recs.get(m) or {}).get("relative_difference", {}):
                if key.startswith(("E_", "G_")) and key not in keys:
                    keys.append(key)
        x = np.arange(len(keys))
        width = 0.8 / max(1, len(methods))
        missing = []
        for j, m in enumerate(methods):
            rel = (recs.get(m) or {}).get("relative_difference")
            if not rel:
                missing.append(m)
                continue
            values = np.array([100.0 * rel.get(key, np.nan) for key in keys])
            ax.bar(x + (j - (len(methods) - 1) / 2) * width, values, width, label=m,
                   color=colors.get(m, f"C{4 + j}"))
            rows += [[packing, m, key, v] for key, v in zip(keys, values)]
        ax.axhline(0.0, color="k", linewidth=0.8)
        ax.set_xticks(x)
        ax.set_xticklabels(keys)
        ax.set_ylabel("(est - sim) / sim (%)")
        ax.set_title(packing, fontsize=10)
        if missing:
            ax.text(0.01, 0.02, "not computed: " + ", ".join(missing), transform=ax.transAxes, fontsize=8,
                    color="0.3")
        if k == 0:
            ax.legend(fontsize=8, ncol=2)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    return _save(fig, out_dir, name, ["packing", "method", "modulus", "relative_difference_percent"], rows)


#: the kinematic hypotheses' curves of :func:`fig_kinematic_curves`: colour and style
_KINEMATIC_STYLE = {"simulation": {"color": "k", "linestyle": "-", "linewidth": 2.0},
                    "uniform-strain": {"color": "C0", "linestyle": "none", "marker": "o", "markerfacecolor": "none",
                                       "markersize": 4},
                    "particle": {"color": "C2", "linestyle": "--"},
                    "pair": {"color": "C1", "linestyle": "-."}}


def fig_kinematic_curves(curves: Mapping[str, Mapping], out_dir: str, *, dim: int = 2,
                         failed: bool = True, name: str = "kinematic_curves") -> list[str]:
    """Stress-strain curves of the kinematic hypotheses beside the simulation's.

    Left: stress ratio against axial strain on a logarithmic strain axis (the
    hypotheses' strains are a fraction of the simulation's), up to the largest stress
    ratio of the hypotheses' runs without uniform strain (a curve that runs on is cut
    there; the CSV has all of it).  Right: the relative
    difference of each hypothesis' axial strain to the simulation's at the same stress
    ratio, ``100 (eps - eps_sim) / eps_sim``, on the rising branches, up to the
    simulation's largest stress ratio.

    Parameters
    ----------
    curves : mapping method -> mapping
        Per method, arrays of shape (M,): ``increment``, ``axial_strain``,
        ``stress_ratio`` (strains as fractions, compression positive); must hold
        ``simulation``.
    out_dir : str
    dim : {2, 3}
        Names the axial direction in the labels.
    failed : bool
        Whether the simulation's path ended in failure (its largest stress ratio is
        labelled "fails at"; else "largest").

    Returns
    -------
    list of str
        NAME.png, NAME.svg and NAME.csv (method, increment, axial_strain_percent, stress_ratio).
    """
    data = _curves(curves, ("increment", "axial_strain", "stress_ratio"), "kinematic curves")
    require("simulation" in data, "the kinematic curves are drawn against the simulation's: it is missing")
    ax_lab = _axial(dim)
    fig, axes = _figure(1, 2, panel=(4.4, 3.2), margins=(0.9, 0.25, 0.6, 0.5))
    curve_ax, gap_ax = axes[0]
    _, e_sim, r_sim = data["simulation"]
    reach = 100 * float(np.max(e_sim))
    r_rise, e_rise = rising_branch(r_sim, e_sim)
    levels = np.linspace(1.0, float(r_rise[-1]), 200)[1:]
    sim_at = np.interp(levels, r_rise, e_rise)
    top = max([float(np.max(c[2])) for m, c in data.items() if m not in ("simulation", "uniform-strain")]
              + [float(np.max(r_sim))])
    rows = []
    for method, (inc, ea, ratio) in data.items():
        style = _KINEMATIC_STYLE.get(method, {"linestyle": ":"})
        shown = (ea > 0) & (ratio <= 1.02 * top)
        curve_ax.plot(100 * ea[shown], ratio[shown], label=method, **style)
        rows += [[method, int(i), 100 * a, r] for i, a, r in zip(inc, ea, ratio)]
        if method == "simulation":
            continue
        r_rise, e_rise = rising_branch(ratio, ea)
        ok = levels <= r_rise[-1]
        here = np.interp(levels[ok], r_rise, e_rise)
        line = {key: v for key, v in style.items() if not key.startswith("marker")}
        if line.get("linestyle") == "none":
            line["linestyle"] = "-"
        gap_ax.plot(levels[ok], 100 * (here - sim_at[ok]) / sim_at[ok], label=method, **line)
    curve_ax.axhline(float(r_sim.max()), color="0.5", linewidth=0.7, linestyle=":")
    label = f" simulation {'fails at' if failed else 'largest'} {float(r_sim.max()):.3g}"
    curve_ax.text(0.02, float(r_sim.max()), label,
                  transform=curve_ax.get_yaxis_transform(), va="bottom", fontsize=8, color="0.3")
    curve_ax.set_xscale("log")
    curve_ax.set_xlim(right=1.5 * reach)
    curve_ax.set_ylim(1.0, 1.05 * top)
    curve_ax.set_xlabel(rf"axial strain $\varepsilon_{{{ax_lab}}}$ (%)")
    curve_ax.set_ylabel(r"stress ratio (-)")
    gap_ax.axhline(0.0, color="k", linewidth=0.8)
    gap_ax.set_xlabel("stress ratio (-)")
    gap_ax.set_ylabel(r"$(\varepsilon - \varepsilon_{sim}) / \varepsilon_{sim}$ (%)")
    for ax in (curve_ax, gap_ax):
        ax.legend(fontsize="small")
        ax.grid(alpha=0.3)
    fig.suptitle("Kinematic hypotheses against the simulation (same packing, same loading)")
    return _save(fig, out_dir, name, ["method", "increment", "axial_strain_percent", "stress_ratio"], rows)
