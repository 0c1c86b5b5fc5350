"""Running a training job on disk: config, metrics, checkpoints, resume, lock, final summary.

``<run>/config.json``, ``<run>/metrics.csv`` (one row per iteration and seed),
``<run>/checkpoints/`` (see ``jaxtp.run.checkpoint``), ``<run>/final.json``, ``<run>/.lock``.

Reliability: the checkpoint (state and metrics so far) is the source of truth; ``metrics.csv``
is rewritten from it on resume, so it never runs ahead of the restored iteration. Every random
draw comes from the seed and the iteration, so a run killed at any moment and resumed ends
exactly like an uninterrupted one. SIGINT/SIGTERM finish the iteration, checkpoint and raise
``TrainingStopped`` (exit code ``128 + signal``); ``cfg.max_bad_updates`` consecutive non-finite
updates of a model raise it too (exit code 3) without checkpointing the bad iteration.

Reporting: ``progress_fn(iteration, metrics)`` (as Brax's) is called after each iteration is
saved, once per seed in seed order, with that seed's ``metrics.csv`` row; what the run says
besides (which checkpoint it resumes, damaged checkpoints moved aside, injected faults) goes to
the ``logging`` logger ``jaxtp.run.runner``. Only this module reads ``JAXTP_FAULT``
(``jaxtp.run.faults``): once per run, into the iteration's ``loss_hook`` and the checkpoints'
``before_publish`` hook.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from jaxtp import resources
from jaxtp.baselines.lqr import LQRController
from jaxtp.config import TrainConfig
from jaxtp.evaluate import evaluate_both, evaluation_key
from jaxtp.run import checkpoint as ckpt
from jaxtp.run import faults
from jaxtp.run.files import (
    atomic_write_text,
    check_resume_config,
    config_difference,
    load_run_info,
    resume_command,
    save_config,
    write_metrics_csv,
    writing,
)
from jaxtp.run.lock import RunLock
from jaxtp.run.safe_paths import remove_tree
from jaxtp.run.signals import StopFlag
from jaxtp.train import initial_state, jit_iteration
from jaxtp.validation import ConfigError, check_int_range, check_out_dir

log = logging.getLogger(__name__)

FINAL_KEYS = ("J_stationary", "J_moving", "lqr_J_stationary", "lqr_J_moving")
EXIT_NONFINITE = 3  # TrainingStopped.exit_code after repeated non-finite updates
ProgressFn = Callable[[int, dict], None]  # (iterations done, one seed's metrics row of that iteration)


class TrainingStopped(RuntimeError):
    """Training stopped on purpose (signal or repeated non-finite updates); the checkpoints
    written so far are valid. ``exit_code``: 3 for non-finite updates, 128 + signal number for
    a signal."""

    def __init__(self, message: str, exit_code: int = EXIT_NONFINITE):
        super().__init__(message)
        self.exit_code = exit_code


def resume_hint(run_dir: Path) -> str:
    return resume_command(run_dir)


def lqr_reference(cfg: TrainConfig, state, n_seeds: int) -> list[dict]:
    """The LQR's J on exactly the evaluation episodes (same noise) of each seed."""
    env = cfg.env_params().replace(rotation_deg=0.0)
    K = LQRController.params(cfg.kappa)
    seeds = [jax.tree.map(lambda a: a[i], state) for i in range(n_seeds)] if n_seeds else [state]
    out = []
    for s in seeds:
        res = evaluate_both(evaluation_key(s), LQRController(cfg.u_max), K, env)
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
    if n_seeds:
        return {k: float(v[seed_index]) for k, v in metrics.items()}
    return {k: float(v) for k, v in metrics.items()}


def bad_update_message(cfg: TrainConfig, rows: list[dict], iteration: int) -> str | None:
    """Message naming the model, iteration and last finite loss once a model has had
    ``max_bad_updates`` non-finite updates in a row (counted at the end of each iteration)."""
    seeds = len({r["seed"] for r in rows})
    for model in ("transition", "policy"):
        for r in (r for r in rows if r["iteration"] == iteration):
            count = r[f"{model}_notfinite_count"]
            if count < cfg.max_bad_updates:
                continue
            finite = [
                (q["iteration"], q[f"{model}_loss"])
                for q in rows
                if q["seed"] == r["seed"] and math.isfinite(q[f"{model}_loss"])
            ]
            last = f"{finite[-1][1]:.6g} at iteration {finite[-1][0]}" if finite else "none"
            where = f" (seed {r['seed']})" if seeds > 1 else ""
            return (
                f"{model} model: {int(count)} consecutive non-finite updates (max_bad_updates "
                f"{cfg.max_bad_updates}) at iteration {iteration}{where}; last finite {model} loss {last}; "
                f"the bad updates were discarded and iteration {iteration} was not checkpointed"
            )
    return None


def _check_options(n_seeds, keep, checkpoint_every, stop_after) -> None:
    for name, value in (("--seeds", n_seeds), ("--keep", keep), ("--checkpoint-every", checkpoint_every)):
        check_int_range(name, value, 1, what="an integer of at least 1")
    if stop_after is not None:
        check_int_range("stop_after", stop_after, 0)


def _fault_hooks():
    """``(loss_hook, before_publish)`` from ``JAXTP_FAULT`` (both None when unset), read once."""
    text, switched_on = faults.from_environment()
    if switched_on:
        log.warning("%s=%s injects test faults", faults.ENV, text)
    return faults.loss_hook(switched_on), faults.before_publish(switched_on)


def _restore(cfg: TrainConfig, n_seeds: int, run_dir: Path, template):
    """``(state, rows)`` of the newest valid checkpoint (``(template, [])`` when none yet), saying
    which in the log; damaged newer checkpoints are reported and moved aside."""
    ckpt_dir = run_dir / "checkpoints"
    if not ckpt.list_checkpoints(ckpt_dir):
        log.info("no checkpoint in %s yet; starting from iteration 0", ckpt_dir)
        return template, []

    def compatible(manifest):
        info = manifest.get("info", {})
        diff = config_difference(info.get("config", {}), cfg)
        if diff:
            raise ConfigError(f"cannot resume: {diff} in checkpoint iteration {manifest['iteration']}")
        if info.get("seeds", max(n_seeds, 1)) != max(n_seeds, 1):
            raise ConfigError(f"cannot resume: --seeds {n_seeds} here but {info['seeds']} in the checkpoints")
        _check_not_shortened(cfg, manifest["iteration"], run_dir)

    with ckpt.warnings_as_log(log):
        try:
            state, manifest, path = ckpt.restore_latest(ckpt_dir, template, check=compatible)
        except ckpt.CheckpointMismatch as exc:
            raise ConfigError(f"cannot resume: {exc}") from None
    for newer in (p for p in ckpt.list_checkpoints(ckpt_dir) if p.name > path.name):
        aside = newer.with_name(f".damaged-{newer.name}")
        with writing(f"checkpoint directory {ckpt_dir}", run_dir):
            remove_tree(aside)  # a link there is removed, never followed
            os.rename(newer, aside)
        log.warning("moved damaged %s aside to %s", newer.name, aside.name)
    log.info("resuming from %s (iteration %s)", path, manifest["iteration"])
    return state, manifest["metrics"]


def _check_not_shortened(cfg: TrainConfig, done: int, run_dir: Path) -> None:
    if done > cfg.iterations:
        raise ConfigError(
            f"cannot resume: --iterations {cfg.iterations} is below the {done} iterations already done in "
            f"{run_dir} (a resume may extend a run, not shorten it)"
        )


def _start(cfg: TrainConfig, run_dir: Path, n_seeds: int, resume: bool):
    """Under the lock: check a resume against the saved run, or refuse to overwrite one; the
    ``(state, rows)`` to continue from."""
    if resume:
        saved_cfg, saved_seeds, _ = load_run_info(run_dir, "--out")
        check_resume_config(saved_cfg, cfg)
        if saved_seeds != max(n_seeds, 1):
            raise ConfigError(f"cannot resume: --seeds {n_seeds} here but {saved_seeds} in the saved run")
    elif (run_dir / "config.json").exists():
        raise ConfigError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    state = initial_state(cfg, n_seeds if n_seeds > 1 else 0)
    if resume:
        return _restore(cfg, n_seeds, run_dir, state)
    return state, []


def run_training(
    cfg: TrainConfig,
    run_dir: Path,
    n_seeds: int = 1,
    resume: bool = False,
    keep: int = 3,
    checkpoint_every: int = 1,
    progress_fn: ProgressFn | None = None,
    stop_after: int | None = None,
    preset: str | None = None,
) -> dict:
    """Train (or resume) ``cfg`` in ``run_dir``; returns the ``final.json`` dict.

    ``n_seeds > 1`` trains seeds ``cfg.seed .. cfg.seed + n_seeds - 1`` in one vmapped program.
    ``progress_fn(iteration, row)`` is called after each iteration is written, once per seed in
    seed order, with that seed's ``metrics.csv`` row (e.g. ``jaxtp.run.loggers``; the scripts
    show the progress line for the last seed's). ``stop_after`` stops (with a checkpoint) after
    that many iterations in total; ``final.json`` is written only once ``cfg.iterations`` are
    done, so it always agrees with ``config.json``. A signal during the last iteration lets the
    run finish. ``preset`` (the preset's name) is recorded in ``config.json``. Nothing is written
    before the config, the options and the resource estimate (``jaxtp.resources``) are accepted.
    Raises ``ConfigError`` for bad input, ``RunWriteError`` when a file cannot be written and
    ``TrainingStopped`` on a signal or repeated non-finite updates."""
    run_dir = Path(run_dir)
    _check_options(n_seeds, keep, checkpoint_every, stop_after)
    resources.check_fits(resources.estimate(cfg, n_seeds))
    loss_hook, before_publish = _fault_hooks()
    if resume:
        preset = preset or load_run_info(run_dir, "--out")[2]  # a clear error before creating anything
    check_out_dir(run_dir, "--out", create=True)  # created and proven writable, one-line errors
    vmapped = n_seeds if n_seeds > 1 else 0
    ckpt_dir = run_dir / "checkpoints"
    with RunLock(run_dir), StopFlag() as stop:
        state, rows = _start(cfg, run_dir, n_seeds, resume)
        start = int(np.max(np.asarray(state.iteration)))
        _check_not_shortened(cfg, start, run_dir)
        end = cfg.iterations if stop_after is None else min(cfg.iterations, stop_after)
        with writing("config.json and metrics.csv", run_dir):
            save_config(run_dir, cfg, n_seeds, preset)
            write_metrics_csv(run_dir / "metrics.csv", rows)  # never ahead of the checkpoint
            if start < cfg.iterations:
                (run_dir / "final.json").unlink(missing_ok=True)
        info = {"config": cfg.to_dict(), "seeds": max(n_seeds, 1)}
        lqr = lqr_reference(cfg, state, vmapped)
        step = jit_iteration(cfg, vmapped, loss_hook)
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
                    row = {"iteration": it + 1, "seed": cfg.seed + s, **_row_metrics(metrics, s, vmapped)}
                    rows.append({**row, **lqr[s], "wall_s": wall})
                state = new_state
                signum = stop.signum  # read once: the same answer for the checkpoint and the stop
                message = bad_update_message(cfg, rows, it + 1)
                if message is None and ((it + 1) % checkpoint_every == 0 or it + 1 == end or signum):
                    with writing(f"the checkpoint of iteration {it + 1}", run_dir):
                        ckpt.save(ckpt_dir, it + 1, state, rows, keep=keep, info=info, before_publish=before_publish)
                with writing("metrics.csv", run_dir):
                    write_metrics_csv(run_dir / "metrics.csv", rows)
                if progress_fn is not None:
                    for row in rows[-max(n_seeds, 1) :]:  # every seed's row, in seed order
                        progress_fn(it + 1, dict(row))
                if message:
                    raise TrainingStopped(f"{message}; the checkpoints in {ckpt_dir} are intact", EXIT_NONFINITE)
                if signum and it + 1 < end:
                    raise TrainingStopped(
                        f"stopped by {stop.name} after iteration {it + 1} (checkpoint written); "
                        f"resume with: {resume_hint(run_dir)}",
                        128 + signum,
                    )
                if signum:
                    log.warning("%s arrived during the last iteration; the run is finished", stop.name)
            final = summarize(rows, max(n_seeds, 1), wall_before + time.time() - t_run) if rows else {}
            if end == cfg.iterations:
                with writing("final.json", run_dir):
                    atomic_write_text(run_dir / "final.json", json.dumps(final, indent=2))
        except KeyboardInterrupt:  # a second signal: the newest complete checkpoint stands
            newest = ckpt.list_checkpoints(ckpt_dir)
            where = f"newest checkpoint {newest[-1].name}" if newest else "no checkpoint yet"
            raise TrainingStopped(
                f"interrupted during iteration {it + 1} ({where}); resume with: {resume_hint(run_dir)}", 130
            ) from None
        return final
