"""Micromechanical hypotheses: the moduli and paths of a packing under each.

What lives here: :mod:`~granmech.hypotheses.uniform_strain` (the paper's model,
Eqs. 7-16: its stiffness tensor and incremental loading), :mod:`~granmech.hypotheses.
simulation` (the computer simulation method's relaxed moduli and paths, Eqs. 32-33),
:mod:`~granmech.hypotheses.static` (the static hypothesis, uniform stress) and
:mod:`~granmech.hypotheses.registry` (:func:`estimate_moduli`: every ``moduli --method``
by name).  The local-fluctuation estimates (``particle``, ``pair``) are kinematics of the
shared system: :mod:`granmech.mechanics.local_fluctuations`.

May import: everything below, up to :mod:`granmech.engines` (layer 7 of
``tests/test_architecture.py``).
"""
