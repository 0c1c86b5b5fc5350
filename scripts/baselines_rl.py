#!/usr/bin/env python
"""Train rejax's SAC or PPO on the plane task and evaluate it on the paper's 8-target task.

    python scripts/baselines_rl.py --algo ppo --steps 300000 --seeds 3 --out runs/rl-ppo --json

Trains ``--seeds`` seeds on stationary and on moving training targets (one vmapped program).
``--config task`` (default) is rejax's published Brax-reacher config with our task overrides
(``jaxtp.baselines.rl_train.TASK_OVERRIDES``: for SAC, discount 0.99, rewards x 100, update-to-data
ratio 1/4); ``--config published`` is the published config unchanged. ``--set KEY=VALUE``
(repeatable) overrides one setting, a field of rejax's algorithm or ``reward_scale``; VALUE is read
as JSON (``--set gamma=0.98 --set normalize_observations=false``). Needs the
``rl`` extra (``pip install -e .[rl]``). ``--json`` prints exactly
``{"algo", "steps", "seeds", "J_stationary": [per seed], "J_moving": [per seed], "wall_s"}``:
J of the deterministic policy trained on stationary (moving) targets, on the 8 stationary
(moving) evaluation episodes of the paper's agent with the same seed. ``--out DIR`` writes
``DIR/curve.csv`` (``algo, train_targets, seed, step, J_stationary, J_moving``: J at each
evaluation along training, against environment steps played), ``DIR/result.json`` and
``DIR/config.json`` (the full config used). Bad input (unknown algorithm, config or setting, steps
or seeds < 1, a malformed ``--set``, a missing extra) exits 2 with one line.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.validation import ConfigError

ALGOS = ("sac", "ppo")
CONFIGS = ("task", "published")  # jaxtp.baselines.rl_train.CONFIG_NAMES (checked before the extra is imported)


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="baselines_rl.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--algo", required=True, help=f"one of {', '.join(ALGOS)}")
    p.add_argument("--steps", type=int, required=True, help="environment steps per seed and training variant")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. K-1, vmapped (default 3)")
    p.add_argument("--out", type=Path, default=None, help="directory for curve.csv and result.json")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--config", default="task", help="task (default: published + our overrides) or published")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one setting (a rejax field or reward_scale); VALUE is JSON; repeatable",
    )
    add_debug_flag(p)
    return p


def check_args(args) -> None:
    if args.algo not in ALGOS:
        raise ConfigError(f"--algo must be one of {', '.join(ALGOS)}, got {args.algo!r}")
    if args.steps <= 0:
        raise ConfigError(f"--steps must be positive, got {args.steps}")
    if args.seeds <= 0:
        raise ConfigError(f"--seeds must be positive, got {args.seeds}")
    if args.config not in CONFIGS:
        raise ConfigError(f"--config must be one of {', '.join(CONFIGS)}, got {args.config!r}")
    parse_settings(args.set)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out} exists and is not a directory")


def parse_settings(items: list[str]) -> dict:
    """``["gamma=0.98", "normalize_observations=false"]`` -> ``{"gamma": 0.98, ...}`` (JSON values;
    a value that is not JSON is kept as a string)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise ConfigError(f"--set must be KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    return out


def import_rl():
    try:
        from jaxtp.baselines import rl_train
    except ImportError as exc:
        raise ConfigError(f"the RL baselines need the rl extra ({exc.name} is missing): pip install -e .[rl]") from None
    return rl_train


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    check_args(args)
    rl_train = import_rl()
    settings = parse_settings(args.set)
    try:
        rl_train.config_of(args.algo, args.config, **settings)
    except ValueError as exc:
        raise ConfigError(f"--set: {exc}") from None
    result = rl_train.train(args.algo, args.steps, args.seeds, config=args.config, **settings)
    summary = rl_train.summary(result)
    if args.out is not None:
        rl_train.save_result(args.out, result)
    if args.json:
        print(json.dumps(summary))
    else:
        for mode in ("stationary", "moving"):
            js = summary[f"J_{mode}"]
            print(f"{args.algo} J_{mode}: mean {sum(js) / len(js):.3f} over seeds {', '.join(f'{j:.3f}' for j in js)}")
        print(f"{result['steps']} steps per seed and variant, {summary['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    run_main(main)
