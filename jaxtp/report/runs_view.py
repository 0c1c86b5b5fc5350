"""The two training runs a report is made of, read back from disk: config, final state, an
early state (the snapshot ``scripts/reproduce.py`` keeps in ``<run>/snapshots/``), metrics and
wall time, of every seed (a run of ``S`` seeds trained them in one vmapped program).

Layout of a reproduction (``scripts/reproduce.py``)::

    <out>/runs/stationary/   config.json, metrics.csv, checkpoints/, snapshots/, final.json
    <out>/runs/moving/       the same, trained on moving targets
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxtp.config import TrainConfig
from jaxtp.run import checkpoint as ckpt
from jaxtp.run.reader import load_run
from jaxtp.train import initial_state
from jaxtp.validation import ConfigError

REGIMES = ("stationary", "moving")  # run names = the training targets
SNAPSHOTS = "snapshots"


@dataclasses.dataclass
class RunView:
    """One run, every seed: the states carry a leading seed axis ``[S]`` (also when ``S = 1``)."""

    name: str
    path: Path
    config: TrainConfig
    seeds: tuple[int, ...]  # [S] the seeds: config.seed .. config.seed + S - 1
    final_state: Any  # TrainState, leaves [S, ...]
    final_iteration: int
    early_state: Any  # TrainState, leaves [S, ...]
    early_iteration: int
    early_source: str  # "snapshot" | "earliest kept checkpoint" | "final state (no earlier one saved)"
    metrics: list[dict]  # rows of every seed (column "seed"), by seed then iteration
    wall_s: float  # training wall time (all seeds together)


def early_iteration(iterations: int) -> int:
    """The "early in training" iteration: 20 (the paper's) when the run has that many, else
    about the first tenth (at least 1)."""
    if iterations >= 20:
        return 20
    return max(1, int(round(iterations / 10)))


def run_dirs(root: Path) -> dict[str, Path]:
    """``{"stationary": dir, "moving": dir}`` under ``root/runs/`` or directly under ``root``;
    ``ConfigError`` (one line) when ``root`` does not hold both runs."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"--from {root}: no such directory")
    for base in (root / "runs", root):
        found = {name: base / name for name in REGIMES if (base / name / "config.json").is_file()}
        if len(found) == len(REGIMES):
            return found
        if found:
            missing = [n for n in REGIMES if n not in found]
            raise ConfigError(f"--from {root}: found the {', '.join(found)} run in {base} but not {', '.join(missing)}")
    raise ConfigError(
        f"--from {root} holds no runs (expected {root / 'runs' / 'stationary'} and "
        f"{root / 'runs' / 'moving'} with config.json; create them with scripts/reproduce.py)"
    )


def _seed_axis(state, seeds: int):
    """``state`` with a leading seed axis (a single-seed run's state has none on disk)."""
    return jax.tree.map(lambda a: np.asarray(a)[None], state) if seeds == 1 else state


def _early(run_dir: Path, cfg: TrainConfig, seeds: int, final_iteration: int):
    """The earliest saved state before the final one: a snapshot, else the oldest checkpoint."""
    template = initial_state(cfg, seeds if seeds > 1 else 0)
    for folder, source in ((run_dir / SNAPSHOTS, "snapshot"), (run_dir / "checkpoints", "earliest kept checkpoint")):
        for path in ckpt.list_checkpoints(folder):  # oldest first
            try:
                state, manifest = ckpt.restore(path, template)
            except ckpt.CheckpointError:
                continue
            if int(manifest["iteration"]) < final_iteration or folder.name == SNAPSHOTS:
                return _seed_axis(state, seeds), int(manifest["iteration"]), source
    return None


def _wall_s(run_dir: Path, rows: list[dict]) -> float:
    try:
        return float(json.loads((run_dir / "final.json").read_text())["wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return float(sum(r.get("wall_s", 0.0) for r in rows))


def load_view(run_dir: Path, name: str) -> RunView:
    """Read one run; ``ConfigError`` when it is not a run or has no usable checkpoint."""
    saved = load_run(run_dir)
    final_state = _seed_axis(saved.state, saved.seeds)
    final_iteration = int(np.asarray(jax.device_get(final_state.iteration))[0])
    seeds = tuple(saved.config.seed + i for i in range(saved.seeds))
    rows = sorted(saved.metrics, key=lambda r: (r["seed"], r["iteration"]))
    if not rows or any(not saved.metric_rows(i) for i in range(saved.seeds)):
        raise ConfigError(f"{run_dir} has no metrics yet (train at least one iteration)")
    early = _early(Path(run_dir), saved.config, saved.seeds, final_iteration)
    if early is None:
        early = (final_state, final_iteration, "final state (no earlier one saved)")
    return RunView(
        name=name,
        path=Path(run_dir),
        config=saved.config,
        seeds=seeds,
        final_state=final_state,
        final_iteration=final_iteration,
        early_state=early[0],
        early_iteration=early[1],
        early_source=early[2],
        metrics=rows,
        wall_s=_wall_s(Path(run_dir), rows),
    )


def load_views(root: Path | None = None, dirs: dict[str, Path] | None = None) -> dict[str, RunView]:
    """Both runs, from a reproduction folder ``root`` or explicit ``dirs``; ``ConfigError`` when
    they do not train the same seeds (the claims compare seed ``i`` of one with seed ``i`` of the other)."""
    if dirs is None:
        if root is None:
            raise ValueError("load_views needs a reproduction folder (root) or the run directories (dirs)")
        dirs = run_dirs(root)
    views = {name: load_view(dirs[name], name) for name in REGIMES}
    seeds = {name: v.seeds for name, v in views.items()}
    if len(set(seeds.values())) > 1:
        raise ConfigError(
            "the runs must train the same seeds (the claims pair seed i of one with seed i of the other), got "
            + ", ".join(f"{name} {_seed_range(s)}" for name, s in seeds.items())
        )
    return views


def _seed_range(seeds: tuple[int, ...]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}..{seeds[-1]}"
