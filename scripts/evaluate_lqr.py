#!/usr/bin/env python
"""Evaluate the paper's LQR baseline on the 8-target reaching task (stationary and moving).

Examples::

    python scripts/evaluate_lqr.py                       # gamma = 0, paper noise, seed 0
    python scripts/evaluate_lqr.py --gamma 60 --no-noise
    python scripts/evaluate_lqr.py --sweep --out results/lqr   # gamma -180..180 step 15
    python scripts/evaluate_lqr.py --gammas=-90,0,90 --json

``--json`` prints exactly one JSON object on stdout. ``--out DIR`` writes ``eval.csv`` (J per
target), ``trajectories.png`` and, with a sweep, ``sweep.csv`` and ``sweep.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import ArgumentParser, print_json, run_main


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="evaluate_lqr.py", description=(__doc__ or "").split("\n\n")[0])
    eval_cli.add_eval_arguments(p)
    return p


def _table(K, gamma, noise, seed, evaluation: eval_cli.Evaluation, angles) -> str:
    lines = [
        f"LQR baseline: gamma = {gamma:g} deg, noise = {'on' if noise else 'off'}, seed = {seed}",
        "K = " + np.array2string(np.asarray(K), precision=8, separator=", ").replace("\n", "\n    "),
        "",
    ]
    return "\n".join(lines + eval_cli.results_table({"LQR": evaluation}, angles))


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(eval_cli.join_negative_values(sys.argv[1:] if argv is None else argv))
    opts = eval_cli.eval_options(args)  # everything validated before any JAX work
    opts.prepare_out()  # an unwritable --out fails now, not after the evaluation

    import jax

    from jaxtp.baselines.lqr import LQRController, lqr_gain
    from jaxtp.envs import plane

    env_params = opts.perturb(plane.EnvParams())
    if not opts.noise:
        env_params = env_params.noise_free()
    env_params.validate()
    gammas = opts.sweep_gammas()

    K64 = lqr_gain(env_params.kappa)
    controller = LQRController(u_max=env_params.u_max)
    K = LQRController.params(env_params.kappa)
    assert opts.seed is not None  # --seed defaults to 0 here
    evaluation = eval_cli.evaluate_controller(jax.random.PRNGKey(opts.seed), controller, K, env_params, gammas)
    angles = eval_cli.eval_angles()

    written = []
    if opts.out_dir is not None:
        title = f"LQR, γ = {opts.gamma:g}°, noise {'on' if opts.noise else 'off'}"
        written = eval_cli.write_outputs(opts.out_dir, {"LQR": evaluation}, angles, title)

    if opts.json:
        payload = {
            "K": eval_cli.to_floats(K64),
            "gamma": opts.gamma,
            "noise": opts.noise,
            "seed": opts.seed,
            **({"action_map": [list(r) for r in opts.action_map]} if opts.action_map is not None else {}),
            **evaluation.to_json(),
        }
        print_json(payload)
    else:
        print(_table(K64, opts.gamma, opts.noise, opts.seed, evaluation, angles))
    eval_cli.print_written(written, to_stderr=opts.json)
    return 0


if __name__ == "__main__":
    run_main(main)
