"""Stopping cleanly: SIGTERM and SIGHUP become an exception, so that ``finally`` blocks remove what was
half-written. Plain Python, shipped in the extension for the batch command as well as used by the CLI."""

from __future__ import annotations

import contextlib
import signal
import threading

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class Stopped(Exception):
    """A SIGTERM or SIGHUP arrived while the command ran; ``consequence`` says what that left as it was."""

    def __init__(self, signal_number: int, consequence: str):
        super().__init__(f"stopped by {signal.Signals(signal_number).name}; {consequence}")
        self.signal_number = signal_number


@contextlib.contextmanager
def signals_raise(consequence: str):
    """Within it, SIGTERM and SIGHUP raise :class:`Stopped` with ``consequence`` in its message."""
    if threading.current_thread() is not threading.main_thread():  # only the main thread may set handlers
        yield
        return

    def stop(signal_number, frame):
        raise Stopped(signal_number, consequence)

    previous = {number: signal.signal(number, stop) for number in STOP_SIGNALS}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, signal.SIG_DFL if handler is None else handler)
