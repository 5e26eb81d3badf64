"""Ctrl-C and SIGTERM at awkward moments: a critical section that must finish (the final writes
of a run, the report of an interrupted one) defers them and lets the caller know afterwards."""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["Terminated", "deferred_interrupts", "first_signal_stops"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (state saved) but reported as what it was."""

    signal_name = "SIGTERM"


class _Pending:
    def __init__(self):
        self.signals: list = []

    def __bool__(self):
        return bool(self.signals)

    @property
    def name(self) -> str:
        return "SIGTERM" if signal.SIGTERM in self.signals else "Ctrl-C"


@contextlib.contextmanager
def _handled(handler_for):
    """Run the block with ``handler_for(record)`` handling SIGINT and SIGTERM, ``record`` being
    the handler that only notes a signal in the record yielded; the previous handlers come back
    afterwards. Outside the main thread, where Python cannot install handlers, the block runs
    unprotected."""
    pending = _Pending()
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def record(signum, frame):
        pending.signals.append(signum)

    handler = handler_for(record)
    for s in previous:
        signal.signal(s, handler)
    try:
        yield pending
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def deferred_interrupts():
    """Run the block with SIGINT and SIGTERM recorded instead of raised; yields a record that is
    true if one arrived (``.name`` says which). Outside the main thread, where Python cannot
    install handlers, the block runs unprotected."""
    return _handled(lambda record: record)


def first_signal_stops():
    """Run the block with the first SIGINT raised as KeyboardInterrupt and the first SIGTERM as
    :class:`Terminated`, as usual, and every signal after it recorded instead: the record it
    yields is true if one arrived. The first signal stops the work; a second one, however soon,
    cannot then break off the saving and reporting of the first (with Python's own handler a
    Ctrl-C 20 ms after a SIGTERM lost the output mesh). Outside the main thread the block runs
    unprotected."""

    def stopping(record):
        def first(signum, frame):
            # before raising: the unwinding must not meet another signal
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, record)
            raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
        return first

    return _handled(stopping)
