"""SIGINT and SIGTERM of the long-running commands (``formation train``, ``eval``,
``demo``, ``sweep``, ``train --backend rllib``): one line on stderr instead of a
traceback, exit code ``128 + signal`` (130 for SIGINT, 143 for SIGTERM), and files that
are never left half-written.

- :func:`signals_interrupt`: while active (a ``with`` block in the main thread), SIGINT
  and SIGTERM raise :class:`Interrupted` (a ``KeyboardInterrupt``) in the main thread;
  the previous handlers are restored at its end.
- :func:`deferred`: a signal that arrives inside this block is raised when the block
  ends, so the block (writing a checkpoint, the final model and summary) runs to its end.
- :func:`library_start` / :func:`reclaim`: around a library's start-up that installs
  SIGTERM handlers of its own (``ray.init``: a Python handler that calls ``sys.exit(15)``
  and, in Ray's C++ core, a failure handler that prints a stack trace): this module's
  handler stays or is put back, and a signal meanwhile can wait for the start-up to end,
  so SIGTERM of a Ray driver takes the same path as Ctrl-C (``ray.shutdown()`` in a
  ``finally``).
- :func:`signal_name` / :func:`exit_code`: the signal of an interruption and the exit
  code that reports it (a ``KeyboardInterrupt`` not raised by a signal counts as SIGINT).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator, Sequence
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state: dict[str, Any] = {"defer": 0, "pending": None, "active": 0}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM received (``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)


FOREIGN_CALLBACKS = ("llvmlite",)
"""Packages whose Python callbacks C code calls (numba's compiler, through llvmlite's
object cache): an exception raised inside one is printed as "Exception ignored" and
dropped, so a signal that lands there is delivered again once the callback has returned."""


def _in_foreign_callback(frame: Any) -> bool:
    while frame is not None:
        if any(p in frame.f_code.co_filename for p in FOREIGN_CALLBACKS):
            return True
        frame = frame.f_back
    return False


def _handler(signum: int, frame: Any) -> None:
    if _state["defer"]:
        if _state["pending"] is None:
            _state["pending"] = signum
        return
    if _in_foreign_callback(frame):
        timer = threading.Timer(0.05, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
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
    _state["active"] += 1
    try:
        yield
    finally:
        _state["active"] -= 1
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


def reclaim() -> None:
    """Install this module's handler on SIGINT and SIGTERM again, inside a
    :func:`signals_interrupt` block in the main thread, after a library replaced it (the
    handlers that block restores at its end stay the ones from before it). Elsewhere
    nothing changes."""
    if _state["active"] and threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, _handler)


def _ignore(*args: Any, **kwargs: Any) -> None:
    return None


@contextlib.contextmanager
def library_start(hold: bool = True, setters: Sequence[tuple[Any, str]] = ()) -> Iterator[None]:
    """Around the start-up of a library that installs SIGTERM handlers of its own, inside
    :func:`signals_interrupt` (``ray.init`` sets a Python handler that calls
    ``sys.exit(15)``, and Ray's C++ core a failure handler that prints a stack trace).

    - ``setters``: ``(module, name)`` of the library's functions that install such a
      handler (``ray._private.utils.set_sigterm_handler``); inside the block they do
      nothing, so this module's handler stays.
    - ``hold``: the block runs to its end when SIGINT or SIGTERM arrives meanwhile, which is
      then raised right after it (as :func:`deferred`): a start-up cut short can leave
      processes behind that nothing stops (Ray's agents wait forever for a GCS that is gone).
    - At the end :func:`reclaim`: whatever the library installed anyway is replaced by this
      module's handler again.
    - A ``SystemExit(15)`` out of the block (the library's own SIGTERM handler ran after
      all) becomes ``Interrupted(SIGTERM)``.
    """
    saved = [(obj, name, getattr(obj, name)) for obj, name in setters if hasattr(obj, name)]
    for obj, name, _ in saved:
        setattr(obj, name, _ignore)
    try:
        with deferred() if hold else contextlib.nullcontext():
            try:
                yield
            finally:
                for obj, name, original in saved:
                    setattr(obj, name, original)
                reclaim()
    except SystemExit as exc:
        if _state["active"] and exc.code == int(signal.SIGTERM):
            raise Interrupted(signal.SIGTERM) from None
        raise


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


__all__ = [
    "SIGNALS",
    "Interrupted",
    "deferred",
    "exit_code",
    "library_start",
    "reclaim",
    "signal_name",
    "signals_interrupt",
]
