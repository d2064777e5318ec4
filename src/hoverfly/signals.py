"""Ctrl-C and SIGTERM as requests to stop at the next safe point, not exceptions in the middle of a kernel.

A KeyboardInterrupt raised while a numba kernel runs comes out as a SystemError and loses the run, so
:func:`install` replaces the handlers: the first SIGINT or SIGTERM only records the request, and the long
loops call :func:`checkpoint` between steps, which raises KeyboardInterrupt there, where the pipelines
catch it and write a consistent run folder.  A second SIGINT raises at once (the user insists).
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

INTERRUPTED = "interrupted"
TERMINATED = "terminated"
EXIT_CODES = {INTERRUPTED: 130, TERMINATED: 143}

_reason: str | None = None
_installed = False


def _handler(signum: int, frame: FrameType | None) -> None:
    global _reason
    if signum == signal.SIGINT and _reason == INTERRUPTED:
        raise KeyboardInterrupt
    _reason = TERMINATED if signum == signal.SIGTERM else INTERRUPTED


def install() -> None:
    """Route SIGINT and SIGTERM to a stop request (main thread only; elsewhere a no-op)."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    _installed = True


def requested() -> str | None:
    """``"interrupted"`` or ``"terminated"`` once a stop was asked for, else None."""
    return _reason


def checkpoint() -> None:
    """Raise KeyboardInterrupt here if a stop was asked for (call between steps of a long loop)."""
    if _reason is not None:
        raise KeyboardInterrupt


def stop_or(condition: object) -> bool:
    """For ``stop_when`` callbacks: raise at a stop request, else the condition's truth."""
    checkpoint()
    return bool(condition() if callable(condition) else condition)


def reset() -> None:
    """Forget a stop request (tests, and a process that goes on after a handled stop)."""
    global _reason
    _reason = None


def ended(default: str = INTERRUPTED) -> str:
    """How an interrupted run ended: "terminated" after SIGTERM, else ``default``."""
    return _reason if _reason is not None else default
