"""The process around a computation: threads, worker counts, interrupts, folder locks.

What lives here: :mod:`~granmech.runtime.threads` (one BLAS thread for every recorded
result; the compiled kernels' thread count), :mod:`~granmech.runtime.parallel` (local
worker processes), :mod:`~granmech.runtime.interrupts` (Ctrl-C around compiled calls),
:mod:`~granmech.runtime.locking` (one writer per folder), :mod:`~granmech.runtime.folders`
(the contract of an output folder), :mod:`~granmech.runtime.csvfiles` (the cells of
every CSV file) and :mod:`~granmech.runtime.progress` (the times in progress lines).

May import: :mod:`granmech.errors`, :mod:`granmech.version` (layer 1 of
``tests/test_architecture.py``; no physics).
"""
