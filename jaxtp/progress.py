"""A dependency-free progress line with ETA and the latest losses and J (to stderr)."""

from __future__ import annotations

import sys
import time


def _fmt_s(s: float) -> str:
    s = int(max(s, 0))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    def __init__(self, total: int, start: int = 0, enabled: bool = True, stream=sys.stderr):
        self.total, self.start, self.enabled, self.stream = total, start, enabled, stream
        self.t0 = time.time()
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, done: int, row: dict) -> None:
        if not self.enabled:
            return
        elapsed = time.time() - self.t0
        rate = elapsed / max(done - self.start, 1)
        width = 20
        filled = int(width * done / max(self.total, 1))
        line = (
            f"iter {done}/{self.total} [{'#' * filled}{'.' * (width - filled)}] "
            f"ETA {_fmt_s(rate * (self.total - done))}  "
            f"L_trans {row.get('transition_loss', float('nan')):.3f}  L_pol {row.get('policy_loss', float('nan')):.4f}  "
            f"J_stat {row.get('J_stationary', float('nan')):.3f}  J_mov {row.get('J_moving', float('nan')):.3f}  "
            f"(LQR {row.get('lqr_J_stationary', float('nan')):.3f}/{row.get('lqr_J_moving', float('nan')):.3f})"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
