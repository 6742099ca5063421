"""Packings: random periodic packings brought to an isotropic confining stress.

What lives here: :mod:`~granmech.generation.compaction` (:func:`generate_packing`: the
protocol's driver, FIRE compaction, then Newton to the exact isotropic stress; the
frictional protocol), :mod:`~granmech.generation.fire` (FIRE with a barostat),
:mod:`~granmech.generation.kernels` (its compiled loop, parallel, bit-identical on any
thread count), :mod:`~granmech.generation.confinement` (Newton to the exact isotropic
stress, the rattlers), :mod:`~granmech.generation.feasibility` (the checks before a
generation: pressure against the law, cell size, time and memory) and
:mod:`~granmech.generation.presets` (the paper's packings A, B and C of Tables 1-2).

May import: everything below, up to :mod:`granmech.hypotheses` (layer 8 of
``tests/test_architecture.py``; the frictional protocol uses the relaxation engine).
"""
