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


class CellTooSmallError(GranmechError):
    """A periodic cell too small for the contact cutoff: a particle would touch its own
    periodic image (or one neighbour through two images).

    Attributes
    ----------
    face_height : float
        The smallest distance between opposite faces of the cell (m).
    cutoff : float
        The contact cutoff, twice the largest radius times (1 + contact tolerance) (m).
    """

    def __init__(self, face_height: float, cutoff: float, message: str | None = None):
        self.face_height = float(face_height)
        self.cutoff = float(cutoff)
        super().__init__(message or (
            f"periodic cell too small: face height {self.face_height:.4g} m is not more than twice the contact "
            f"cutoff {self.cutoff:.4g} m; use a larger cell or fewer/smaller particles"))


class RunError(GranmechError):
    """A computed state that cannot be trusted ended a run (exit status 1)."""

    exit_code = 1


def require(condition: bool, message: str) -> None:
    """Raise :class:`GranmechError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise GranmechError(message)
