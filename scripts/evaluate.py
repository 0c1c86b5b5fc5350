#!/usr/bin/env python
"""Evaluate a saved training run's policy on the 8-target reaching task, beside the LQR.

Examples::

    python scripts/evaluate.py --run runs/quick                 # gamma = 0, the run's noise
    python scripts/evaluate.py --run runs/quick --gamma 60 --no-noise
    python scripts/evaluate.py --run runs/quick --sweep --out results/quick
    python scripts/evaluate.py --run runs/seeds4 --seed-index 2 --gammas=-90,0,90 --json

The deterministic policy (the mean action) of the run's newest valid checkpoint plays the 8
stationary and 8 moving episodes with the run's task parameters (dt, kappa, noise, T) at
rotation ``--gamma``; the LQR plays exactly the same episodes (same noise). Without ``--seed``
the episodes use the run's own evaluation key, so at gamma 0 the numbers equal the last row of
the run's metrics.csv; ``--seed N`` uses ``PRNGKey(N)`` instead.

``--json`` prints exactly one JSON object on stdout, shaped like ``evaluate_lqr.py --json``
for the policy (``gamma``, ``noise``, ``seed``, ``stationary``, ``moving``[, ``sweep``]) plus
``run``, ``seed_index``, ``iteration`` and ``lqr`` (``K``, ``stationary``, ``moving``[,
``sweep``]). ``--out DIR`` writes ``eval.csv`` / ``lqr_eval.csv`` (J per target),
``trajectories.png`` and, with a sweep, ``sweep.csv`` / ``lqr_sweep.csv`` and ``sweep.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import ArgumentParser, print_json, run_main
from jaxtp.validation import ConfigError, check_existing_dir, check_int_range


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="evaluate.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run", required=True, metavar="DIR", help="a training run directory (scripts/train.py --out)")
    p.add_argument(
        "--seed-index",
        type=int,
        default=0,
        metavar="I",
        help="which seed of a multi-seed run (0 .. seeds-1; default 0)",
    )
    eval_cli.add_eval_arguments(
        p, seed_help="PRNG seed of the evaluation noise (default: the run's own evaluation key)", seed_default=None
    )
    return p


def _header(run, seed_index: int, iteration: int, opts) -> list[str]:
    key = "the run's evaluation key" if opts.seed is None else f"seed {opts.seed}"
    return [
        f"run {run.path} (checkpoint {run.checkpoint.name}, iteration {iteration}, seed index {seed_index} "
        f"of {run.seeds}, seed {run.config.seed + seed_index})",
        f"policy ({run.config.policy_arch}, deterministic) and LQR: gamma = {opts.gamma:g} deg, "
        f"noise = {'on' if opts.noise else 'off'}, {key}",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(eval_cli.join_negative_values(sys.argv[1:] if argv is None else argv))
    opts = eval_cli.eval_options(args)  # the common flags, checked before any JAX work
    check_int_range("--seed-index", args.seed_index, 0)
    run_dir = check_existing_dir(args.run, "--run", must_hold="config.json", what="training run")
    from jaxtp import resources
    from jaxtp.run.files import load_config

    saved, seeds = load_config(run_dir)
    if args.seed_index >= seeds:
        raise ConfigError(f"--seed-index {args.seed_index} out of range for a run of {seeds} seed(s) in {run_dir}")
    resources.check_fits(resources.estimate(saved, seeds, training=False))
    opts.prepare_out()  # an unwritable --out fails now, not after the evaluation

    import jax

    from jaxtp.baselines.lqr import LQRController, lqr_gain
    from jaxtp.evaluate import evaluation_key, policy_controller
    from jaxtp.run.reader import load_run

    run = load_run(run_dir)
    state = run.seed_state(args.seed_index)
    cfg = run.config
    iteration = int(state.iteration)

    env_params = opts.perturb(cfg.env_params())
    if not opts.noise:
        env_params = env_params.noise_free()
    env_params.validate()
    key = evaluation_key(state) if opts.seed is None else jax.random.PRNGKey(opts.seed)
    gammas = opts.sweep_gammas()

    policy = eval_cli.evaluate_controller(
        key, policy_controller(cfg, deterministic=True), state.policy_params, env_params, gammas
    )
    K64 = lqr_gain(cfg.kappa)
    lqr = eval_cli.evaluate_controller(
        key, LQRController(cfg.u_max), LQRController.params(cfg.kappa), env_params, gammas
    )
    angles = eval_cli.eval_angles()
    evaluations = {"policy": policy, "LQR": lqr}

    written = []
    if opts.out_dir is not None:
        title = f"{run_dir.name}: policy and LQR, γ = {opts.gamma:g}°, noise {'on' if opts.noise else 'off'}"
        written = eval_cli.write_outputs(opts.out_dir, evaluations, angles, title)

    if opts.json:
        payload = {
            "run": str(run_dir),
            "seed_index": args.seed_index,
            "iteration": iteration,
            "gamma": opts.gamma,
            "noise": opts.noise,
            "seed": opts.seed,
            **({"action_map": [list(r) for r in opts.action_map]} if opts.action_map is not None else {}),
            **policy.to_json(),
            "lqr": {"K": eval_cli.to_floats(K64), **lqr.to_json()},
        }
        print_json(payload)
    else:
        print("\n".join(_header(run, args.seed_index, iteration, opts) + eval_cli.results_table(evaluations, angles)))
    eval_cli.print_written(written, to_stderr=opts.json)
    return 0


if __name__ == "__main__":
    run_main(main)
