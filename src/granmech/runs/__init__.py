"""Runs: a loading path from a TOML configuration, written increment by increment.

What lives here: :mod:`~granmech.runs.schema` (declared keys and their one validator),
:mod:`~granmech.runs.loading` (:class:`CompressionPath` and the driver
:func:`run_path`: isotropic confinement, then biaxial/triaxial compression),
:mod:`~granmech.runs.config` (the ``[packing]`` ... ``[output]`` schema of a run and its
loader), :mod:`~granmech.runs.runner` (:func:`run`: a run folder, its checks, resume)
with :mod:`~granmech.runs.folder` (the folder's files: states, rows, checkpoints),
:mod:`~granmech.runs.writer` (the outputs written as a path runs, repaired on resume)
and :mod:`~granmech.runs.replay` (any increment recomputed from its checkpoint).

May import: everything below, up to :mod:`granmech.generation` (layer 9 of
``tests/test_architecture.py``).
"""
