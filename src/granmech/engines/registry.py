"""The engines of the simulation method, and the one place a path's solver is built.

* ``newton`` -- :class:`~granmech.engines.newton.IncrementSolver`: every increment in
  exact static equilibrium (Eqs. 32-33) with a sparse tangent; the paper's method and
  the reference.
* ``relaxation`` -- :class:`~granmech.engines.relaxation.RelaxationSolver`:
  matrix-free damped dynamics with scaled masses to a relaxed state; for long
  frictional paths on large packings.

Both take the same :class:`~granmech.mechanics.system.Control`, laws (compiled
kernels of :mod:`granmech.laws.kernels`), states and run format.  The engine is that
of the simulation method only: the uniform strain model and the kinematic hypotheses
``particle`` and ``pair`` (docs/hypotheses.md) prescribe the particles' motion and are
solved exactly by their Newton increment solver whichever engine a run names.
"""

from __future__ import annotations

from ..errors import require
from .newton import IncrementSolver
from .relaxation import INERTIAL_NUMBER, RelaxationSolver

ENGINES = ("newton", "relaxation")


def make_solver(law, method: str, engine: str = "newton", tolerance: float = 1e-6, max_iterations: int = 30,
                rotational=None, tolerance_relaxation: float = 1e-4, inertial_number: float = INERTIAL_NUMBER,
                polish: bool = False, threads: int | None = None):
    """The increment solver of ``method`` on ``engine`` (see the module docstring).

    ``tolerance`` and ``max_iterations`` are Newton's (and a polish's);
    ``tolerance_relaxation``, ``inertial_number``, ``polish`` and ``threads`` (of its
    compiled loops; None: every usable core) the relaxation engine's.
    """
    require(engine in ENGINES, f"unknown engine {engine!r}; use one of {', '.join(ENGINES)}")
    if engine == "newton" or method != "simulation":
        return IncrementSolver(law, method, tolerance, max_iterations, rotational=rotational)
    return RelaxationSolver(law, tolerance=tolerance_relaxation, inertial_number=inertial_number, polish=polish,
                            newton_tolerance=tolerance, rotational=rotational, threads=threads)
