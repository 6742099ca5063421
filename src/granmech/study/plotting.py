"""The figures' shared machinery: the resolution and the methods' styles, a
:class:`matplotlib.figure.Figure` laid out so that its text stays legible in the report
(:func:`shown_text_px`, :data:`MIN_TEXT_PX`, :data:`REPORT_WIDTH_PX`), the writer of a
figure's PNG, SVG and CSV, and the checks of the arrays a figure is given.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from ..runtime.csvfiles import write_rows
from ..errors import require


#: Resolution of the PNG files (dots per inch).
DPI = 150

#: Order in which methods are drawn; the first present is the "primary" of Figs. 3b-9.
METHOD_ORDER = ("simulation", "uniform-strain")

#: Uniform strain as symbols, the simulation as a line (caption of the paper's Fig. 2).
_STYLE = {"simulation": {"linestyle": "-", "marker": ""},
          "uniform-strain": {"linestyle": "none", "marker": "o", "markerfacecolor": "none", "markersize": 5}}

_MARKERS = ("o", "s", "^", "D", "v", "x")

#: Widest a figure is shown (px): the column of the study's report (its page style, body
#: ``max-width: 1250px`` less 12 px of padding each side); a wider PNG is scaled down
#: to it, its text with it.
REPORT_WIDTH_PX = 1226

#: Smallest font size (px, the em) any text of a figure may have once shown at most
#: :data:`REPORT_WIDTH_PX` wide (:func:`shown_text_px`).
MIN_TEXT_PX = 10.0


# ---------------------------------------------------------------- shared helpers
def _figure(nrows: int = 1, ncols: int = 1, panel: tuple[float, float] = (4.0, 3.0), polar: bool = False,
            margins: tuple[float, float, float, float] = (0.9, 0.25, 0.6, 0.6), gaps: tuple[float, float] = (0.9, 0.9)):
    """A pyplot-free figure with a (nrows, ncols) array of axes.

    Sizes are in inches: ``panel`` (width, height) of every axes, ``margins`` (left,
    right, bottom, top) around them and ``gaps`` (between columns, between rows).  A
    fixed layout rather than matplotlib's constrained one, which doubles the drawing
    time.
    """
    from matplotlib.figure import Figure  # saved without pyplot: no backend, no global state

    (w, h), (left, right, bottom, top), (wgap, hgap) = panel, margins, gaps
    width = left + right + ncols * w + (ncols - 1) * wgap
    height = bottom + top + nrows * h + (nrows - 1) * hgap
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        wspace=wgap / w, hspace=hgap / h)
    axes = fig.subplots(nrows, ncols, squeeze=False, subplot_kw={"projection": "polar"} if polar else None)
    if not polar:
        for ax in axes.flat:  # few ticks, and powers of ten for tiny strains and displacements
            ax.locator_params(nbins=6)
            ax.ticklabel_format(style="sci", scilimits=(-2, 4), useMathText=True)
    return fig, axes


def shown_text_px(fig, dpi: float = DPI, width_px: float = REPORT_WIDTH_PX) -> float:
    """The smallest font size (px) of the visible text of ``fig`` once shown at most
    ``width_px`` wide.

    A figure saved at ``dpi`` is ``W * dpi`` px wide (W its width in inches); a page
    that shows it in a narrower column scales it by ``width_px / (W * dpi)``, and a text
    of ``s`` points becomes ``s * dpi / 72`` times that scale in px.  Texts that are
    empty or hidden (or in a hidden axes) do not count; inf when nothing is shown.
    """
    from matplotlib.text import Text

    width = fig.get_figwidth() * dpi
    scale = min(1.0, width_px / width)
    sizes = [t.get_fontsize() for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible())]
    return min(sizes, default=np.inf) * dpi / 72.0 * scale


def _save(fig, out_dir: str, name: str, header: list[str], rows) -> list[str]:
    """Write ``fig`` as NAME.png (DPI) and NAME.svg and its data as NAME.csv; return the paths."""
    import matplotlib

    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, name)
    paths = [base + ".png", base + ".svg", base + ".csv"]
    fig.savefig(paths[0], dpi=DPI)
    with matplotlib.rc_context({"svg.hashsalt": "granmech"}):  # fixed ids and no date: same data, same file
        fig.savefig(paths[1], metadata={"Date": None})
    write_rows(paths[2], header, rows)  # a missing value (NaN) as an empty cell
    return paths


def _arrays(entry: Mapping, keys: tuple[str, ...], where: str) -> list[np.ndarray]:
    """The arrays ``entry[key]`` as floats; they must all have the same first length."""
    require(isinstance(entry, Mapping), f"{where}: expected a mapping with keys {', '.join(keys)}")
    missing = [k for k in keys if k not in entry]
    require(not missing, f"{where}: missing {', '.join(missing)}")
    out = [np.asarray(entry[k], dtype=float) for k in keys]
    lengths = {k: (a.shape[0] if a.ndim else 0) for k, a in zip(keys, out)}
    require(len(set(lengths.values())) == 1,
            f"{where}: arrays of different lengths ({', '.join(f'{k}: {n}' for k, n in lengths.items())})")
    require(next(iter(lengths.values())) > 0, f"{where}: no data")
    return out


def _nonempty(mapping: Mapping, what: str) -> None:
    require(isinstance(mapping, Mapping) and len(mapping) > 0, f"{what}: nothing to plot (give at least one entry)")


def _vectors(value, where: str, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    require(a.ndim == 2 and a.shape[1] in dims and a.shape[0] > 0,
            f"{where}: expected an array of shape (n, {' or '.join(map(str, dims))}), got {a.shape}")
    return a


def _plane(dim: int) -> tuple[int, int]:
    """Components drawn in a plane: (x, y) in 2D, the x-z projection in 3D."""
    return (0, 1) if dim == 2 else (0, 2)


def _axial(dim: int) -> str:
    return "yy" if dim == 2 else "zz"


def _stage_name(numbers) -> str:
    """'stage 2' or, for stages on one increment, 'stages 3, 4'."""
    numbers = list(numbers)
    return f"stage {numbers[0]}" if len(numbers) == 1 else "stages " + ", ".join(map(str, numbers))


def _direction_ticks(ax, dim: int) -> None:
    """Angular ticks of a polar panel, naming the axes of the drawing plane."""
    vertical = "y" if dim == 2 else "z"
    names = {0: "0° (x)", 90: f"90° ({vertical})", 180: "180° (-x)", 270: f"270° (-{vertical})"}
    degrees = np.arange(0, 360, 45)
    ax.set_xticks(np.radians(degrees), [names.get(int(g), f"{g}°") for g in degrees], fontsize="x-small")


def _stats_label(label: str, values: np.ndarray, unit: str = "") -> str:
    return f"{label}: mean {values.mean():.3g}{unit}, std {values.std():.3g}{unit}"


def _distributions(ax, values: Mapping[str, np.ndarray], xlabel: str, bins: int, unit: str = "",
                   outside: bool = False) -> None:
    """Frequency polygons (% of particles per bin) of every entry, on common bins; the
    legend (each entry's mean and std) inside the axes, or right of it (``outside``)."""
    pooled = np.concatenate(list(values.values()))
    edges = np.histogram_bin_edges(pooled, bins=bins)
    centres = 0.5 * (edges[:-1] + edges[1:])
    for k, (label, v) in enumerate(values.items()):
        counts, _ = np.histogram(v, bins=edges)
        ax.plot(centres, 100.0 * counts / v.size, marker=_MARKERS[k % len(_MARKERS)], markersize=4,
                label=_stats_label(label, v, unit))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("particles (%)")
    if outside:
        ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    else:
        ax.legend(fontsize="x-small", framealpha=0.8)


def _per_particle_rows(columns: Mapping[str, list[np.ndarray]]):
    """CSV rows ``label, particle, values...`` from {label: [column arrays of shape (N,)]}."""
    for label, cols in columns.items():
        for n, values in enumerate(zip(*cols)):
            yield [label, n, *(float(v) for v in values)]


def _finite_values(values: Mapping, where: str) -> dict[str, np.ndarray]:
    _nonempty(values, where)
    out = {}
    for label, v in values.items():
        a = np.asarray(v, dtype=float).ravel()
        require(a.size > 0, f"{where}: {label}: no values")
        require(bool(np.all(np.isfinite(a))), f"{where}: {label}: {int(np.sum(~np.isfinite(a)))} values are not finite")
        out[label] = a
    return out
