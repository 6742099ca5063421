"""Frozen reference states: each law x engine, a small packing over a few increments.

As LAMMPS keeps reference forces, stresses and energies per force style and checks every
build against them, granmech keeps, for each contact law and engine, the contact forces,
sliding flags and stress after every increment of a short loading of a small packing,
in ``tests/data/reference_states/<case>.npz``; ``tests/test_reference_states.py``
checks that the code reproduces them (:data:`FORCE_TOLERANCE`, :data:`STRESS_TOLERANCE`).

A change that moves them is a change of results: regenerate them on purpose, in a
commit of their own that says why::

    python tests/reference_states.py            # rewrite every case
    python tests/reference_states.py CASE ...   # or some (names: CASES)

The packings are part of the files (positions, radii, cell), so that a change of the
generation protocol does not move them: 3D, YADE's 100 glass spheres
(``data/yade/yade_N100_13digits.spheres``); 2D, 40 two-size disks generated once
(``tests/data/reference_states/disks40.npz``, written by the first regeneration).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from granmech.contacts import detect_contacts
from granmech.io import read_packing
from granmech.laws import HertzMindlin, LinearBonded
from granmech.runs.loading import CompressionPath, run_path
from granmech.engines.relaxation import RelaxationSolver
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import start_state
from granmech.packing import Packing

HERE = Path(__file__).resolve().parent
FOLDER = HERE / "data" / "reference_states"
YADE = HERE.parent / "data" / "yade" / "yade_N100_13digits.spheres"

#: Forces agree to this fraction of the mean normal force of the state, stresses to this
#: fraction of the largest stress component; sliding flags and contact lists exactly
FORCE_TOLERANCE = 1e-8
STRESS_TOLERANCE = 1e-9

#: case name -> (packing, law, confinement Pa, axial strain increment, increments after
#: the confinement)
LAWS = {
    "bonded": lambda d: LinearBonded(1.75e6, 8.8e5) if d == 2 else LinearBonded(1.75e5, 8.8e4),
    "mindlin": lambda d: HertzMindlin(29e9, 0.2, 15.0) if d == 3 else HertzMindlin(2.1e9, 0.1, 15.0),
    "no-slip": lambda d: (HertzMindlin(29e9, 0.2, 15.0, tangential="no-slip") if d == 3
                          else HertzMindlin(2.1e9, 0.1, 15.0, tangential="no-slip")),
}
ENGINES = ("newton", "relaxation")
CASES = [f"{law}-{dim}d-{engine}" for law in LAWS for dim in (2, 3) for engine in ENGINES
         if not (law == "bonded" and dim == 3)]


def _disks() -> Packing:
    path = FOLDER / "disks40.npz"
    if not path.exists():  # made once; the file is the reference from then on
        from granmech.generation.compaction import generate_packing, make_radii

        res = generate_packing(40, 2, make_radii(40, 2, 0.0127, 1 / 1.4, 0.5), LAWS["mindlin"](2), 17.25e3, seed=1)
        FOLDER.mkdir(parents=True, exist_ok=True)
        pk = res.packing
        np.savez_compressed(path, positions=pk.positions, radii=pk.radii, cell=pk.cell, origin=pk.origin)
    with np.load(path) as z:
        return Packing.create(z["positions"], z["radii"], z["cell"], origin=z["origin"], wrap=False)


def case_setup(name: str):
    """(start state, solver, path) of a case."""
    law_name, dim, engine = name.rsplit("-", 2)
    d = int(dim[0])
    law = LAWS[law_name](d)
    pk = _disks() if d == 2 else read_packing(str(YADE)).packing
    cs = detect_contacts(pk)
    ss = start_state(pk, cs, law.initial_state(cs, pk.radii))
    confinement = 17.25e3 if d == 2 else 69e3
    solver = IncrementSolver(law, "simulation") if engine == "newton" else RelaxationSolver(law)
    path = CompressionPath(confinement, control="strain", increment=1e-4, max_increments=6, confinement_steps=2)
    return ss, solver, path


def run_case(name: str) -> dict[str, np.ndarray]:
    """The states after every increment of a case, as arrays (k: the increment)."""
    ss, solver, path = case_setup(name)
    out: dict[str, list] = {}

    def keep(state, rec, ds):
        cs, st = state.contacts, state.contact_state
        k = ds.index
        out[f"{k}_pairs"] = np.concatenate([cs.i[:, None], cs.j[:, None], cs.shift], axis=1)
        out[f"{k}_normal_force"] = st.normal_force
        out[f"{k}_tangential_force"] = st.tangential_force
        out[f"{k}_sliding"] = st.sliding
        out[f"{k}_lost"] = st.lost
        out[f"{k}_stress"] = state.stress

    _, ds, recs = run_path(solver, ss, path, on_increment=keep)
    out["increments"] = np.array(len(recs))
    return out


def regenerate(names) -> None:
    FOLDER.mkdir(parents=True, exist_ok=True)
    for name in names:
        arrays = run_case(name)
        np.savez_compressed(FOLDER / f"{name}.npz", **arrays)
        k = int(arrays["increments"])
        sl = arrays[f"{k}_sliding"] & ~arrays[f"{k}_lost"]
        print(f"{name}: {k} increments, last: {int((~arrays[f'{k}_lost']).sum())} contacts, "
              f"{int(sl.sum())} sliding, stress ratio "
              f"{arrays[f'{k}_stress'][-1, -1] / arrays[f'{k}_stress'][0, 0]:.6f}")


if __name__ == "__main__":
    regenerate(sys.argv[1:] or CASES)
