"""The times in progress lines: one format for every command's elapsed and remaining time.

May import: nothing of granmech (layer 1 of ``tests/test_architecture.py``).
"""

from __future__ import annotations

import math

__all__ = ["clock"]


def clock(seconds: float) -> str:
    """``seconds`` as a progress line shows it: ``"42s"``, ``"3m05s"`` (minutes beyond an
    hour too: ``"125m00s"``), ``"?"`` where it is not finite (an ETA before any case ended)."""
    if not math.isfinite(seconds):
        return "?"
    seconds = round(seconds)
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"
