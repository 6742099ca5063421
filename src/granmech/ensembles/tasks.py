"""A sweep's task and where it runs: :func:`run_case` (a pure function of one case's
configuration that never raises: a failure is returned as data with its one-line
message), and :func:`lost_result`, the data of a case whose task did not come back.  The
backends it runs on are :mod:`granmech.runtime.backends`'.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
import time

from ..runs.config import config_from_dict
from ..errors import GranmechError
from ..runtime.interrupts import raise_if_interrupt
from .sweep_file import MODULI_METHODS, TABLE1


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("granmech")
    except Exception:  # noqa: BLE001 -- not installed: the source's version
        from ..version import __version__

        return __version__


def run_case(task: dict) -> dict:
    """Compute one case: its packing, Table 1 quantities, moduli and loading path.

    A pure function of ``task`` (``{"config": ..., "packing_path": ...}`` of a
    :class:`Case`); it never raises for a failed case (Ctrl-C aside): the failure is
    returned as ``status = "error"`` with its one-line message.

    Returns
    -------
    dict
        ``status`` ("ok" or "error"), ``error`` (the message, "" when ok), ``values``
        (column -> number or text: :data:`TABLE1`, ``<method>:<modulus>``,
        ``run:<method>:<quantity>``), ``wall_s`` (s) and ``version`` (granmech's).
    """
    t0 = time.perf_counter()
    try:
        values, status, error = _case_values(task["config"], task.get("packing_path")), "ok", ""
    except GranmechError as exc:
        values, status, error = {}, "error", " ".join(str(exc).split())
    except Exception as exc:  # noqa: BLE001 -- an unforeseen failure of one case is that case's
        raise_if_interrupt(exc)  # (Ctrl-C inside compiled code: not this case's failure)
        values, status, error = {}, "error", f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    return {"status": status, "error": error, "values": values, "wall_s": time.perf_counter() - t0,
            "version": _version()}


def _case_packing(config: dict, path: str | None, law):
    """(packing, contacts, state) of a case: generated as ``granmech pack`` does, or
    read as ``granmech moduli`` reads a file."""
    import numpy as np

    if "generate" in config["packing"]:
        from ..generation.compaction import generate_packing, make_radii

        g = config["packing"]["generate"]
        rng = None if g["polydispersity"] == 0 else np.random.default_rng(g["seed"])
        radii = make_radii(g["n"], g["dim"], g["diameter"], g["size_ratio"], g["small_fraction"],
                           g["polydispersity"], rng=rng)
        res = generate_packing(g["n"], g["dim"], radii, law, g["pressure"], seed=g["seed"],
                               initial_fraction=g["initial_fraction"], protocol=g["protocol"])
        return res.packing, res.contacts, res.state
    from ..contacts import detect_contacts
    from ..io import read_packing
    from ..laws import check_overlaps

    pf = read_packing(path)
    contacts = detect_contacts(pf.packing, config["packing"]["contact_tolerance"])
    if contacts.n_contacts == 0:
        raise GranmechError(f"{config['packing']['file']}: the packing has no contacts")
    check_overlaps(contacts, pf.packing.radii, law.name)
    state = None
    if pf.state is not None and pf.contact_keys is not None and pf.metadata.get("law", {}).get("name") == law.name:
        keys = contacts.keys()
        if keys.shape == pf.contact_keys.shape and np.array_equal(keys, pf.contact_keys):
            state = pf.state
    return pf.packing, contacts, state if state is not None else law.initial_state(contacts, pf.packing.radii)


def moduli_columns(method: str, result) -> dict:
    """The ``<method>:<modulus>`` columns of one method's moduli (engineering, K, G, G/K).

    Raises
    ------
    GranmechError
        When a modulus is not finite (the packing is a mechanism).
    """
    from ..mechanics.moduli import isotropic_moduli

    iso = isotropic_moduli(result.voigt)
    moduli = {**result.moduli, "K": iso["bulk"], "G": iso["shear"], "G/K": iso["shear"] / iso["bulk"]}
    bad = sorted(k for k, v in moduli.items() if not math.isfinite(v))
    if bad:
        raise GranmechError(f"the {method} moduli {', '.join(bad)} are not finite (the stiffness matrix is "
                            "singular: the packing is a mechanism)")
    return {f"{method}:{k}": float(v) for k, v in moduli.items()}


def _case_values(config: dict, path: str | None) -> dict:
    from ..laws import make_law
    from ..study.report_info import packing_info

    law = make_law(config["law"]["name"], **config["law"]["parameters"])
    packing, contacts, state = _case_packing(config, path, law)
    info = packing_info(packing, contacts, state)
    values = {k: info[k] for k in TABLE1}
    for method in config["methods"]:
        result = MODULI_METHODS[method](packing, contacts, state, law, config["moduli"])
        values.update(moduli_columns(method, result))
    if config["run"] is not None:
        values.update(_loading_path(packing, contacts, state, config))
    return values


def _loading_path(packing, contacts, state, config: dict) -> dict:
    """Run the case's loading path as ``granmech run`` does (in a temporary folder) and
    keep, per method, its peak stress ratio, the axial strain there, its increments and
    its status."""
    from ..io import write_packing
    from ..runs.runner import run

    with tempfile.TemporaryDirectory(prefix="granmech-sweep-") as tmp:
        write_packing(os.path.join(tmp, "packing.npz"), packing, contacts, state, {"law": config["law"]})
        raw = {**config["run"], "packing": {"file": "packing.npz"},
               "law": {"name": config["law"]["name"], **config["law"]["parameters"]}, "output": {"folder": "run"}}
        run_config = config_from_dict(raw, tmp)
        statuses = run(run_config)
        out = {}
        for method in run_config.methods:
            with open(os.path.join(tmp, "run", method, "history.csv"), newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
            out.update({f"run:{method}:{k}": v for k, v in peak(rows, packing.dim).items()})
            out[f"run:{method}:status"] = statuses[method]
    return out


def peak(rows: list[dict], dim: int) -> dict:
    """The peak of a history: its largest stress ratio over the deviatoric phases (all
    rows if it has none), the axial strain there (yy in 2D, zz in 3D) and the number of
    increments."""
    axial = "strain_yy" if dim == 2 else "strain_zz"
    loaded = [r for r in rows if r["phase"] in ("compression", "post-peak")] or rows
    ratios = [float(r["stress_ratio"]) for r in loaded]
    finite = [k for k, v in enumerate(ratios) if math.isfinite(v)]
    if not finite:
        return {"peak_stress_ratio": math.nan, "peak_axial_strain": math.nan, "increments": int(rows[-1]["increment"])}
    best = max(finite, key=lambda k: ratios[k])
    return {"peak_stress_ratio": ratios[best], "peak_axial_strain": float(loaded[best][axial]),
            "increments": int(rows[-1]["increment"])}


def lost_result(exc: BaseException) -> dict:
    """The result of a case whose task did not come back (``status = "lost"``: a resume
    runs it again, since the failure is not the case's)."""
    return {"status": "lost", "error": f"the task did not come back ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:200]})", "values": {}, "wall_s": math.nan, "version": _version()}
