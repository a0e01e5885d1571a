"""SIGTERM unwinds like Ctrl-C, so an experiment stopped either way cleans up the same way.

Python turns SIGINT into KeyboardInterrupt, but dies at once on SIGTERM (the signal that
``kill``, systemd, batch schedulers and container runtimes send), skipping every ``finally``:
worker processes stay behind and the result folder stays locked until they end. Inside
`termination_as_interrupt`, SIGTERM raises `Terminated`, a KeyboardInterrupt, so
the code that stops workers and keeps finished runs on Ctrl-C also runs on SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "deferred_interrupts", "interrupt_exit_code", "interrupt_signal_name",
           "termination_as_interrupt"]


class Terminated(KeyboardInterrupt):
    """The process received ``signum`` (SIGTERM) and is unwinding to stop."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)


def _raise_terminated(signum: int, frame: object) -> None:
    # One request is enough: a second SIGTERM must not interrupt the cleanup of the first.
    signal.signal(signum, signal.SIG_IGN)
    raise Terminated(signum)


@contextlib.contextmanager
def termination_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises `Terminated` in the main thread.

    Does nothing outside the main thread (only it may set signal handlers) or when SIGTERM is
    not at its default action (whoever set another handler or ignores it keeps it).
    """
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def interrupt_signal_name(exc: KeyboardInterrupt) -> str:
    """``SIGTERM`` for `Terminated`, ``SIGINT`` for a plain KeyboardInterrupt."""
    return signal.Signals(getattr(exc, "signum", signal.SIGINT)).name


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """The shell's convention for a process ended by a signal: 128 + its number."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """While inside, SIGINT and SIGTERM wait; on leaving, the first one received acts.

    For code that is not safe to interrupt between two bytecodes: ``zipfile`` raises its own
    ValueError over a KeyboardInterrupt that lands while it opens a member, and the runner
    would then record an interrupted run as a failed one and go on. Only Python-level
    handlers are deferred (signals at their default action or ignored keep it), and only in
    the main thread, the one Python raises interrupts in. Keep the block short: the user's
    Ctrl-C waits for it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[tuple[int, object]] = []
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            handler = signal.getsignal(sig)
            if callable(handler):
                previous[sig] = handler
                signal.signal(sig, lambda signum, frame: received.append((signum, frame)))
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if received:
            signum, frame = received[0]
            previous[signum](signum, frame)  # raises KeyboardInterrupt or Terminated
