"""A biaxial compression and its analyses, in Python: the run, its history as a
DataFrame, the paper's stages, and the states at them.

    python examples/biaxial_analyses.py OUT_FOLDER          # a few seconds

80 two-size Hertz-Mindlin disks (packing A's law, Table 2) at 17.25 kPa, compressed
under stress control to a stress ratio of 1.5 by the simulation method and by the
uniform strain model side by side.  Prints the axial strain of both at the stages and,
at each stage of the simulation, the sliding fraction and the coordination number.
"""

from __future__ import annotations

import os
import sys

import numpy as np

import granmech
from granmech.laws import make_law
from granmech.io import write_packing

LAW = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}


def main(out: str) -> granmech.Run:
    os.makedirs(out, exist_ok=True)
    law = make_law(**LAW)
    packing = granmech.generate_packing(n=80, dim=2, diameter=12.7e-3, size_ratio=1 / 1.4, small_fraction=0.5,
                                        pressure=17.25e3, law=law, seed=1)
    write_packing(os.path.join(out, "packing.npz"), packing.packing, packing.contacts, packing.state)
    run = granmech.run({"packing": {"file": "packing.npz"}, "law": LAW,
                        "loading": {"confinement": 17.25e3, "increment": 500.0, "max_stress_ratio": 1.5,
                                    "max_increments": 100},
                        "solver": {"methods": ["simulation", "uniform-strain"]},
                        "output": {"folder": "run", "checkpoint_every": 5}}, base=out)
    history = run.history
    stages = run.stages
    axial = "strain_yy"
    print("stage  stress ratio  axial strain: simulation  uniform strain")
    for stage, group in stages.groupby("stage"):
        strains = {}
        for _, row in group.iterrows():
            mine = history[(history["method"] == row["method"]) & (history["increment"] == row["increment"])]
            strains[row["method"]] = float(mine[axial].iloc[0]) if len(mine) else 0.0
        print(f"{stage:5d}  {group['target_stress_ratio'].iloc[0]:12.3f}  {strains.get('simulation', np.nan):24.3e}"
              f"  {strains.get('uniform-strain', np.nan):14.3e}")
    for _, row in stages[stages["method"] == "simulation"].iterrows():
        ss = run.state(int(row["increment"]), "simulation")
        st = ss.contact_state
        carrying = st.normal_force > 0
        z = 2.0 * carrying.sum() / ss.packing.n_particles
        print(f"stage {row['stage']}: sliding {st.sliding[carrying].mean():.1%} of the carrying contacts, "
              f"coordination number {z:.2f}")
    return run


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python examples/biaxial_analyses.py OUT_FOLDER")
    main(sys.argv[1])
