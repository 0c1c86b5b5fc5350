#!/usr/bin/env python
"""Train the transition model and the policy (the paper's Algorithm 1) and save the run.

    python scripts/train.py --preset quick --out runs/quick
    python scripts/train.py --out runs/quick --resume          # continue where it stopped
    python scripts/train.py --preset tiny --seeds 4 --json      # 4 seeds in one vmapped program

Every config field is a flag (``--policy-lr 1e-3``, ``--targets moving``, ...); see ``--help``.
Writes DIR/config.json, DIR/metrics.csv, DIR/checkpoints/, DIR/final.json.

Exit status: 0 done; 2 bad input, a run directory in use, or a file that cannot be written (one
line; ``--debug`` for the traceback); 3 stopped after ``--max-bad-updates`` non-finite updates in
a row; 130 / 143 stopped by SIGINT / SIGTERM after checkpointing the current iteration (the
message says how to resume).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.config import PRESETS, TARGET_MODES, TrainConfig, field_parsers, parse_overrides, preset


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="train.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--preset", default="paper", help=f"one of {', '.join(PRESETS)} (default paper)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<preset>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    p.add_argument("--seeds", type=int, default=1, help="independent seeds trained in one vmapped program")
    p.add_argument("--window50", action="store_true", help="50-step windows: transition_window=50, policy_rollouts=1")
    p.add_argument("--keep", type=int, default=3, help="checkpoints to keep")
    p.add_argument("--checkpoint-every", type=int, default=1, help="iterations between checkpoints")
    progress = p.add_mutually_exclusive_group()
    progress.add_argument("--no-progress", action="store_true", help="no progress line")
    progress.add_argument(
        "--json-progress",
        action="store_true",
        help="each iteration's metrics as one JSON object per line on stderr, not the progress line",
    )
    p.add_argument("--json", action="store_true", help="print final.json on stdout")
    add_debug_flag(p)
    fields = p.add_argument_group("config fields (default: the preset's value)")
    for name, parse in field_parsers().items():
        choices = TARGET_MODES if name == "targets" else None
        fields.add_argument("--" + name.replace("_", "-"), dest=name, type=parse, default=None, choices=choices)
    return p


def config_from_args(args) -> TrainConfig:
    overrides = parse_overrides(args)
    if args.window50:
        overrides.setdefault("transition_window", 50)
        overrides.setdefault("policy_rollouts", 1)
    return preset(args.preset, **overrides)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from jaxtp.run.files import load_config
    from jaxtp.run.progress import JsonLines, Progress
    from jaxtp.run.runner import TrainingStopped, run_training

    out = args.out or Path("runs") / args.preset
    if args.resume:
        saved, seeds = load_config(out)
        cfg = dataclasses.replace(saved, **parse_overrides(args))
        n_seeds = seeds if args.seeds == 1 else args.seeds
    else:
        cfg, n_seeds = config_from_args(args), args.seeds
    progress = None if args.no_progress else JsonLines() if args.json_progress else Progress(cfg.iterations)
    try:
        final = run_training(
            cfg,
            out,
            n_seeds=n_seeds,
            resume=args.resume,
            keep=args.keep,
            checkpoint_every=args.checkpoint_every,
            progress_fn=progress,
        )
    except TrainingStopped as exc:
        print(f"stopped: {exc}", file=sys.stderr)
        return exc.exit_code
    if progress is not None:
        progress.close()
    if args.json:
        print(json.dumps(final))
    else:
        print(f"run written to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    run_main(main)
