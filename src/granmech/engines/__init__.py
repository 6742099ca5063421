"""The engines of the simulation method: Newton (exact, the reference) and relaxation.

What lives here: :mod:`~granmech.engines.newton` (:class:`IncrementSolver`: every
increment in exact static equilibrium, Eqs. 32-33, by Newton with the sparse tangent; it
solves the kinematic hypotheses' increments too) with its linear algebra,
:mod:`~granmech.engines.newton_algebra` and its records,
:mod:`~granmech.engines.newton_records`, :mod:`~granmech.engines.relaxation`
(:class:`RelaxationSolver`: matrix-free damped dynamics to relaxed states) with its
compiled kernels, :mod:`~granmech.engines.relaxation_forces` (the force pass) and
:mod:`~granmech.engines.relaxation_integrator` (the damped time loop), and
:mod:`~granmech.engines.registry` (:func:`make_solver`, the one place a path's solver is
built).

May import: the core (:mod:`granmech.packing`, :mod:`granmech.contacts`, ...),
:mod:`granmech.runtime`, :mod:`granmech.laws`, :mod:`granmech.io` and
:mod:`granmech.mechanics` (layer 6 of ``tests/test_architecture.py``).
"""
