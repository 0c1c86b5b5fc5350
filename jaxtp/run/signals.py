"""SIGINT/SIGTERM during training: finish the iteration, checkpoint, stop (see ``jaxtp.run.runner``)."""

from __future__ import annotations

import signal
import threading


class StopFlag:
    """While active, SIGINT/SIGTERM set ``signum`` instead of killing the process; the training
    loop finishes the current iteration, writes a checkpoint and stops. A second signal raises
    ``KeyboardInterrupt`` at once. Outside the main thread (where Python cannot install signal
    handlers) it does nothing."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = None
        self.old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def _handle(self, signum, frame):
        if self.signum is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self.signum = signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)
        self.old = {}
