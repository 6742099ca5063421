"""Errors raised by granmech.

Every misuse raises :class:`GranmechError` (a ``ValueError``) whose message is one
line naming the problem and, where there is one, the fix.  The command line prints
that line and exits with status 2; it never shows a traceback for such errors.
"""


class GranmechError(ValueError):
    """Bad input or a request granmech cannot honour; the message says why."""


def require(condition: bool, message: str) -> None:
    """Raise :class:`GranmechError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise GranmechError(message)
