"""Ctrl-C that ends a command cleanly, wherever it lands.

Python's own SIGINT handler raises :class:`KeyboardInterrupt` at the next point the
interpreter runs.  When that point lies inside the call machinery of a compiled
(numba) function, the function returns a result with the exception set and CPython
turns it into ``SystemError: CPUDispatcher(...) returned a result with an exception
set`` -- a traceback and exit status 1 instead of the documented 130 (measured: 7 of
12 Ctrl-C on a relaxation run before this module).

So the command line installs :func:`install` 's handler: outside compiled code it
raises :class:`KeyboardInterrupt` as Python's does; inside a :func:`compiled` block it
only notes the interrupt, and the block raises it when it ends -- between compiled
chunks, where every array is consistent and no increment has been committed half.
Library code wraps each long compiled call (the relaxation engine's step loop) in
:func:`compiled`, or a Python loop over compiled calls (the generation's FIRE steps)
in one block with a :func:`check` at the top of each step.  A ``SystemError`` caused by an
interrupt that still slips through (a compiled call not wrapped) is recognised by
:func:`is_interrupt` and treated as the interrupt it is, never as a failure of the
computation.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["install", "compiled", "check", "is_interrupt", "raise_if_interrupt"]

_depth = 0  # how many compiled() blocks are open (main thread only)
_pending = False  # an interrupt arrived inside one


def _handler(signum, frame):  # noqa: ARG001 -- the signal module's signature
    global _pending
    if _depth > 0:
        _pending = True  # raised when the compiled block ends
        return
    raise KeyboardInterrupt


def install() -> None:
    """Make SIGINT deferrable by :func:`compiled` blocks (main thread; a no-op where
    SIGINT is ignored, as in a background job of a non-interactive shell, or where
    another handler than Python's default is installed)."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _handler)


@contextmanager
def compiled():
    """A block of compiled calls that an interrupt does not break into.

    An interrupt that arrives inside is raised as :class:`KeyboardInterrupt` when the
    outermost block ends (also when it ends by another exception, which then becomes
    the interrupt's context).
    """
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0 and _pending:
            _pending = False
            raise KeyboardInterrupt


def check() -> None:
    """A point inside a :func:`compiled` block where a noted interrupt is raised at once
    (the top of each step of a Python loop over compiled calls)."""
    global _pending
    if _pending:
        _pending = False
        raise KeyboardInterrupt


def is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is an interrupt, or an error an interrupt caused (the
    ``SystemError`` of a compiled call interrupted inside)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def raise_if_interrupt(exc: BaseException) -> None:
    """Raise :class:`KeyboardInterrupt` if ``exc`` is one (see :func:`is_interrupt`):
    for the ``except Exception`` of code that records a failure and goes on."""
    if is_interrupt(exc):
        raise KeyboardInterrupt from None
