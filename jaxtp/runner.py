"""Running a training job on disk: config, metrics, checkpoints, resume, lock, final summary.

``<run>/config.json``, ``<run>/metrics.csv`` (one row per iteration and seed),
``<run>/checkpoints/`` (see ``jaxtp.checkpoint``), ``<run>/final.json``, ``<run>/.lock``.

Reliability: the checkpoint (state and metrics so far) is the source of truth; ``metrics.csv``
is rewritten from it on resume, so it never runs ahead of the restored iteration. Every random
draw comes from the seed and the iteration, so a run killed at any moment and resumed ends
exactly like an uninterrupted one. SIGINT/SIGTERM finish the iteration, checkpoint and raise
``TrainingStopped`` (exit code ``128 + signal``); ``cfg.max_bad_updates`` consecutive non-finite
updates of a model raise it too (exit code 3) without checkpointing the bad iteration.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtp import checkpoint as ckpt
from jaxtp import faults
from jaxtp.baselines.lqr import LQRController
from jaxtp.config import TrainConfig
from jaxtp.evaluate import evaluate_both
from jaxtp.progress import Progress
from jaxtp.run_files import (  # noqa: F401  (re-exported)
    RESUMABLE_FIELDS,
    RunWriteError,
    atomic_write_text,
    check_resume_config,
    config_difference,
    load_config,
    save_config,
    write_metrics_csv,
    writing,
)
from jaxtp.run_lock import RunLock, _alive, _read_pid  # noqa: F401  (re-exported)
from jaxtp.run_signals import StopFlag
from jaxtp.sharding import place_seeds
from jaxtp.train import evaluation_key, init_train_state, jit_iteration
from jaxtp.validation import ConfigError

_StopFlag = StopFlag  # the old private name
FINAL_KEYS = ("J_stationary", "J_moving", "lqr_J_stationary", "lqr_J_moving")
EXIT_NONFINITE = 3  # TrainingStopped.exit_code after repeated non-finite updates


class TrainingStopped(RuntimeError):
    """Training stopped on purpose (signal or repeated non-finite updates); the checkpoints
    written so far are valid. ``exit_code``: 3 for non-finite updates, 128 + signal number for
    a signal."""

    def __init__(self, message: str, exit_code: int = EXIT_NONFINITE):
        super().__init__(message)
        self.exit_code = exit_code


def resume_hint(run_dir: Path) -> str:
    return f"python scripts/train.py --out {run_dir} --resume"


def seed_keys(cfg: TrainConfig, n_seeds: int):
    """Seed ``i`` of a run is ``cfg.seed + i``: a multi-seed run equals single-seed runs."""
    return jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(max(n_seeds, 1))])


def initial_state(cfg: TrainConfig, n_seeds: int):
    keys = seed_keys(cfg, n_seeds)
    if n_seeds:
        return place_seeds(jax.vmap(lambda k: init_train_state(cfg, k))(keys))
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


def summarize(rows: list[dict], n_seeds: int, wall_s: float) -> dict:
    """``final.json``: the last iteration's J and the LQR's, per seed and their mean."""
    last = max(r["iteration"] for r in rows)
    per_seed = [{k: r[k] for k in ("seed", *FINAL_KEYS)} for r in rows if r["iteration"] == last]
    final = {"iterations": last, **{k: float(np.mean([s[k] for s in per_seed])) for k in FINAL_KEYS}, "wall_s": wall_s}
    if n_seeds > 1:
        final["per_seed"] = per_seed
    return final


def _row_metrics(metrics: dict, seed_index: int, n_seeds: int) -> dict:
    pick = (lambda v: v[seed_index]) if n_seeds else (lambda v: v)
    return {k: float(pick(v)) for k, v in metrics.items()}


def bad_update_message(cfg: TrainConfig, rows: list[dict], iteration: int) -> str | None:
    """Message naming the model, iteration and last finite loss once a model has had
    ``max_bad_updates`` non-finite updates in a row (counted at the end of each iteration)."""
    seeds = len({r["seed"] for r in rows})
    for model in ("transition", "policy"):
        for r in (r for r in rows if r["iteration"] == iteration):
            count = r[f"{model}_notfinite_count"]
            if count < cfg.max_bad_updates:
                continue
            finite = [(q["iteration"], q[f"{model}_loss"]) for q in rows
                      if q["seed"] == r["seed"] and math.isfinite(q[f"{model}_loss"])]
            last = f"{finite[-1][1]:.6g} at iteration {finite[-1][0]}" if finite else "none"
            where = f" (seed {r['seed']})" if seeds > 1 else ""
            return (
                f"{model} model: {int(count)} consecutive non-finite updates (max_bad_updates "
                f"{cfg.max_bad_updates}) at iteration {iteration}{where}; last finite {model} loss {last}; "
                f"the bad updates were discarded and iteration {iteration} was not checkpointed"
            )
    return None


def _check_options(n_seeds, keep, checkpoint_every, stop_after) -> None:
    for name, value, lo in (("--seeds", n_seeds, 1), ("--keep", keep, 1), ("--checkpoint-every", checkpoint_every, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise ConfigError(f"{name} must be an integer of at least {lo}, got {value!r}")
    if stop_after is not None and (not isinstance(stop_after, int) or stop_after < 0):
        raise ConfigError(f"stop_after must be a non-negative integer, got {stop_after!r}")
    if faults.configured():
        print(f"warning: {faults.ENV}={os.environ[faults.ENV]} injects test faults", file=sys.stderr)


def _prepare_dir(run_dir: Path) -> None:
    """Create ``run_dir`` and prove it writable, with one-line errors."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {run_dir} exists and is not a directory")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=run_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"run directory {run_dir} is not writable: {exc.strerror or exc}") from None


def _restore(cfg: TrainConfig, n_seeds: int, run_dir: Path, template):
    """``(state, rows)`` of the newest valid checkpoint (``(template, [])`` when none yet), saying
    which on stderr; damaged newer checkpoints are reported and moved aside."""
    ckpt_dir = run_dir / "checkpoints"
    if not ckpt.list_checkpoints(ckpt_dir):
        print(f"no checkpoint in {ckpt_dir} yet; starting from iteration 0", file=sys.stderr)
        return template, []

    def compatible(manifest):
        info = manifest.get("info", {})
        diff = config_difference(info.get("config", {}), cfg)
        if diff:
            raise ConfigError(f"cannot resume: {diff} in checkpoint iteration {manifest['iteration']}")
        if info.get("seeds", max(n_seeds, 1)) != max(n_seeds, 1):
            raise ConfigError(f"cannot resume: --seeds {n_seeds} here but {info['seeds']} in the checkpoints")

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ckpt.CheckpointWarning)
        try:
            state, manifest, path = ckpt.restore_latest(ckpt_dir, template, check=compatible)
        except ckpt.CheckpointMismatch as exc:
            raise ConfigError(f"cannot resume: {exc}") from None
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    for newer in (p for p in ckpt.list_checkpoints(ckpt_dir) if p.name > path.name):
        aside = newer.with_name(f".damaged-{newer.name}")
        with writing(f"checkpoint directory {ckpt_dir}", run_dir):
            if aside.exists():
                shutil.rmtree(aside)
            os.rename(newer, aside)
        print(f"warning: moved damaged {newer.name} aside to {aside.name}", file=sys.stderr)
    print(f"resuming from {path} (iteration {manifest['iteration']})", file=sys.stderr)
    return state, manifest["metrics"]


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
    ``stop_after`` stops (with a checkpoint) after that many iterations in total.
    Raises ``ConfigError`` for bad input, ``RunWriteError`` when a file cannot be written and
    ``TrainingStopped`` on a signal or repeated non-finite updates."""
    run_dir = Path(run_dir)
    _check_options(n_seeds, keep, checkpoint_every, stop_after)
    if resume:
        load_config(run_dir)  # a clear error before creating anything
    _prepare_dir(run_dir)
    vmapped = n_seeds if n_seeds > 1 else 0
    ckpt_dir = run_dir / "checkpoints"
    with RunLock(run_dir), StopFlag() as stop:
        if resume:
            saved_cfg, saved_seeds = load_config(run_dir)
            check_resume_config(saved_cfg, cfg)
            if saved_seeds != max(n_seeds, 1):
                raise ConfigError(f"cannot resume: --seeds {n_seeds} here but {saved_seeds} in the saved run")
        elif (run_dir / "config.json").exists():
            raise ConfigError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
        state = initial_state(cfg, vmapped)
        rows: list[dict] = []
        if resume:
            state, rows = _restore(cfg, n_seeds, run_dir, state)
        start = int(np.max(np.asarray(state.iteration)))
        end = cfg.iterations if stop_after is None else min(cfg.iterations, stop_after)
        with writing("config.json and metrics.csv", run_dir):
            save_config(run_dir, cfg, n_seeds)
            write_metrics_csv(run_dir / "metrics.csv", rows)  # never ahead of the checkpoint
            if start < end:
                (run_dir / "final.json").unlink(missing_ok=True)
        info = {"config": cfg.to_dict(), "seeds": max(n_seeds, 1)}
        lqr = lqr_reference(cfg, state, vmapped)
        step = jit_iteration(cfg, vmapped)
        bar = Progress(end, start, enabled=progress)
        t_run = time.time()
        wall_before = sum(r["wall_s"] for r in rows if r["seed"] == cfg.seed)
        it = start
        try:
            for it in range(start, end):
                t0 = time.time()
                new_state, metrics = step(state)
                metrics = jax.device_get(metrics)
                wall = time.time() - t0
                for s in range(max(n_seeds, 1)):
                    rows.append({"iteration": it + 1, "seed": cfg.seed + s, **_row_metrics(metrics, s, vmapped),
                                 **lqr[s], "wall_s": wall})
                state = new_state
                signum = stop.signum  # read once: the same answer for the checkpoint and the stop
                message = bad_update_message(cfg, rows, it + 1)
                if message is None and ((it + 1) % checkpoint_every == 0 or it + 1 == end or signum):
                    with writing(f"the checkpoint of iteration {it + 1}", run_dir):
                        ckpt.save(ckpt_dir, it + 1, state, rows, keep=keep, info=info)
                with writing("metrics.csv", run_dir):
                    write_metrics_csv(run_dir / "metrics.csv", rows)
                bar.update(it + 1, rows[-1])
                if message:
                    raise TrainingStopped(f"{message}; the checkpoints in {ckpt_dir} are intact", EXIT_NONFINITE)
                if signum:
                    raise TrainingStopped(
                        f"stopped by {stop.name} after iteration {it + 1} (checkpoint written); "
                        f"resume with: {resume_hint(run_dir)}",
                        128 + signum,
                    )
        except KeyboardInterrupt:  # a second signal: the newest complete checkpoint stands
            newest = ckpt.list_checkpoints(ckpt_dir)
            where = f"newest checkpoint {newest[-1].name}" if newest else "no checkpoint yet"
            raise TrainingStopped(
                f"interrupted during iteration {it + 1} ({where}); resume with: {resume_hint(run_dir)}", 130
            ) from None
        bar.close()
        final = summarize(rows, max(n_seeds, 1), wall_before + time.time() - t_run) if rows else {}
        with writing("final.json", run_dir):
            atomic_write_text(run_dir / "final.json", json.dumps(final, indent=2))
        return final
