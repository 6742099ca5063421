"""One convention for the cells of every CSV file granmech writes.

docs/conventions.md, "CSV files": a missing value -- ``None``, or a float NaN (the
interval of a single case, a claim without a deciding figure, a modulus not computed)
-- is an **empty cell**, never ``nan``; a float is written with all its digits
(``repr``: it reads back bit for bit), infinities as ``inf`` / ``-inf``; a boolean as
``True`` / ``False``; an integer as itself; anything else as ``str``.
:func:`read_float` reads a numeric cell back (an empty cell is NaN).

It imports nothing of granmech: every layer may use it.
"""

from __future__ import annotations

import csv
import math
import numbers
import os
from collections.abc import Iterable

import numpy as np

__all__ = ["cell", "read_float", "write_rows"]


def cell(value) -> str:
    """The text of one CSV cell (the convention above).

    >>> [cell(v) for v in (None, float("nan"), 0.1, float("inf"), 3, True, "a")]
    ['', '', '0.1', 'inf', '3', 'True', 'a']
    """
    if value is None:
        return ""
    if isinstance(value, (bool, str, np.bool_)):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        return "" if math.isnan(x) else repr(x)
    return str(value)


def read_float(text: str) -> float:
    """A numeric cell as a float: an empty cell (a missing value) is NaN.

    Raises ValueError for text that is neither empty nor a number.
    """
    text = text.strip()
    return math.nan if text == "" else float(text)


def write_rows(path: str, header: list[str], rows: Iterable[Iterable], atomic: bool = False) -> str:
    """Write ``header`` and ``rows`` (each a sequence of values, :func:`cell`-formatted)
    to ``path``; with ``atomic``, through a temporary file renamed over it.  Returns
    ``path``."""
    target = f"{path}.{os.getpid()}.tmp" if atomic else path
    with open(target, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows([cell(v) for v in row] for row in rows)
    if atomic:
        os.replace(target, path)
    return path
