"""SIGINT/SIGTERM as a stop flag the training loop checks between steps."""

from __future__ import annotations

import logging
import signal
import threading

log = logging.getLogger(__name__)


class StopFlag:
    """A context manager: SIGINT/SIGTERM set ``reason``; a second Ctrl-C interrupts at once.

    Installed only in the main thread (elsewhere signals cannot be caught:
    the flag then stays unset and a Ctrl-C raises ``KeyboardInterrupt``
    as usual).  The previous handlers come back on exit.
    """

    def __init__(self):
        self.reason: str | None = None
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    self._previous[sig] = signal.signal(sig, self._handle)
                except (ValueError, OSError):  # pragma: no cover - exotic hosts
                    pass
        return self

    def _handle(self, signum, frame):
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.reason = signal.Signals(signum).name
        log.warning("%s received: stopping after this step and writing a checkpoint (Ctrl-C again to abort)",
                    self.reason)

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        return False
