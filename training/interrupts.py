"""SIGINT and SIGTERM of the long-running commands (``formation train``, ``eval``,
``demo``): one line on stderr instead of a traceback, exit code ``128 + signal``
(130 for SIGINT, 143 for SIGTERM), and files that are never left half-written.

- :func:`signals_interrupt`: while active (a ``with`` block in the main thread), SIGINT
  and SIGTERM raise :class:`Interrupted` (a ``KeyboardInterrupt``) in the main thread;
  the previous handlers are restored at its end.
- :func:`deferred`: a signal that arrives inside this block is raised when the block
  ends, so the block (writing a checkpoint, the final model and summary) runs to its end.
- :func:`signal_name` / :func:`exit_code`: the signal of an interruption and the exit
  code that reports it (a ``KeyboardInterrupt`` not raised by a signal counts as SIGINT).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state: dict[str, Any] = {"defer": 0, "pending": None}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM received (``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)


def _handler(signum: int, frame: Any) -> None:
    if _state["defer"]:
        if _state["pending"] is None:
            _state["pending"] = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def signals_interrupt() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread inside this block
    (elsewhere than in the main thread, signals cannot be handled: nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Run the block to its end even when SIGINT or SIGTERM arrives meanwhile; the signal
    is then raised (:class:`Interrupted`) right after the block. Nested blocks raise at
    the end of the outermost one. If the block itself raises, that exception propagates
    and a signal received meanwhile is dropped."""
    _state["defer"] += 1
    try:
        yield
    except BaseException:
        _state["defer"] -= 1
        if not _state["defer"]:
            _state["pending"] = None
        raise
    _state["defer"] -= 1
    if not _state["defer"] and _state["pending"] is not None:
        signum, _state["pending"] = _state["pending"], None
        raise Interrupted(signum)


def signal_name(exc: BaseException) -> str:
    """``"SIGINT"`` or ``"SIGTERM"``: the signal behind an interruption."""
    return signal.Signals(getattr(exc, "signum", signal.SIGINT)).name


def exit_code(exc: BaseException) -> int:
    """``128 + signal number``: 130 for SIGINT (or a bare KeyboardInterrupt), 143 for
    SIGTERM."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


__all__ = ["SIGNALS", "Interrupted", "deferred", "exit_code", "signal_name",
           "signals_interrupt"]
