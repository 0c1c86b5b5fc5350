#!/usr/bin/env python
"""Train the transition model and the policy (the paper's Algorithm 1) and save the run.

    python scripts/train.py --preset quick --out runs/quick
    python scripts/train.py --out runs/quick --resume          # continue where it stopped
    python scripts/train.py --preset tiny --seeds 4 --json      # 4 seeds in one vmapped program

Every config field is a flag (``--policy-lr 1e-3``, ``--targets moving``, ...); see ``--help``.
Writes DIR/config.json, DIR/metrics.csv, DIR/checkpoints/, DIR/final.json.

``--dry-run`` prints the estimated peak memory and time per iteration (``jaxtp.resources``) and
exits; a config whose estimate exceeds the memory available is refused before anything is
written. ``--resume`` may change ``--iterations`` (to extend a run) and ``--max-bad-updates``;
any other flag that differs from the saved run is refused, naming the saved value.

Exit status: 0 done (also when SIGINT/SIGTERM arrives during the last iteration: it finishes
the run); 2 bad input, a run directory in use, or a file that cannot be written (one line;
``--debug`` for the traceback); 3 stopped after ``--max-bad-updates`` non-finite updates in a
row; 130 / 143 stopped by SIGINT / SIGTERM after checkpointing the current iteration (the
message says how to resume).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp import resources
from jaxtp.cli.common import ArgumentParser, add_debug_flag, print_json, run_main
from jaxtp.config import PRESETS, TARGET_MODES, TrainConfig, field_parsers, parse_overrides, preset
from jaxtp.run.files import RESUMABLE_FIELDS, load_run_info
from jaxtp.run.loggers import check_names, make_loggers
from jaxtp.validation import ConfigError, check_int_range, check_out_dir, check_resume_fields

WINDOW50 = {"transition_window": 50, "policy_rollouts": 1}


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="train.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default paper)")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory (default runs/<preset>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    p.add_argument("--seeds", type=int, default=None, help="independent seeds trained in one vmapped program (1)")
    p.add_argument("--window50", action="store_true", help="50-step windows: transition_window=50, policy_rollouts=1")
    p.add_argument("--keep", type=int, default=3, help="checkpoints to keep")
    p.add_argument("--checkpoint-every", type=int, default=1, help="iterations between checkpoints")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print the estimated peak memory and time per iteration (with --json: as JSON), then exit",
    )
    progress = p.add_mutually_exclusive_group()
    progress.add_argument("--no-progress", action="store_true", help="no progress line")
    progress.add_argument(
        "--json-progress",
        action="store_true",
        help="each iteration's metrics (the last seed's) as one JSON object per line on stderr, not the progress line",
    )
    p.add_argument("--json", action="store_true", help="print final.json on stdout")
    p.add_argument(
        "--logger",
        action="append",
        default=None,
        metavar="NAME",
        help="where per-iteration metrics go, repeatable: csv (DIR/metrics.csv, always written), "
        "tensorboard (DIR/tensorboard/), wandb (DIR/wandb/, offline); the last two need .[log]",
    )
    add_debug_flag(p)
    fields = p.add_argument_group("config fields (default: the preset's value)")
    for name, parse in field_parsers().items():
        choices = TARGET_MODES if name == "targets" else None
        fields.add_argument("--" + name.replace("_", "-"), dest=name, type=parse, default=None, choices=choices)
    return p


def config_from_args(args) -> TrainConfig:
    overrides = parse_overrides(args)
    if args.window50:
        for name, value in WINDOW50.items():
            overrides.setdefault(name, value)
    return preset(args.preset or "paper", **overrides)


def resumed_config(args, out: Path) -> tuple[TrainConfig, int]:
    """The saved run's config and seeds with what the flags may change on a resume (README,
    "Resume"): ``--iterations`` and ``--max-bad-updates``. Any flag that would change another
    saved value (``--preset``, ``--window50``, ``--seeds``, a config field) is refused, naming
    the flag, its value and the saved one; a flag that repeats the saved value is accepted."""
    saved, saved_seeds, saved_preset = load_run_info(out, "--out")
    if args.preset is not None and saved_preset is not None and args.preset != saved_preset:
        raise ConfigError(f"cannot resume: --preset {args.preset} here but the saved run is --preset {saved_preset}")
    explicit = parse_overrides(args)
    requested, source = saved.to_dict(), {}
    if args.preset is not None:
        for name, value in preset(args.preset).to_dict().items():
            if name not in RESUMABLE_FIELDS:
                requested[name], source[name] = value, f"--preset {args.preset}"
    if args.window50:
        for name, value in WINDOW50.items():
            requested[name], source[name] = value, "--window50"
    for name, value in explicit.items():
        requested[name] = value
        source.pop(name, None)
    check_resume_fields(saved.to_dict(), requested, RESUMABLE_FIELDS, source)
    if args.seeds is not None and args.seeds != saved_seeds:
        raise ConfigError(f"cannot resume: --seeds {args.seeds} here but {saved_seeds} in the saved run")
    return TrainConfig(**requested), saved_seeds


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # Every check before anything is written, compiled or allocated (and before importing JAX).
    for flag, value in (("--keep", args.keep), ("--checkpoint-every", args.checkpoint_every)):
        check_int_range(flag, value, 1, what="an integer of at least 1")
    if args.seeds is not None:
        check_int_range("--seeds", args.seeds, 1, what="an integer of at least 1")
    logger_names = check_names(args.logger)
    out = check_out_dir(args.out if args.out is not None else f"runs/{args.preset or 'paper'}", "--out")
    if args.resume:
        cfg, n_seeds = resumed_config(args, out)
    else:
        cfg, n_seeds = config_from_args(args), args.seeds or 1
    estimate = resources.estimate(cfg, n_seeds)
    if args.dry_run:
        return dry_run(estimate, args.json)
    resources.check_fits(estimate)

    from jaxtp.run.progress import JsonLines, Progress
    from jaxtp.run.runner import TrainingStopped, run_training

    last_seed = cfg.seed + max(n_seeds, 1) - 1  # one progress line per iteration: the last seed's
    progress = (
        None
        if args.no_progress
        else JsonLines(seed=last_seed)
        if args.json_progress
        else Progress(cfg.iterations, seed=last_seed)
    )
    loggers = make_loggers(logger_names, out, config={**cfg.to_dict(), "seeds": n_seeds})

    def progress_fn(iteration: int, row: dict) -> None:
        loggers(iteration, row)  # every seed's row
        if progress is not None:
            progress(iteration, row)

    try:
        final = run_training(
            cfg,
            out,
            n_seeds=n_seeds,
            resume=args.resume,
            keep=args.keep,
            checkpoint_every=args.checkpoint_every,
            progress_fn=progress_fn,
            preset=None if args.resume else args.preset or "paper",
        )
    except TrainingStopped as exc:
        print(f"stopped: {exc}", file=sys.stderr)
        return exc.exit_code
    finally:
        loggers.close()
    if progress is not None:
        progress.close()
    if args.json:
        print_json(final, "final.json")
    else:
        print(f"run written to {out}", file=sys.stderr)
    return 0


def dry_run(estimate: resources.Estimate, as_json: bool) -> int:
    """Print the estimate and whether it fits the memory available; nothing is written."""
    avail, where = resources.available_memory()
    fits = avail is None or estimate.peak_bytes <= avail
    if as_json:
        print_json({**estimate.to_json(), "available_bytes": avail, "fits": fits}, "the estimate")
        return 0
    print("\n".join(estimate.lines()))
    if avail is None:
        print("available memory unknown")
    else:
        verdict = "fits" if fits else "does NOT fit (training would be refused)"
        print(f"available memory {resources.fmt_bytes(avail)} ({where}): {verdict}")
    return 0


if __name__ == "__main__":
    run_main(main)
