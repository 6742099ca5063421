"""The paper's packings A, B, C (Tables 1-2) as generation presets.

Table 1 is not self-consistent, so each preset states what it matches:

* The identity ``sum_n C_n = N Z`` (number of contacts counted per particle = particle
  count x coordination number) holds for A (276 x 5.12 = 1413 ~ 1,414) but not for B
  (278 x 5.17 = 1437, not 2,094) nor for C (25 x 5.16 = 129, not 490; 490/5.16 = 95).
* Area and void ratio are not consistent with the diameter: 276 disks of 12.7 mm cover
  3.50e-2 m^2, which in 3.61e-2 m^2 is a void ratio of 0.033, not 0.117; 25 spheres of
  0.6 mm in 5.83e-9 m^3 are a void ratio of 1.06, not 0.5.

granmech therefore fixes what a generation needs -- particle size(s), count and the
confining stress -- and lets the area/volume, void ratio and coordination number come
out of the generation, reporting them beside Table 1:

* **A** -- 276 disks of mean diameter 12.7 mm with a 10 % spread of diameters (uniform,
  relative standard deviation 0.1), 17.25 kPa, frictionless FIRE compaction: random
  (``|psi6|`` 0.07-0.33, largest 5-degree normal bin 11-17 %, seeds 0-5), e ~ 0.19, Z ~ 3.8.
  The paper's disks are one-size, and no random packing of one-size disks comes close
  to Table 1 (e 0.117, Z 5.12): quenched without friction they order into one
  hexagonal crystal (``|psi6|`` ~ 0.96; ``polydispersity=0``), compacted with their 15-degree
  friction (``protocol="frictional"``) they are random but loose and marginal (e ~ 0.25,
  Z ~ 3.0; the bonded network on them is at its rigidity threshold).  The size spread
  is the smallest tried that keeps every seed random (5 %: seed 0 has ``|psi6|`` 0.82)
  (docs/conventions.md, "Packings A, B, C").
* **B** -- 278 two-size disks: 12.7 mm and 12.7/1.4 = 9.07 mm, half of each by number
  (Table 1 gives only 12.7 mm; the ratio 1.4 is the usual choice that prevents
  crystallisation), 17.25 kPa.
* **C** -- 95 spheres, d = 0.6 mm, 69 kPa: the count that makes Table 1's 490 contacts
  and Z = 5.16 consistent (the printed "25" is not).

Contact parameters (Table 2): frictional G = 2.1e6 kPa, nu = 0.1 (A, B), G = 29e6 kPa,
nu = 0.2 (C), phi_mu = 15 deg; bonded k_n = 17.5e5, k_s = 8.8e5 -- N/m for spheres and
N/m per metre of thickness for disks.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import GranmechError


@dataclass(frozen=True)
class Preset:
    name: str
    dim: int
    n_particles: int
    diameter: float  # m, of the large particles
    size_ratio: float
    small_fraction: float
    pressure: float  # Pa
    shear_modulus: float  # Pa
    poisson_ratio: float
    friction_angle: float  # degrees
    kn: float
    ks: float
    initial_fraction: float | None
    table1: dict
    #: generation protocol (granmech.generation.compaction.PROTOCOLS): "frictional" compacts with
    #: the preset's Hertz-Mindlin law (its friction), whatever law the packing is then
    #: loaded with
    protocol: str = "frictionless"
    #: relative standard deviation of a uniform spread of the diameters (0: one size)
    polydispersity: float = 0.0

    def radii(self, seed: int = 0, n: int | None = None):
        """The preset's radii (m), shape (n,); a size spread is drawn with ``seed``."""
        import numpy as np

        from .compaction import make_radii

        return make_radii(n or self.n_particles, self.dim, self.diameter, self.size_ratio, self.small_fraction,
                          self.polydispersity, rng=np.random.default_rng(seed) if self.polydispersity else None)

    def spec(self) -> dict:
        """The preset's generation values by the keys of ``granmech pack`` and of a sweep's
        ``[base]``: dim, n, diameter (m), size_ratio, small_fraction, pressure (Pa),
        protocol, polydispersity."""
        return {"dim": self.dim, "n": self.n_particles, "diameter": self.diameter, "size_ratio": self.size_ratio,
                "small_fraction": self.small_fraction, "pressure": self.pressure, "protocol": self.protocol,
                "polydispersity": self.polydispersity}

    def geometry_law(self):
        """The law the preset's packing is generated with under the frictional protocol."""
        from ..laws import make_law

        return make_law("hertz-mindlin", **self.law_parameters("hertz-mindlin"))

    def law_parameters(self, law: str) -> dict:
        if law == "bonded":
            return {"kn": self.kn, "ks": self.ks}
        return {"shear_modulus": self.shear_modulus, "poisson_ratio": self.poisson_ratio,
                "friction_angle": self.friction_angle}


PRESETS = {
    "A": Preset("A", 2, 276, 12.7e-3, 1.0, 0.0, 17.25e3, 2.1e9, 0.1, 15.0, 17.5e5, 8.8e5, 1.2,
                {"n_particles": 276, "n_contacts": 1414, "coordination_number": 5.12,
                 "area_or_volume": 3.61e-2, "void_ratio": 0.117}, polydispersity=0.1),
    "B": Preset("B", 2, 278, 12.7e-3, 1.0 / 1.4, 0.5, 17.25e3, 2.1e9, 0.1, 15.0, 17.5e5, 8.8e5, None,
                {"n_particles": 278, "n_contacts": 2094, "coordination_number": 5.17,
                 "area_or_volume": 3.8e-2, "void_ratio": 0.108}),
    "C": Preset("C", 3, 95, 0.6e-3, 1.0, 0.0, 69e3, 29e9, 0.2, 15.0, 17.5e5, 8.8e5, None,
                {"n_particles": 25, "n_contacts": 490, "coordination_number": 5.16,
                 "area_or_volume": 5.83e-9, "void_ratio": 0.5}),
}


#: Fewest particles of a packing when the study sets their number (``granmech reproduce
#: --particles N``, each size of ``--sizes``), by dimension: the disks of A and B, the
#: spheres of C; ``--particles`` takes the smaller, and a packing of the other
#: dimension gets at least its own.  Measured with :func:`granmech.study.reproduce._generate`
#: (each letter's first case, Hertz-Mindlin): 16 disks of A and of B generate at every
#: seed 0-11, 14 of B too; 8 of B meet their periodic images during the compression at
#: every seed 0-3, 10 at seeds 1 and 3; A's start cell admits 10-13 disks by seed
#: (:func:`granmech.generation.feasibility.minimum_particles`), 16 at the widest of its 10 % size
#: spread.  40 spheres of C generate at every seed 0-7 (the start cell alone admits 16;
#: 40 make a cell 3.2 diameters wide, room for the runs' axial strain).
STUDY_MIN_PARTICLES = {2: 16, 3: 40}
#: fewest sizes ``--sizes`` compares (for one, ``--particles``)
STUDY_MIN_SIZES = 2


def get_preset(name: str) -> Preset:
    key = str(name).upper()
    if key not in PRESETS:
        raise GranmechError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[key]
