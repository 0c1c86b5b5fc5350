"""Progress callbacks for ``run_training(progress_fn=...)``: called as ``progress_fn(iteration,
metrics)`` after each iteration, with the iterations done and one seed's ``metrics.csv`` row of
that iteration; the runner calls it once per seed, in seed order.

``Progress``: a dependency-free progress line with ETA and the latest losses and J (to stderr;
rewritten in place on a terminal). ``JsonLines``: one JSON object per call. Given ``seed``, both
show only that seed's rows, one per iteration (the scripts show the last seed's, and send every
seed's row to ``jaxtp.run.loggers``). Quiet: pass no ``progress_fn``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import IO


def _shown(seed: int | None, metrics: dict) -> bool:
    """Whether a callback showing ``seed`` (None: every row) shows this row."""
    return seed is None or metrics.get("seed") == seed


def _fmt_s(s: float) -> str:
    s = int(max(s, 0))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """The progress line up to iteration ``total``. The ETA is measured from this object's
    creation; the first iteration reported marks where this session started."""

    def __init__(self, total: int, stream: IO[str] | None = None, seed: int | None = None):
        self.total, self.start, self.seed = total, None, seed
        self.stream = sys.stderr if stream is None else stream
        self.t0 = time.time()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, iteration: int, metrics: dict) -> None:
        if not _shown(self.seed, metrics):
            return
        if self.start is None:
            self.start = iteration - 1
        elapsed = time.time() - self.t0
        rate = elapsed / max(iteration - self.start, 1)
        width = 20
        filled = int(width * iteration / max(self.total, 1))
        m = metrics.get
        nan = float("nan")
        line = (
            f"iter {iteration}/{self.total} [{'#' * filled}{'.' * (width - filled)}] "
            f"ETA {_fmt_s(rate * (self.total - iteration))}  "
            f"L_trans {m('transition_loss', nan):.3f}  L_pol {m('policy_loss', nan):.4f}  "
            f"J_stat {m('J_stationary', nan):.3f}  J_mov {m('J_moving', nan):.3f}  "
            f"(LQR {m('lqr_J_stationary', nan):.3f}/{m('lqr_J_moving', nan):.3f})"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line on a terminal (after the last iteration)."""
        if self.tty:
            self.stream.write("\n")


class JsonLines:
    """``{"iteration": I, <metric>: value, ...}`` per iteration, one line each, strict JSON: a
    non-finite number (the policy loss before ``policy_delay``, a skipped update) is ``null``."""

    def __init__(self, stream: IO[str] | None = None, seed: int | None = None):
        self.stream, self.seed = (sys.stderr if stream is None else stream), seed

    def __call__(self, iteration: int, metrics: dict) -> None:
        if not _shown(self.seed, metrics):
            return
        row = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in metrics.items()}
        self.stream.write(json.dumps({**row, "iteration": iteration}, allow_nan=False) + "\n")
        self.stream.flush()

    def close(self) -> None:
        pass
