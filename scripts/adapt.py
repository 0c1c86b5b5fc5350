#!/usr/bin/env python
"""Online adaptation to a remapped control: a trained run's agent with adapters and baselines
through a visuomotor-adaptation protocol.

Examples::

    python scripts/adapt.py --run runs/quick --gamma 90
    python scripts/adapt.py --run runs/quick8 --gamma=-135 --seeds 5 --blocks 5 --washout 2 --json
    python scripts/adapt.py --run runs/quick --action-map 0.5,0.3,0,0.5 --adapter map --adapter residual

Schedule: one baseline block at gamma = 0, ``--blocks`` exposure blocks under the perturbation
``u' = clip(u) @ R(gamma) @ A`` (``A`` = ``--action-map``, identity by default), ``--washout``
blocks without it, ``--reexposure`` blocks with it again; a block is the 8 stationary targets
played in sequence, and each agent's adapter state carries over across episodes and blocks.
A separate case switches the perturbation on at step ``--switch-step`` of each of the 8
episodes (from the adapter state after the baseline block).

Agents: the ``--adapter``s (``map``: pi acting through the inverse of the map estimated from
upsilon's prediction errors, the default; ``residual``: an online residual head on upsilon and
gradient MPC through it; ``plan``: that MPC without the residual), and always the baselines
``none``, ``oracle``, ``lqr`` and
``adaptive_lqr`` on the same episodes. ``--seeds K``: the first K training seeds of a
multi-seed run, or K evaluation-noise seeds of a one-seed run (the JSON says which).

``--json`` prints one object: ``perturbation``, ``J0``, ``agents`` (per agent ``exposure``,
``washout``, ``reexposure``: one ``{"J", "J_per_target", "J_seeds"}`` per block; also
``baseline`` and ``switch``) and ``map_error`` (the ``map`` adapter's, else
``adaptive_lqr``'s, relative Frobenius error after each of the first 200 exposure steps).
``--out DIR`` writes ``adapt.json``, ``blocks.csv`` and ``adaptation.png``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.adapt.experiment import ADAPTERS, check_adapters
from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.validation import ConfigError, check_existing_dir, check_int_range, check_out_dir, check_seed


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="adapt.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run", required=True, metavar="DIR", help="a training run directory (scripts/train.py --out)")
    p.add_argument("--gamma", default="90", metavar="DEG", help="rotation of the exposure blocks (default 90)")
    eval_cli.add_action_map_argument(p)
    p.add_argument("--blocks", type=int, default=5, metavar="N", help="exposure blocks (default 5)")
    p.add_argument("--washout", type=int, default=2, metavar="N", help="washout blocks (default 2)")
    p.add_argument("--reexposure", type=int, default=2, metavar="N", help="re-exposure blocks (default 2)")
    p.add_argument(
        "--switch-step",
        type=int,
        default=20,
        metavar="T",
        help="the mid-episode case switches the perturbation on after T steps (default 20)",
    )
    p.add_argument("--seeds", type=int, default=5, metavar="K", help="seeds (default 5)")
    p.add_argument("--noise-seed", type=int, default=0, metavar="N", help="PRNG seed of the episodes' noise")
    p.add_argument(
        "--adapter",
        action="append",
        default=None,
        metavar="NAME",
        help=f"an adapter to run, repeatable: {', '.join(ADAPTERS)} (default map)",
    )
    p.add_argument("--out", metavar="DIR", help="write adapt.json, blocks.csv and adaptation.png here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_debug_flag(p)
    return p


def _table(payload: dict, schedule) -> list[str]:
    names = list(payload["agents"])
    lines = [
        f"perturbation {payload['perturbation']}, J0 = {payload['J0']:.4f} (pi at gamma 0), "
        f"{payload['seeds']['count']} {payload['seeds']['kind']} seeds",
        "",
    ]
    lines.append(f"{'block':>14}  " + "  ".join(f"{n:>12}" for n in names))
    for ph in ("baseline", "exposure", "washout", "reexposure"):
        for b in range(len(payload["agents"][names[0]][ph])):
            vals = [payload["agents"][n][ph][b]["J"] for n in names]
            lines.append(f"{ph + ' ' + str(b + 1):>14}  " + "  ".join(f"{v:>12.4f}" for v in vals))
    vals = [payload["agents"][n]["switch"]["J"] for n in names]
    lines.append(f"{'switch@' + str(schedule.switch_step):>14}  " + "  ".join(f"{v:>12.4f}" for v in vals))
    me = payload["map_error"]
    if me:
        lines += [
            "",
            f"map error ({payload['map_error_agent']}) after steps 1, 10, 50, 200: "
            + ", ".join(f"{me[i]:.3f}" for i in (0, 9, 49, len(me) - 1)),
        ]
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(eval_cli.join_negative_values(sys.argv[1:] if argv is None else argv))
    gamma = eval_cli.parse_gamma(args.gamma, "--gamma")
    action_map = eval_cli.parse_action_map(args.action_map) or ((1.0, 0.0), (0.0, 1.0))
    adapters = check_adapters(args.adapter or ["map"])
    check_int_range("--seeds", args.seeds, 1, 1024)
    for flag, value in (("--blocks", args.blocks), ("--washout", args.washout), ("--reexposure", args.reexposure)):
        check_int_range(flag, value, 1 if flag == "--blocks" else 0, 1000)
    check_seed("--noise-seed", args.noise_seed)
    out_dir = check_out_dir(args.out, "--out") if args.out is not None else None
    run_dir = check_existing_dir(args.run, "--run", must_hold="config.json", what="training run")

    from jaxtp.adapt import experiment as ex
    from jaxtp.adapt.protocol import Schedule
    from jaxtp.run.reader import load_run

    run = load_run(run_dir)
    schedule = Schedule(1, args.blocks, args.washout, args.reexposure, args.switch_step).validate(
        run.config.episode_steps
    )
    plan = ex.seed_plan(run, args.seeds)
    pert = ex.Perturbation(gamma, action_map)
    names = list(adapters) + list(ex.BASELINES)
    log = (lambda m: sys.stderr.write(m + "\n")) if not args.json else None
    results = ex.run_agents(run, names, [pert], schedule, plan, args.noise_seed, log)
    payload = ex.to_json(results, 0, pert, schedule, plan, run_dir)
    payload["seeds"]["noise_seed"] = args.noise_seed
    payload = report_io_finite(payload)

    written = []
    if out_dir is not None:
        from jaxtp.report import adaptation

        (out_dir / "adapt.json").write_text(json.dumps(payload, indent=1))
        written = [
            out_dir / "adapt.json",
            adaptation.write_blocks_csv(out_dir / "blocks.csv", {pert.label(): payload}),
            adaptation.plot_curves(out_dir / "adaptation.png", {pert.label(): payload}),
        ]
    if args.json:
        sys.stdout.write(json.dumps(payload) + "\n")
    else:
        print("\n".join(_table(payload, schedule)))
    eval_cli.print_written(written, to_stderr=args.json)
    return 0


def report_io_finite(payload: dict) -> dict:
    """Refuse to print a non-finite number (the JSON must hold finite numbers only)."""
    import math

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                walk(v, f"{path}.{k}")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                walk(v, f"{path}[{i}]")
        elif isinstance(x, float) and not math.isfinite(x):
            raise ConfigError(f"non-finite result at {path}: {x}")

    walk(payload, "result")
    return payload


if __name__ == "__main__":
    run_main(main)
