"""The shared system: what the uniform strain model and the simulation have in common.

What lives here: :mod:`~granmech.mechanics.kinematics` (the unknowns and the contact
operators B of Eq. 9), :mod:`~granmech.mechanics.assembly` (stress, Eq. 13, and the
stiffness assembly, Eqs. 8 and 32-33), :mod:`~granmech.mechanics.system` (the control,
state and record of an increment), :mod:`~granmech.mechanics.solvers` and
:mod:`~granmech.mechanics.dissection` (sparse factorizations), :mod:`~granmech.mechanics.
moduli` (from a tensor to engineering moduli), :mod:`~granmech.mechanics.geometric`
(geometric stiffness) and :mod:`~granmech.mechanics.local_fluctuations` (the local
fluctuation fields of the ``particle`` and ``pair`` kinematics).

May import: the core, :mod:`granmech.runtime`, :mod:`granmech.laws` and
:mod:`granmech.io` (layer 5 of ``tests/test_architecture.py``); never an engine.
"""
