"""Packings: random periodic packings brought to an isotropic confining stress.

What lives here: :mod:`~granmech.generation.compaction` (:func:`generate_packing`:
FIRE compaction, then Newton to the exact isotropic stress; the frictional protocol),
:mod:`~granmech.generation.kernels` (its compiled FIRE loop, parallel, bit-identical on
any thread count) and :mod:`~granmech.generation.presets` (the paper's packings A, B and
C of Tables 1-2).

May import: everything below, up to :mod:`granmech.hypotheses` (layer 8 of
``tests/test_architecture.py``; the frictional protocol uses the relaxation engine).
"""
