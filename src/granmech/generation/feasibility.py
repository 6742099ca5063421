"""What a generation can do before it starts: the overlap a law gives at a pressure
(:func:`check_confinement`: a pressure too stiff or too soft for the law is refused),
the smallest cell that holds a packing (:func:`minimum_particles`), and the time and
memory a generation will take (:func:`check_generation_cost`, from a measured fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import GranmechError, require


#: fewest particles of any packing (:func:`make_radii`, ``granmech pack --n``); a
#: periodic cell needs more, how many depends on the sizes: :func:`minimum_particles`
MIN_PARTICLES = 2

# ------------------------------------------------------------------ pressure vs stiffness
#: The plausible range of the overlap scale delta/d (see :func:`overlap_scale`) a
#: confining pressure gives, checked before generating.
#:
#: * Upper, 0.1: an overlap of a tenth of the diameter is far outside the small-overlap
#:   premise of both laws (Hertz needs delta << R; the bonded law's branch vectors are
#:   taken as the radii sums).  The brief of this check suggested ~5 %; 10 % keeps the
#:   paper's stiffest case -- packings A/B with the bonded law, P/k_n = 0.99 % (measured
#:   mean overlap 0.80 % of the diameter) -- a factor 10 inside, not 5.
#: * Lower, 1e-6: measured, generation fails below it (80 disks or 60 spheres, each
#:   law: fine at delta/d = 3e-6, "could not bring the packing to equilibrium" after 6-60
#:   s at 1e-6 and below): the overlaps are then within 1e-9 -- the force tolerance of
#:   the equilibrium -- of the round-off of the positions (2.2e-16 times the cell side,
#:   ~10 diameters), so the contact forces are numerically meaningless.  The paper's
#:   softest cases sit 24x and 30x above it: packing C with the bonded law (P d/k_n =
#:   2.4e-5) and A/B with Hertz-Mindlin (3.0e-5).
#:
#: The paper's presets against (low, high): A/B bonded 9.9e-3 (9900x, 10x), C bonded
#: 2.4e-5 (24x, 4200x), A/B Hertz-Mindlin 3.0e-5 (30x, 3300x), C Hertz-Mindlin 1.5e-4
#: (150x, 650x); the tests' packings are these parameters with other particle counts.
OVERLAP_SCALE_RANGE = (1e-6, 0.1)


def overlap_scale(law, pressure: float, diameter: float, dim: int) -> float:
    """Rough mean overlap / diameter of contacts confined at ``pressure`` (Pa).

    A contact carries about ``f = P d`` (2D, per unit thickness) or ``P d^2`` (3D):

    * bonded: ``delta/d = P/k_n`` in 2D (k_n per unit thickness, Pa), ``P d/k_n`` in 3D;
    * Hertz-Mindlin, 3D: ``(P/E*)^(2/3)`` with ``E* = G/(1-nu)``; 2D: the law's own
      ``delta/d = -x ln x`` with ``x = P/(pi E*)`` (``inf`` past its branch point).

    Within a factor 1.3 of the measured mean overlaps of the paper's presets (and
    within 4 in 2D Hertz-Mindlin of the plain ``P/E*``).
    """
    if law.name == "bonded":
        return float(pressure / law.kn * (1.0 if dim == 2 else diameter))
    e_star = law.contact_modulus
    if dim == 3:
        return float((pressure / e_star) ** (2.0 / 3.0))
    x = pressure / (math.pi * e_star)
    return float(-x * math.log(x)) if x < 1.0 / math.e else math.inf


def _law_text(law, dim: int) -> str:
    if law.name == "bonded":
        return f"kn = {law.kn:.4g} N/m" + (" per metre of thickness" if dim == 2 else "")
    return f"G = {law.shear_modulus:.4g} Pa, nu = {law.poisson_ratio:g} (E* = {law.contact_modulus:.4g} Pa)"


def check_confinement(law, pressure: float, diameter: float, dim: int, what: str = "a confining pressure of") -> None:
    """Refuse a pressure that the contact stiffness makes implausible (see
    :data:`OVERLAP_SCALE_RANGE`), in one line with the numbers and the fix.

    Raises
    ------
    GranmechError
    """
    scale = overlap_scale(law, pressure, diameter, dim)
    low, high = OVERLAP_SCALE_RANGE
    if low <= scale <= high:
        return
    given = f"{what} {pressure:.4g} Pa"
    amount = f"~{100 * scale:.3g} %" if math.isfinite(scale) else "more than a third"
    if scale > high:
        raise GranmechError(f"{given} would overlap the particles by {amount} of their diameter with "
                            f"{_law_text(law, dim)} (at most {100 * high:g} % is plausible): lower the pressure "
                            "or stiffen the contacts")
    raise GranmechError(f"{given} would overlap the particles by only {scale:.2g} of their diameter with "
                        f"{_law_text(law, dim)}: below {low:g} the contact forces are lost in the round-off of "
                        "the positions; raise the pressure or soften the contacts")


_MIN_CELL_IN_RADII = 2.0 * (2.0 + 0.3)

#: solid fraction of the random start, by protocol and dimension: the overlapping
#: start of the frictionless FIRE compaction (unless the caller gives one) and the
#: random sequential addition of the frictional protocol
START_FRACTION = {"frictionless": {2: 0.88, 3: 0.68}, "frictional": {2: 0.4, 3: 0.3}}


def _start_side(radii: np.ndarray, dim: int, fraction: float) -> float:
    """Edge (in the units of ``radii``) of the square/cube that holds the particles at
    solid ``fraction``."""
    solid = np.sum(np.pi * radii**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * radii**3)
    return float((solid / fraction) ** (1.0 / dim))


def _cell_admits(radii: np.ndarray, dim: int, fraction: float) -> bool:
    return _start_side(radii, dim, fraction) > _MIN_CELL_IN_RADII * float(np.max(radii))


def minimum_particles(dim: int, radii_of, initial_fraction: float | None = None,
                      protocol: str = "frictionless") -> int:
    """The fewest particles whose periodic start cell admits them.

    The start cell of :func:`generate_packing` holds the particles at the solid
    fraction of :data:`START_FRACTION` (or ``initial_fraction``); it must be wider than
    ``2 x 2.3`` largest radii (the relaxation's neighbour lists), and it grows as
    ``n^(1/d)``.  One size, frictionless: 6 disks, 16 spheres.

    Parameters
    ----------
    dim : int
        2 or 3.
    radii_of : callable
        ``radii_of(n)`` -> the radii (m), shape (n,), of ``n`` particles of the sizes
        in question (e.g. :func:`make_radii` with the size options).
    initial_fraction : float, optional
        Solid fraction of the frictionless start (the preset's); the frictional
        protocol's start is always that of :data:`START_FRACTION`.
    protocol : str
        One of :data:`PROTOCOLS`.

    Returns
    -------
    int
        At least :data:`MIN_PARTICLES`.
    """
    fraction = (protocol == "frictionless" and initial_fraction) or START_FRACTION[protocol][dim]
    n = MIN_PARTICLES
    while not _cell_admits(radii_of(n), dim, fraction):
        radii = radii_of(n)
        estimate = int(n * (_MIN_CELL_IN_RADII * float(np.max(radii)) / _start_side(radii, dim, fraction)) ** dim)
        n = max(n + 1, estimate - 2)  # (the cell's volume grows as n: the estimate is close)
        require(n < 10**8, "no number of particles below 1e8 fits these sizes in a periodic cell")
    while n - 1 >= MIN_PARTICLES and _cell_admits(radii_of(n - 1), dim, fraction):
        n -= 1
    return n


def _check_cell_size(n: int, dim: int, radii: np.ndarray, fraction: float) -> None:
    """Refuse, in metres of the real packing, a particle count too small for its start
    cell (:func:`minimum_particles`; the count said is that of these sizes: the radii
    given, resampled by their quantiles)."""
    if _cell_admits(radii, dim, fraction):
        return
    ordered = np.sort(np.asarray(radii, dtype=float))

    def resampled(m: int) -> np.ndarray:
        return ordered[np.minimum(((np.arange(m) + 0.5) * n / m).astype(int), n - 1)] if m < n else \
            np.concatenate([ordered, ordered[np.linspace(0, n - 1, m - n).astype(int)]])

    side = _start_side(radii, dim, fraction)
    needed = _MIN_CELL_IN_RADII * float(ordered[-1])
    raise GranmechError(
        f"{n} particles are too few for a periodic cell: its side would be {side:.3g} m, and the "
        f"particles of radius up to {ordered[-1]:.3g} m need more than {needed:.3g} m (each must not meet "
        f"its own periodic image); use at least {minimum_particles(dim, resampled, fraction)} particles")


# ------------------------------------------------------------------ cost estimate
#: Measured cost of :func:`generate_packing`, by protocol and dimension:
#: ``(a, beta, c, alpha)`` for a peak resident memory of ``a n^beta`` bytes above the
#: interpreter's and a CPU time of ``c n^alpha`` seconds (one core; the wall time on an
#: idle one).  Measured with ``benchmarks/bench_generation_cost.py`` on the 2-core
#: development machine (2026-12-22): VmHWM of /proc/self/status in a fresh process
#: that has generated a 60-particle packing first, then the measured one; user + sys
#: CPU time; the first seed that generates (0, else 1, 2); one-size spheres
#: (d = 0.6 mm, 69 kPa, G = 29 GPa, nu = 0.2, 15 degrees) and two-size disks (12.7 mm
#: and 1/1.4 of it, half each, 17.25 kPa, G = 2.1 GPa, nu = 0.1).  Measured (n: peak
#: above the interpreter, CPU time):
#:
#: * frictionless, spheres: 500: 9.8 MB, 2.0 s; 2000: 82 MB, 33.5 s; 8000: 448 MB, 182.5 s;
#: * frictionless, disks:   500: 2.3 MB, 2.1 s; 2000: 12.7 MB, 7.8 s; 8000: 71 MB, 40.8 s;
#: * frictional, spheres:   500: 148 MB, 20.2 s; 2000: 192 MB, 142 s;
#: * frictional, disks:     500: 25 MB, 19.2 s; 2000: 64 MB, 120 s.
#:
#: The power laws pass through the two largest sizes, the regime that extrapolates (up
#: to ~2000 spheres one SuperLU factorization solves each Newton system, above it the
#: nested dissection: the module docstring); the frictionless ones overestimate the
#: smallest size (500 spheres: 3.0x the time, 1.5x the memory).  The frictional peaks
#: include the relaxation engine's start-up (the 500-particle peak is mostly that), so
#: their memory is the larger of the frictionless law and the measured increase per
#: particle from 500 to 2000 (29 kB a sphere, below the frictionless law above 450; 26 kB
#: a disk, above it up to 620,000).  An hour of CPU time is about 92,000 spheres (8.8 GB)
#: or 340,000 disks frictionless, 20,000 spheres or 26,000 disks frictional; 10 million
#: spheres, 2.8 TB and 13 days: an extrapolation over three decades, far beyond either
#: limit.
GENERATION_COST = {"frictionless": {2: (969.8, 1.2467, 8.767e-4, 1.1959), 3: (7458.0, 1.2243, 3.103e-3, 1.2220)},
                   "frictional": {2: (26.0e3, 1.0, 5.277e-3, 1.3197), 3: (7458.0, 1.2243, 3.200e-3, 1.4079)}}

#: Generations estimated to run longer than this (CPU seconds; an hour) are refused
#: unless forced (``granmech pack --force``)
GENERATION_TIME_LIMIT_S = 3600.0


@dataclass(frozen=True)
class GenerationCost:
    """Estimated peak memory (bytes, above the interpreter's) and CPU time (s) of a
    generation of ``n`` particles in ``dim`` dimensions (:data:`GENERATION_COST`)."""

    n: int
    dim: int
    memory_bytes: float
    cpu_seconds: float


def generation_cost(n: int, dim: int, protocol: str = "frictionless") -> GenerationCost:
    """The estimate of :data:`GENERATION_COST` for ``n`` particles (``dim`` 2 or 3) and
    the generation ``protocol`` (:data:`PROTOCOLS`)."""
    a, beta, c, alpha = GENERATION_COST[protocol][dim]
    return GenerationCost(int(n), int(dim), a * float(n) ** beta, c * float(n) ** alpha)


def available_memory() -> int | None:
    """Memory this process can still take (bytes): MemAvailable of /proc/meminfo, less
    what a cgroup limit leaves, or the free physical pages of ``os.sysconf``; None
    where neither can be read."""
    import os

    found = None
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    found = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if found is None:
        try:
            found = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            return None
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file, encoding="ascii") as fh:
                limit = fh.read().strip()
            with open(usage_file, encoding="ascii") as fh:
                usage = int(fh.read().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 2**60:
            found = min(found, max(int(limit) - usage, 0))
    return found


def _bytes_text(value: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if value >= size:
            return f"{value / size:.3g} {unit}"
    return f"{value / 1e3:.3g} kB"


def _seconds_text(value: float) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if value >= size:
            return f"{value / size:.3g} {unit}"
    return f"{value:.2g} s"


def check_generation_cost(n: int, dim: int, protocol: str = "frictionless",
                          time_limit: float = GENERATION_TIME_LIMIT_S,
                          memory: int | None = None,
                          fix: str = "use fewer particles, or add --force to start it anyway") -> GenerationCost:
    """Refuse, in one line with the estimates and the limits, a generation that the
    machine cannot finish: more memory than is available (``memory``, bytes; default
    :func:`available_memory`) or more CPU time than ``time_limit`` (s).

    Returns
    -------
    GenerationCost
        The estimate, when it fits.

    Raises
    ------
    GranmechError
    """
    cost = generation_cost(n, dim, protocol)
    memory = available_memory() if memory is None else memory
    over = []
    if memory is not None and cost.memory_bytes > memory:
        over.append(f"about {_bytes_text(cost.memory_bytes)} of memory, and this machine has "
                    f"{_bytes_text(memory)} available")
    if cost.cpu_seconds > time_limit:
        over.append(f"about {_seconds_text(cost.cpu_seconds)} of CPU time, beyond the limit of "
                    f"{_seconds_text(time_limit)}")
    if over:
        what = "disks" if dim == 2 else "spheres"
        how = " by frictional compaction" if protocol == "frictional" else ""
        raise GranmechError(f"generating {n} {what}{how} would need {'; and '.join(over)} (estimated from the measured "
                            f"costs, granmech.generation.feasibility.GENERATION_COST); {fix}")
    return cost
