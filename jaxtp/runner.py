"""Running a training job on disk: config, metrics, checkpoints, resume, lock, final summary.

``<run>/config.json``, ``<run>/metrics.csv`` (one row per iteration and seed),
``<run>/checkpoints/`` (see ``jaxtp.checkpoint``), ``<run>/final.json``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp import checkpoint as ckpt
from jaxtp.baselines.lqr import LQRController
from jaxtp.config import TrainConfig
from jaxtp.evaluate import evaluate_both
from jaxtp.progress import Progress
from jaxtp.train import evaluation_key, init_train_state, jit_iteration
from jaxtp.validation import ConfigError

FINAL_KEYS = ("J_stationary", "J_moving", "lqr_J_stationary", "lqr_J_moving")
RESUMABLE_FIELDS = ("iterations",)  # may differ when a run is resumed (to extend it)


class TrainingStopped(RuntimeError):
    """Training stopped on purpose (signal or repeated non-finite updates); state is saved."""


class RunLock:
    """``<run>/.lock`` holding the writer's PID. A live writer makes a second one refuse; a lock
    left by a dead process is taken over."""

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / ".lock"

    def __enter__(self):
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pid = _read_pid(self.path)
            if pid is not None and pid != os.getpid() and _alive(pid):
                raise ConfigError(f"run directory {self.path.parent} is in use by process {pid}") from None
            self.path.unlink(missing_ok=True)
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return self

    def __exit__(self, *exc):
        if _read_pid(self.path) == os.getpid():
            self.path.unlink(missing_ok=True)


def _read_pid(path: Path):
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def seed_keys(cfg: TrainConfig, n_seeds: int):
    """Seed ``i`` of a run is ``cfg.seed + i``: a multi-seed run equals single-seed runs."""
    return jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(max(n_seeds, 1))])


def initial_state(cfg: TrainConfig, n_seeds: int):
    keys = seed_keys(cfg, n_seeds)
    if n_seeds:
        return jax.vmap(lambda k: init_train_state(cfg, k))(keys)
    return init_train_state(cfg, keys[0])


def lqr_reference(cfg: TrainConfig, state, n_seeds: int) -> list[dict]:
    """The LQR's J on exactly the evaluation episodes (same noise) of each seed."""
    env = cfg.env_params().replace(rotation_deg=0.0)
    K = LQRController.params(cfg.kappa)
    keys = [evaluation_key(jax.tree.map(lambda a: a[i], state)) for i in range(n_seeds)] if n_seeds else [
        evaluation_key(state)
    ]
    out = []
    for k in keys:
        res = evaluate_both(k, LQRController(cfg.u_max), K, env)
        out.append({"lqr_J_stationary": float(res["stationary"].J), "lqr_J_moving": float(res["moving"].J)})
    return out


def save_config(run_dir: Path, cfg: TrainConfig, n_seeds: int) -> None:
    (run_dir / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "seeds": max(n_seeds, 1)}, indent=2))


def load_config(run_dir: Path) -> tuple[TrainConfig, int]:
    """``(config, seeds)`` of an existing run directory; ``ConfigError`` when it holds none."""
    path = Path(run_dir) / "config.json"
    if not Path(run_dir).is_dir():
        raise ConfigError(f"run directory {run_dir} does not exist")
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a training run (no config.json)")
    try:
        data = json.loads(path.read_text())
        return TrainConfig(**data["config"]), int(data["seeds"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a valid run config: {exc}") from None


def check_resume_config(saved: TrainConfig, requested: TrainConfig) -> None:
    """Refuse to resume with a config that differs in any field but ``RESUMABLE_FIELDS``."""
    for f in dataclasses.fields(TrainConfig):
        a, b = getattr(saved, f.name), getattr(requested, f.name)
        if f.name not in RESUMABLE_FIELDS and a != b:
            raise ConfigError(f"cannot resume: config field {f.name} is {b!r} here but {a!r} in the saved run")


def write_metrics_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    fields = list(rows[0]) if rows else ["iteration", "seed"]
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def summarize(rows: list[dict], n_seeds: int, wall_s: float) -> dict:
    """``final.json``: the last iteration's J and the LQR's, per seed and their mean."""
    last = max(r["iteration"] for r in rows)
    per_seed = [{k: r[k] for k in ("seed", *FINAL_KEYS)} for r in rows if r["iteration"] == last]
    final = {"iterations": last, **{k: float(np.mean([s[k] for s in per_seed])) for k in FINAL_KEYS}, "wall_s": wall_s}
    if n_seeds > 1:
        final["per_seed"] = per_seed
    return final


class _StopFlag:
    """SIGINT/SIGTERM set a flag; the loop finishes the iteration, checkpoints and stops."""

    def __init__(self):
        self.signum = None

    def __enter__(self):
        self.old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum, frame):
        if self.signum is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def _row_metrics(metrics: dict, seed_index: int, n_seeds: int) -> dict:
    pick = (lambda v: v[seed_index]) if n_seeds else (lambda v: v)
    return {k: float(pick(v)) for k, v in metrics.items()}


def bad_update_message(cfg: TrainConfig, rows: list[dict], iteration: int) -> str | None:
    """Message naming the model, iteration and last finite loss once a model has had
    ``max_bad_updates`` non-finite updates in a row."""
    for model in ("transition", "policy"):
        recent = [r for r in rows if r["iteration"] == iteration]
        if any(r[f"{model}_notfinite_count"] >= cfg.max_bad_updates for r in recent):
            finite = [r[f"{model}_loss"] for r in rows if math.isfinite(r[f"{model}_loss"])]
            last = finite[-1] if finite else float("nan")
            return (
                f"{model} model: {cfg.max_bad_updates} consecutive non-finite updates at iteration {iteration} "
                f"(last finite {model} loss {last:.6g}); parameters kept from before them"
            )
    return None


def run_training(
    cfg: TrainConfig,
    run_dir: Path,
    n_seeds: int = 1,
    resume: bool = False,
    keep: int = 3,
    checkpoint_every: int = 1,
    progress: bool = True,
    stop_after: int | None = None,
) -> dict:
    """Train (or resume) ``cfg`` in ``run_dir``; returns the ``final.json`` dict.

    ``n_seeds > 1`` trains seeds ``cfg.seed .. cfg.seed + n_seeds - 1`` in one vmapped program.
    ``stop_after`` stops (with a checkpoint) after that many iterations in total."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {run_dir} exists and is not a directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    if not os.access(run_dir, os.W_OK):
        raise ConfigError(f"run directory {run_dir} is not writable")
    vmapped = n_seeds if n_seeds > 1 else 0
    with RunLock(run_dir), _StopFlag() as stop:
        state = initial_state(cfg, vmapped)
        rows: list[dict] = []
        if resume:
            saved_cfg, saved_seeds = load_config(run_dir)
            check_resume_config(saved_cfg, cfg)
            if saved_seeds != max(n_seeds, 1):
                raise ConfigError(f"cannot resume: --seeds {n_seeds} here but {saved_seeds} in the saved run")
            if ckpt.list_checkpoints(run_dir / "checkpoints"):
                state, manifest, path = ckpt.restore_latest(run_dir / "checkpoints", state)
                rows = manifest["metrics"]
                print(f"resuming from {path} (iteration {manifest['iteration']})", file=sys.stderr)
        elif (run_dir / "config.json").exists():
            raise ConfigError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
        save_config(run_dir, cfg, n_seeds)
        lqr = lqr_reference(cfg, state, vmapped)
        step = jit_iteration(cfg, vmapped)
        start = int(np.max(np.asarray(state.iteration)))
        end = cfg.iterations if stop_after is None else min(cfg.iterations, stop_after)
        bar = Progress(end, start, enabled=progress)
        t_run = time.time()
        wall_before = sum(r["wall_s"] for r in rows if r["seed"] == cfg.seed)
        for it in range(start, end):
            t0 = time.time()
            new_state, metrics = step(state)
            metrics = jax.device_get(metrics)
            wall = time.time() - t0
            for s in range(max(n_seeds, 1)):
                rows.append({"iteration": it + 1, "seed": cfg.seed + s, **_row_metrics(metrics, s, vmapped),
                             **lqr[s], "wall_s": wall})
            state = new_state
            message = bad_update_message(cfg, rows, it + 1)
            if message is None and ((it + 1) % checkpoint_every == 0 or it + 1 == end or stop.signum):
                ckpt.save(run_dir / "checkpoints", it + 1, state, rows, keep=keep)
            write_metrics_csv(run_dir / "metrics.csv", rows)
            bar.update(it + 1, rows[-1])
            if message:
                raise TrainingStopped(message + f"; checkpoints in {run_dir / 'checkpoints'} are intact")
            if stop.signum:
                raise TrainingStopped(
                    f"stopped by signal {stop.signum} after iteration {it + 1}; resume with: "
                    f"python scripts/train.py --out {run_dir} --resume"
                )
        bar.close()
        final = summarize(rows, max(n_seeds, 1), wall_before + time.time() - t_run) if rows else {}
        (run_dir / "final.json").write_text(json.dumps(final, indent=2))
        return final
