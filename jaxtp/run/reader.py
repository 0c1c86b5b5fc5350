"""Reading a saved training run back: its config, newest valid checkpoint and metrics.

Imports only what it reads (``jaxtp.run.files`` for config.json, ``jaxtp.run.checkpoint``, and
``jaxtp.train.initial_state`` for the template the state is read into): never the runner, the
lock or the signal handling.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import jax

from jaxtp.config import TrainConfig
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.files import load_config
from jaxtp.train import initial_state
from jaxtp.validation import ConfigError

log = logging.getLogger(__name__)


@dataclasses.dataclass
class SavedRun:
    path: Path
    config: TrainConfig
    seeds: int
    state: Any  # TrainState; leading seed axis when seeds > 1
    metrics: list[dict]  # one row per iteration and seed
    checkpoint: Path

    def seed_state(self, index: int = 0):
        """The TrainState of seed ``index`` (no seed axis)."""
        if not 0 <= index < self.seeds:
            raise ConfigError(f"seed index {index} out of range for a run of {self.seeds} seeds")
        if self.seeds == 1:
            return self.state
        return jax.tree.map(lambda a: a[index], self.state)

    def metric_rows(self, seed_index: int = 0) -> list[dict]:
        seed = self.config.seed + seed_index
        return [r for r in self.metrics if r["seed"] == seed]


def load_run(run_dir) -> SavedRun:
    """Load ``run_dir``; ``ConfigError`` when it is not a run or holds no valid checkpoint."""
    run_dir = Path(run_dir)
    cfg, seeds = load_config(run_dir)
    template = initial_state(cfg, seeds if seeds > 1 else 0)
    try:
        with ckpt.warnings_as_log(log):  # a damaged checkpoint: one warning line, then the older one
            state, manifest, path = ckpt.restore_latest(run_dir / "checkpoints", template)
    except ckpt.CheckpointError as exc:
        raise ConfigError(f"{run_dir} holds no usable checkpoint: {exc}") from None
    return SavedRun(run_dir, cfg, seeds, state, manifest["metrics"], path)
