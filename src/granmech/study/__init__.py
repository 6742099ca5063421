"""The study: the paper's tables, figures and statements, reproduced and judged.

What lives here: :mod:`~granmech.study.reproduce` (``granmech reproduce``: the driver that
makes every table and figure of the paper at its stages), :mod:`~granmech.study.claims`
(each statement of the paper and the written rule that judges it),
:mod:`~granmech.study.measurements` (what the claims are judged on, read from the runs),
:mod:`~granmech.study.report` and :mod:`~granmech.study.pages` (the tables and the
self-contained ``report.html``), :mod:`~granmech.study.beyond` (the other hypotheses on
the same packings), :mod:`~granmech.study.sizes` (the study at several sizes),
:mod:`~granmech.study.figures` (one function per figure of the paper) with
:mod:`~granmech.study.plotting` (their shared machinery) and
:mod:`~granmech.study.run_figures` (every figure of a run folder),
:mod:`~granmech.study.run_analysis` (``granmech analyze``:
a run folder's tables and stages) and :mod:`~granmech.study.report_info` (the Table 1
quantities of a packing).

May import: everything below, up to :mod:`granmech.runs` (layer 10 of
``tests/test_architecture.py``).
"""
