"""Experiment loggers for the runner's progress callback (``progress_fn(iteration, metrics)``).

Each logger is a callable ``logger(iteration, metrics)`` with ``close()``. ``metrics`` is one
row of ``metrics.csv`` (one seed: ``seed`` and every per-iteration metric); non-numeric and
non-finite entries are skipped. Names for ``scripts/train.py --logger``:

* ``csv``: the runner's ``metrics.csv``, always written (no logger object);
* ``tensorboard``: event files through tensorboardX, one directory per seed,
  ``<dir>/tensorboard/seed_<s>/``, a scalar per metric at step = iteration;
* ``wandb``: one Weights & Biases run under ``<dir>/wandb/``, metrics as ``seed_<s>/<name>`` at
  step = iteration. ``mode`` defaults to ``$WANDB_MODE`` or ``"offline"`` (no account, no
  network; ``wandb sync`` uploads it later).

tensorboardX and wandb are the ``log`` extra (``pip install -e .[log]``); without it asking for
the logger raises ``ConfigError`` naming the extra.
"""

from __future__ import annotations

import importlib
import math
import os
from pathlib import Path
from typing import Callable

from jaxtp.validation import ConfigError

LOGGER_NAMES = ("csv", "tensorboard", "wandb")
_MODULES = {"tensorboard": "tensorboardX", "wandb": "wandb"}
SKIPPED_KEYS = ("iteration", "seed")


def _import(name: str):
    module = _MODULES[name]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError(
            f"--logger {name} needs the log extra ({module} is not installed): pip install -e .[log]"
        ) from None


def scalars(metrics: dict) -> dict[str, float]:
    """The finite numeric entries of ``metrics`` except ``iteration`` and ``seed``."""
    out = {}
    for k, v in metrics.items():
        if k in SKIPPED_KEYS or isinstance(v, (bool, str)) or v is None:
            continue
        try:
            x = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(x):
            out[k] = x
    return out


class TensorBoardLogger:
    """Scalars into ``log_dir/seed_<s>/`` (tensorboardX ``SummaryWriter``), step = iteration."""

    def __init__(self, log_dir: Path):
        self._tbx = _import("tensorboard")
        self.log_dir = Path(log_dir)
        self._writers = {}

    def _writer(self, seed):
        if seed not in self._writers:
            self._writers[seed] = self._tbx.SummaryWriter(logdir=str(self.log_dir / f"seed_{seed}"))
        return self._writers[seed]

    def __call__(self, iteration: int, metrics: dict) -> None:
        w = self._writer(metrics.get("seed", 0))
        for k, v in scalars(metrics).items():
            w.add_scalar(k, v, global_step=int(iteration))
        w.flush()

    def close(self) -> None:
        for w in self._writers.values():
            w.close()
        self._writers.clear()


class WandbLogger:
    """One W&B run in ``directory`` (offline unless ``$WANDB_MODE`` says otherwise)."""

    def __init__(
        self,
        directory: Path,
        config: dict | None = None,
        project: str = "jaxtp",
        name: str | None = None,
        mode: str | None = None,
    ):
        wandb = _import("wandb")
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.run = wandb.init(
            project=project,
            dir=str(directory),
            config=config or {},
            name=name,
            mode=mode or os.environ.get("WANDB_MODE", "offline"),
            reinit="create_new",
        )

    def __call__(self, iteration: int, metrics: dict) -> None:
        if self.run is None:
            raise RuntimeError("the W&B logger is closed")
        seed = metrics.get("seed", 0)
        self.run.log({f"seed_{seed}/{k}": v for k, v in scalars(metrics).items()}, step=int(iteration))

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None


class Loggers:
    """Several loggers as one callable (``progress_fn``); ``close()`` closes each."""

    def __init__(self, loggers: list[Callable]):
        self.loggers = list(loggers)

    def __call__(self, iteration: int, metrics: dict) -> None:
        for log in self.loggers:
            log(iteration, metrics)

    def close(self) -> None:
        for log in self.loggers:
            log.close()


def check_names(names) -> list[str]:
    """Deduplicated ``names`` with ``csv`` first; ``ConfigError`` for an unknown name."""
    out = ["csv"]
    for n in names or ():
        if n not in LOGGER_NAMES:
            raise ConfigError(f"unknown logger {n!r}; choose from {', '.join(LOGGER_NAMES)}")
        if n not in out:
            out.append(n)
    return out


def make_loggers(names, run_dir: Path, config: dict | None = None) -> Loggers:
    """The loggers for ``names`` writing under ``run_dir`` (``csv`` is the runner's own file)."""
    names = check_names(names)
    for n in names[1:]:
        _import(n)  # every missing extra is reported before anything is created
    made = []
    for n in names[1:]:
        if n == "tensorboard":
            made.append(TensorBoardLogger(Path(run_dir) / "tensorboard"))
        elif n == "wandb":
            made.append(WandbLogger(Path(run_dir), config=config, name=Path(run_dir).name))
    return Loggers(made)
