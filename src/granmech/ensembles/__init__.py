"""Ensembles: many packings, seeds and pressures, with intervals, on Dask.

What lives here: :mod:`~granmech.ensembles.sweep` (``granmech sweep``: a grid of
packings x seeds, their Table 1 quantities and moduli with error bars; the bookkeeping,
tables and figures) with :mod:`~granmech.ensembles.sweep_file` (the sweep file's schema
and checks, each case's configuration), :mod:`~granmech.ensembles.tasks` (the task and
the serial and Dask backends) and :mod:`~granmech.ensembles.statistics` (means and 95 %
intervals over seeds, power-law fits);
:mod:`~granmech.ensembles.seeds` (``granmech reproduce --seeds``: the study as an
ensemble over seeds).  Dask is imported only where a cluster is used.

May import: everything below, up to :mod:`granmech.study` (layer 11 of
``tests/test_architecture.py``).
"""
