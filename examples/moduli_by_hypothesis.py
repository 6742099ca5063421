"""A packing's initial moduli by five micromechanical hypotheses (docs/hypotheses.md).

    python examples/moduli_by_hypothesis.py                 # preset C, 60 spheres (a few seconds)
    python examples/moduli_by_hypothesis.py PACKING.npz     # a packing file of yours

Uniform strain (the paper's model, Eq. 8) is an upper bound of the simulation's relaxed
moduli (every particle in equilibrium, Eqs. 32-33); the local fluctuation estimates
(``particle``, ``pair``) lie between them; ``static`` (forces from the stress through
the fabric) is below uniform strain.  Glass beads, Hertz-Mindlin (Table 2 of packing C).
"""

from __future__ import annotations

import sys

import granmech

METHODS = ("uniform-strain", "particle", "pair", "simulation", "static")
LAW = {"shear_modulus": 29e9, "poisson_ratio": 0.2, "friction_angle": 15.0}


def main(path: str | None = None) -> dict:
    """The moduli by method, ``{method: ModuliResult}``, printed as a table."""
    packing = granmech.read_packing(path) if path else granmech.generate_packing("C", n=60, seed=1)
    results = {m: granmech.moduli(packing, "hertz-mindlin", m, **LAW) for m in METHODS}
    names = list(results["simulation"].moduli)
    print(f"{'modulus':>9s}" + "".join(f"{m:>16s}" for m in METHODS))
    for name in names:
        unit = 1e6 if not name.startswith("nu") else 1.0
        print(f"{name:>9s}" + "".join(f"{r.moduli[name] / unit:16.4g}" for r in results.values())
              + ("  MPa" if unit != 1.0 else ""))
    return results


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
