#!/usr/bin/env python
"""Reproduce the paper's Results section: train on stationary and on moving targets, then write
a report with every figure, the claims table and the numbers behind them.

    python scripts/reproduce.py                          # preset paper, report in results/paper/
    python scripts/reproduce.py --preset quick           # a few minutes per model on 2 CPU cores
    python scripts/reproduce.py --from results/quick     # the report again from existing runs, no training

Runs go to OUT/runs/stationary and OUT/runs/moving (an interrupted reproduction resumes them),
each with --seeds K seeds trained in one vmapped program; the report is OUT/report.md with
OUT/results.json, OUT/figures/ and OUT/data/ (CSV), every learned model's number given as the mean
and min-max over the seeds.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp import resources
from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.cli.eval import MAX_GAMMAS
from jaxtp.config import PRESETS, TrainConfig, parse_overrides, preset
from jaxtp.validation import (
    ConfigError,
    check_existing_dir,
    check_float32,
    check_int_range,
    check_out_dir,
    check_seed,
)

# Cheaper report settings for the test preset (the optimum's LPs and the receding-horizon planner are the
# costly part): the optimum only at gamma 0, a shorter planner.
REPORT_SETTINGS: dict[str, dict[str, Any]] = {"tiny": dict(bound_gamma_step=0.0, bound_at_perturb=False, rh_iters=20)}
ADAPTATION_PRESETS = ("tiny",)  # presets whose report runs the small adaptation protocol (CI's budget)
# Model-free RL section: the tiny preset trains SAC and PPO at a tiny budget (machinery only);
# the others read the committed 300 k / 3 M step curves unless --rl-steps trains afresh.
RL_TINY = dict(steps=2048, seeds=1)
RL_COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "rl-baselines"
SEEDS = 3  # training seeds per regime (the claims need at least 3)
SEEDS_BY_PRESET = {"tiny": 2}  # the test preset: fewer, for CI's budget
MAX_SEEDS = 64


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="reproduce.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default paper)")
    p.add_argument("--out", default=None, help="report directory (default results/<preset>, or --from DIR)")
    p.add_argument(
        "--from",
        dest="from_dir",
        default=None,
        metavar="DIR",
        help="reuse the runs in DIR (DIR/runs/stationary and DIR/runs/moving); no training",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        metavar="K",
        help=f"training seeds per regime, vmapped in one program (default {SEEDS}; the tiny preset "
        f"{SEEDS_BY_PRESET['tiny']}); resuming needs the same K; --from reads the runs' own",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress lines while training")
    p.add_argument(
        "--rl-steps",
        type=int,
        default=None,
        metavar="N",
        help="train rejax SAC and PPO for N steps into OUT/rl/ for the model-free RL section "
        "(needs .[rl]; default: 2048 with the tiny preset; otherwise the curves are read)",
    )
    p.add_argument("--rl-seeds", type=int, default=None, metavar="K", help="seeds of --rl-steps (default 3; tiny 1)")
    p.add_argument(
        "--rl-dir",
        type=str,
        default=None,
        metavar="DIR",
        help="read SAC/PPO curves from DIR/*/curve.csv (baselines_rl.py --out); default: FROM/rl with "
        "--from, else the committed docs/rl-baselines; 'none' leaves the section out",
    )
    # Hidden knobs for tests and experiments.
    p.add_argument("--override", action="append", default=[], metavar="FIELD=VALUE", help=argparse.SUPPRESS)
    p.add_argument("--rh-iters", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--gamma-step", type=float, default=None, help=argparse.SUPPRESS)
    add_debug_flag(p)
    return p


def _iterations_done(run_dir: Path) -> int:
    from jaxtp.run import checkpoint as ckpt

    for path in reversed(ckpt.list_checkpoints(run_dir / "checkpoints")):
        try:
            return int(ckpt.verify(path)["iteration"])
        except ckpt.CheckpointError:
            continue
    return 0


def _snapshot(run_dir: Path, iteration: int) -> Path:
    """Copy the checkpoint of ``iteration`` into ``<run>/snapshots/`` (atomically, by rename)."""
    from jaxtp.run import checkpoint as ckpt
    from jaxtp.run.safe_paths import check_not_link

    src = run_dir / "checkpoints" / f"{ckpt.PREFIX}{iteration:06d}"
    ckpt.verify(src)
    snaps = check_not_link(run_dir / "snapshots", "snapshot folder")
    snaps.mkdir(exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=snaps))
    shutil.copytree(src, tmp / "c")
    final = snaps / src.name
    os.rename(tmp / "c", final)
    tmp.rmdir()
    return final


def train_regime(
    cfg: TrainConfig, run_dir: Path, progress: bool, preset_name: str | None = None, n_seeds: int = 1
) -> None:
    """Train (or resume) one run of ``n_seeds`` seeds, keeping a snapshot of the early iteration on
    the way; ``progress``: a progress line on stderr (the last seed's)."""
    from jaxtp.report.runs_view import early_iteration
    from jaxtp.run import checkpoint as ckpt
    from jaxtp.run.progress import Progress
    from jaxtp.run.runner import run_training

    def train(resume: bool, stop_after: int | None = None) -> None:
        total = cfg.iterations if stop_after is None else min(cfg.iterations, stop_after)
        bar = Progress(total, seed=cfg.seed + n_seeds - 1) if progress else None  # the last seed's line
        run_training(
            cfg, run_dir, n_seeds=n_seeds, resume=resume, stop_after=stop_after, progress_fn=bar, preset=preset_name
        )
        if bar is not None:
            bar.close()

    early = early_iteration(cfg.iterations)
    exists = (run_dir / "config.json").is_file()
    if not ckpt.list_checkpoints(run_dir / "snapshots"):
        done = _iterations_done(run_dir) if exists else 0
        if done < early:
            print(f"training {run_dir} to the early iteration {early}", file=sys.stderr)
            train(exists, stop_after=early)
            exists, done = True, early
        if done == early:
            _snapshot(run_dir, early)
        else:
            print(
                f"warning: {run_dir} is past iteration {early} without a snapshot; the report uses its "
                "earliest kept checkpoint as 'early'",
                file=sys.stderr,
            )
    print(f"training {run_dir} to iteration {cfg.iterations}", file=sys.stderr)
    train(exists)


def _trained_with(dirs: dict[str, Path]) -> str | None:
    """``"from existing runs, trained with the quick preset"`` when every run's config.json names
    the same preset, else None (the report then says only "from existing runs")."""
    from jaxtp.run.files import load_run_info

    try:
        names = {load_run_info(d)[2] for d in dirs.values()}
    except ConfigError:
        return None
    name = names.pop() if len(names) == 1 else None
    return None if name is None else f"from existing runs, trained with the {name} preset"


def check_report_knobs(args) -> dict:
    """The hidden report knobs, checked before any JAX import (``Settings.validate`` again later)."""
    settings_kw: dict[str, Any] = dict(REPORT_SETTINGS.get(args.preset or "paper", {}))
    if args.rh_iters is not None:
        settings_kw["rh_iters"] = check_int_range("--rh-iters", args.rh_iters, 1)
    if args.gamma_step is not None:
        step = check_float32("--gamma-step", args.gamma_step, "dividing 60 degrees", lambda x: 0 < x <= 60)
        if 60.0 % step != 0 or 360.0 / step + 1 > MAX_GAMMAS:
            raise ConfigError(
                f"--gamma-step must divide 60 degrees (the claims read J at ±60° and ±120°) with at most "
                f"{MAX_GAMMAS} angles over -180..180, got {step!r}"
            )
        settings_kw["gamma_step"] = step
    return settings_kw


def check_seeds(args, name: str, cfg: TrainConfig | None) -> int:
    """``--seeds`` (default by preset) checked, and the seeds it reaches from ``cfg.seed``."""
    if args.seeds is None:
        return SEEDS_BY_PRESET.get(name, SEEDS)
    n = check_int_range("--seeds", args.seeds, 1, MAX_SEEDS)
    if args.from_dir is not None:
        raise ConfigError("--seeds sets how many seeds to train and cannot be combined with --from")
    if cfg is not None:
        check_seed("--override seed", cfg.seed, n)
    return n


def check_rl_args(args) -> None:
    """Bad RL flags fail before any training."""
    for flag, value, hi in (("--rl-steps", args.rl_steps, 10**9), ("--rl-seeds", args.rl_seeds, 64)):
        if value is not None:
            check_int_range(flag, value, 1, hi)
    if args.rl_dir is not None and str(args.rl_dir) != "none":
        check_existing_dir(args.rl_dir, "--rl-dir")
    if args.rl_dir is not None and args.rl_steps is not None:
        raise ConfigError("--rl-dir reads curves and --rl-steps trains them; give one of the two")


def rl_curves(args, name: str, out: Path, from_dir: Path | None, wall: dict) -> tuple[Path | None, list[str]]:
    """Where the model-free RL section reads its curves (training them first when asked, or
    by default with the tiny preset); ``(None, [])`` leaves the section out."""
    if args.rl_dir is not None:
        if str(args.rl_dir) == "none":
            return None, []
        return Path(args.rl_dir), [f"SAC/PPO curves read from `{args.rl_dir}` (written by scripts/baselines_rl.py)."]
    steps = args.rl_steps
    if steps is None and from_dir is None and name == "tiny":
        steps = RL_TINY["steps"]
    if steps is None:
        rl_dir = from_dir / "rl" if from_dir is not None and (from_dir / "rl").is_dir() else RL_COMMITTED
        return rl_dir, [f"SAC/PPO curves read from `{rl_dir}` (written by scripts/baselines_rl.py)."]
    seeds = args.rl_seeds or (RL_TINY["seeds"] if args.rl_steps is None else 3)
    try:
        from jaxtp.baselines import rl_train
    except ImportError as exc:
        raise ConfigError(f"the RL section needs the rl extra ({exc.name} is missing): pip install -e .[rl]") from None
    rl_dir = Path(out) / "rl"
    for algo in rl_train.ALGOS:
        print(f"training {algo} for {steps} steps x {seeds} seeds", file=sys.stderr)
        result = rl_train.train(algo, steps, seeds)
        rl_train.save_result(rl_dir / algo, result)
        wall[f"this invocation: {algo} ({result['steps']} steps, {seeds} seeds x 2 target kinds)"] = result["wall_s"]
    return rl_dir, [
        f"SAC/PPO trained by this invocation: {steps} steps, {seeds} seeds (`{rl_dir}`); "
        "a budget this small shows the machinery, not what the algorithms reach."
    ]


def main(argv=None) -> int:
    t0 = time.time()
    args = build_parser().parse_args(argv)
    name = args.preset or "paper"
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    overrides = parse_overrides(args.override)
    settings_kw = check_report_knobs(args)
    check_rl_args(args)
    wall = {}
    if args.from_dir is not None:
        if overrides:
            raise ConfigError("--override changes training and cannot be combined with --from")
        check_seeds(args, name, None)
        from_dir = check_existing_dir(args.from_dir, "--from")
        out = check_out_dir(args.out if args.out is not None else from_dir, "--out")
        cfgs = None
    else:
        from_dir = None
        cfgs = {r: preset(name, **{**overrides, "targets": r}) for r in ("stationary", "moving")}
        n_seeds = check_seeds(args, name, cfgs["stationary"])
        for cfg in cfgs.values():
            resources.check_fits(resources.estimate(cfg, n_seeds))
        out = check_out_dir(args.out if args.out is not None else f"results/{name}", "--out")

    from jaxtp.report.build import build_report
    from jaxtp.report.data import Settings
    from jaxtp.report.runs_view import REGIMES, load_views, run_dirs

    settings = Settings(**settings_kw).validate()
    if from_dir is not None:
        dirs = run_dirs(from_dir)
        label = f"{args.preset} (report settings), runs from {from_dir}" if args.preset else _trained_with(dirs)
    else:
        assert cfgs is not None
        dirs = {r: out / "runs" / r for r in REGIMES}
        from jaxtp.run.runner import TrainingStopped

        for r in REGIMES:
            t = time.time()
            try:
                train_regime(cfgs[r], dirs[r], progress=not args.no_progress, preset_name=name, n_seeds=n_seeds)
            except TrainingStopped as exc:
                print(f"stopped: {exc}", file=sys.stderr)
                return getattr(exc, "exit_code", 3)
            wall[f"this invocation: training {r}"] = time.time() - t
        label = name
    views = load_views(dirs=dirs)
    from jaxtp.report.adaptation import TINY_SETTINGS, AdaptationSettings

    adaptation = TINY_SETTINGS if name in ADAPTATION_PRESETS else AdaptationSettings()
    rl_dir, rl_notes = rl_curves(args, name, out, from_dir, wall)
    results = build_report(
        out, views, settings, preset=label, wall=wall, adaptation=adaptation, rl_dir=rl_dir, rl_notes=rl_notes
    )
    for c in results["claims"]:
        print(f"{c['verdict']:<13}  {c['claim']}")
    print(f"report written to {Path(out) / 'report.md'} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    run_main(main)
