"""How a command stops: SIGTERM (``kill``) and SIGINT (Ctrl-C) both ask for a clean stop.

The first signal raises :class:`StopRequested` (a ``KeyboardInterrupt``) in the main thread, which
every long phase already turns into a clean ending (a training session writes its final checkpoint; a
command prints one line and exits 130); where Python would swallow it (it landed in a weakref
callback), it is raised again. Signals after the first are only recorded: the stop they asked for is
under way, and a second exception raised inside its clean-up (a ``finally`` that waits for a child
process) would leave that child behind. ``kill -9`` still ends a command at once.

While a phase that has its own graceful stop runs (Ray Tune's experiment loop), :func:`deferred_to`
hands the first signal to that phase instead of raising. Nothing here imports Ray (the runtime keeps
``ray.init`` from replacing these handlers).
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

EXIT_CODE = 130  # as a shell reports a command ended by Ctrl-C
SIGNALS = (signal.SIGTERM, signal.SIGINT)

_received: list[int] = []
_defer_to: list[Callable[[], None]] = []


class StopRequested(KeyboardInterrupt):
    """The first stop signal, as the interrupt every long phase turns into a clean ending."""


def _on_signal(signum: int, frame) -> None:
    _received.append(signum)
    if len(_received) > 1:
        return
    if _defer_to:
        _defer_to[-1]()
        return
    raise StopRequested


def install() -> None:
    """Makes SIGTERM, and SIGINT unless it is ignored (a command started in the background with ``&``),
    stop this process cleanly; called again, it puts the handlers back in the kernel after a library
    replaced them below Python. Only the main thread can install handlers; elsewhere (a Tune trial's
    thread) this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        return
    guard_swallowed_stops()
    for sig in SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _on_signal)


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """:func:`install` for the block, with a fresh record; the previous handlers are back after it."""
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    reset()
    install()
    try:
        yield
    finally:
        if threading.current_thread() is threading.main_thread():
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def installed() -> bool:
    """Whether this process stops on SIGTERM through this module."""
    return signal.getsignal(signal.SIGTERM) is _on_signal


def requested() -> bool:
    """Whether a stop signal has arrived since :func:`install` (or :func:`reset`)."""
    return bool(_received)


def reset() -> None:
    _received.clear()


@contextlib.contextmanager
def deferred_to(stop: Callable[[], None]) -> Iterator[None]:
    """Within the block the first signal calls ``stop()`` (which must return at once) instead of
    raising; a signal that arrived before the block is passed on at its start."""
    _defer_to.append(stop)
    try:
        if len(_received) == 1:
            stop()
        yield
    finally:
        _defer_to.pop()


def quiet_exit() -> None:
    """Ignores the stop signals for the rest of the process: the exit code already decided stands.
    (While it shuts down, Python puts the default action back for every signal a Python function
    handles, not for an ignored one; a SIGTERM then would end the process with -15 and no message.
    Ignoring is process-wide, where blocking would hold for one thread only.)"""
    if threading.current_thread() is threading.main_thread():
        for sig in SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


def _on_unraisable(unraisable) -> None:
    """Python swallows an exception raised where it cannot propagate (a weakref callback, a ``__del__``)
    and prints "Exception ignored ... Traceback"; a signal handler's exception lands there by chance.
    A swallowed ``SystemExit`` (Ray's SIGTERM handler in a worker) ends the process as it asked; a
    swallowed first stop is asked for again, so the command still stops cleanly."""
    error = unraisable.exc_value
    if isinstance(error, SystemExit):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(error.code if isinstance(error.code, int) else 1)
    if isinstance(error, StopRequested) and _received:
        # asked again from another thread, a moment on: by then the main thread has left this hook (an
        # exception raised inside the hook itself would be swallowed for good); if it lands in another
        # callback, this hook asks again
        threading.Timer(0.01, _thread.interrupt_main, (_received.pop(),)).start()
        return
    _previous_unraisable[0](unraisable)


_previous_unraisable: list = []


def guard_swallowed_stops() -> None:
    """Installs :func:`_on_unraisable` (once; process-wide, so any thread may call it, as a Tune trial's
    function and a Ray actor's constructor do)."""
    if sys.unraisablehook is not _on_unraisable:
        _previous_unraisable[:] = [sys.unraisablehook]
        sys.unraisablehook = _on_unraisable
