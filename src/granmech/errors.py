"""Errors raised by granmech.

Every misuse raises :class:`GranmechError` (a ``ValueError``) whose message is one
line naming the problem and, where there is one, the fix.  The command line prints
that line and exits with the error's ``exit_code`` (2 for bad input); it never shows
a traceback for such errors.

:class:`RunError` is the other kind: the input was valid, but a computed state cannot
be trusted (a non-finite stress, a stress ratio outside the physically possible
range, ...).  The run stops there, keeps what it computed before, and the command
line exits with status 1 and the one-line reason.
"""


class GranmechError(ValueError):
    """Bad input or a request granmech cannot honour; the message says why."""

    #: exit status of the command line for this error
    exit_code = 2


class RunError(GranmechError):
    """A computed state that cannot be trusted ended a run (exit status 1)."""

    exit_code = 1


def require(condition: bool, message: str) -> None:
    """Raise :class:`GranmechError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise GranmechError(message)
