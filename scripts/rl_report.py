#!/usr/bin/env python
"""The report section "Beyond the paper: model-free RL at the same experience" on its own.

    python scripts/rl_report.py --rl-dir docs/rl-baselines \\
        --agent-runs runs/quick8-stationary runs/quick8-moving --out docs/rl-baselines

Reads the SAC/PPO curves (``RL_DIR/*/curve.csv`` of ``scripts/baselines_rl.py --out``) and the
paper's agent's runs (``metrics.csv`` and ``config.json`` of ``scripts/train.py``, trained on
stationary and on moving targets), and writes ``OUT/rl_baselines.md``,
``OUT/figures/rl_baselines.png`` and ``OUT/data/rl_baselines.csv``. The LQR line is the mean of
the runs' ``lqr_J_*`` (the LQR on the same evaluation episodes); the open-loop
optimum line is the achieved J of ``jaxtp.baselines.optimum`` on the noise-free task (the notes
give its certified lower bound and the gap).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.validation import ConfigError


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="rl_report.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--rl-dir", type=Path, required=True, help="directory of baselines_rl.py outputs (*/curve.csv)")
    p.add_argument(
        "--agent-runs",
        type=Path,
        nargs=2,
        required=True,
        metavar=("STATIONARY", "MOVING"),
        help="the paper's agent's run directories, trained on stationary and on moving targets",
    )
    p.add_argument("--out", type=Path, required=True, help="where rl_baselines.md, figures/ and data/ go")
    add_debug_flag(p)
    return p


def read_metrics(run: Path) -> list[dict]:
    if not (run / "metrics.csv").is_file():
        raise ConfigError(f"{run} has no metrics.csv (not a run of scripts/train.py)")
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import numpy as np

    from jaxtp.baselines import optimum as opt
    from jaxtp.report import rl_baselines
    from jaxtp.run.files import load_config

    curves = rl_baselines.load_rl_curves(args.rl_dir)
    if not curves:
        raise ConfigError(f"--rl-dir {args.rl_dir} holds no */curve.csv")
    agent = {r: read_metrics(p) for r, p in zip(rl_baselines.REGIMES, args.agent_runs)}
    cfg, _ = load_config(args.agent_runs[0])
    lqr = {r: float(np.mean([float(row[f"lqr_J_{r}"]) for row in agent[r]])) for r in rl_baselines.REGIMES}
    env = cfg.env_params().replace(rotation_deg=0.0).noise_free()
    bounds = opt.solve_eval_task(env)
    optimum = {r: float(np.mean(bounds[r].achieved)) for r in rl_baselines.REGIMES}
    lower = {r: float(np.mean(bounds[r].lower_bound)) for r in rl_baselines.REGIMES}
    bracket = "; ".join(
        f"{r}: achieved {optimum[r]:.5f}, certified lower bound {lower[r]:.5f} "
        f"({100 * (optimum[r] / lower[r] - 1):.3g} % above it)"
        for r in rl_baselines.REGIMES
    )
    notes = [
        f"The paper's agent: `{args.agent_runs[0]}` and `{args.agent_runs[1]}` ({cfg.iterations} iterations of "
        f"{cfg.episodes_per_iteration} episodes x {cfg.episode_steps} steps = "
        f"{cfg.iterations * cfg.episodes_per_iteration * cfg.episode_steps:,} steps per seed); its compute per "
        "step (model learning and imagined rollouts) differs from SAC's and PPO's.",
        "LQR: mean of the runs' `lqr_J_*` (the LQR on the same evaluation episodes and noise). Open-loop "
        f"optimum: the achieved J of `jaxtp.baselines.optimum` on the noise-free task ({bracket}).",
    ]
    section = rl_baselines.build_section(
        args.out, curves, agent, cfg.episodes_per_iteration * cfg.episode_steps, lqr, optimum, notes
    )
    (args.out / "rl_baselines.md").write_text("\n".join(section["markdown"]))
    for row in section["summary"]:
        print(
            f"{row['regime']:10s} {row['curve']:14s} {row['budget']:>12s} step {row['step']:>9,d}: "
            f"J {row['J_mean']:.3f} ± {row['J_std']:.3f} ({row['seeds']} seeds)"
        )
    print(f"LQR {lqr}; open-loop optimum (achieved, noise-free) {optimum}")
    return 0


if __name__ == "__main__":
    run_main(main)
