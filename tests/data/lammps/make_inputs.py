"""Write the data files that in.lammps starts LAMMPS from (run once; the outputs are committed).

    python tests/data/lammps/make_inputs.py

* ``packing.data``: a granmech packing, 120 polydisperse spheres of
  0.6 mm (tests/conftest.py's ``generate(3, 120, hm_law(3), seed=7)``: Hertz-Mindlin,
  G = 29 GPa, nu = 0.2, 69 kPa), whose generated cell is general triclinic: the data
  file has ``avec bvec cvec abc origin`` lines (LAMMPS 17Apr2024 and later).
* ``restricted.data``: the same packing turned into LAMMPS's restricted triclinic form
  (``granmech.io.lammps_box.restricted``), readable by any LAMMPS.
* ``disks.data``: a granmech 2D packing, 60 disks
  (``generate(2, 60, hm_law(2), seed=3)``), for LAMMPS ``dimension 2``.
* ``orthogonal.data``: YADE's reference packing data/yade/yade_N100_13digits.spheres
  (100 spheres, orthogonal periodic cell).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TESTS = HERE.parents[1]
sys.path.insert(0, str(TESTS))

from conftest import generate, hm_law  # noqa: E402
from granmech.io import read_packing, write_packing  # noqa: E402
from granmech.io.lammps_data import write_data  # noqa: E402
from granmech.io.lammps_box import restricted  # noqa: E402


def main() -> None:
    res = generate(3, 120, hm_law(3), 7)
    write_data(str(HERE / "packing.data"), res.packing, general=True)  # the general form, as committed
    turned, rotation = restricted(res.packing)
    write_packing(str(HERE / "restricted.data"), turned)
    np.savetxt(HERE / "restricted_rotation.txt", rotation, fmt="%.17g",
               header="rotation Q^T from packing.data's axes to restricted.data's (granmech.io.lammps_box.restricted)")
    disks = generate(2, 60, hm_law(2), 3)
    write_packing(str(HERE / "disks.data"), disks.packing)
    yade = read_packing(str(TESTS.parent / "data" / "yade" / "yade_N100_13digits.spheres"))
    write_packing(str(HERE / "orthogonal.data"), yade.packing)
    print(json.dumps({"n": res.packing.n_particles, "cell": res.packing.cell.tolist()}))


if __name__ == "__main__":
    main()
