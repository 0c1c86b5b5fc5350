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

import json
import sys
from typing import Sequence

import numpy as np

from jaxtp import report_io
from jaxtp.cli import ArgumentParser, add_debug_flag, run_main
from jaxtp.validation import ConfigError

_VALUE_FLAGS = ("--gamma", "--gammas")


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--gammas -90,0`` -> ``--gammas=-90,0`` so argparse does not read ``-90,0`` as a flag."""
    out, args, i = [], list(argv), 0
    while i < len(args):
        a = args[i]
        if a in _VALUE_FLAGS and i + 1 < len(args) and args[i + 1].startswith("-") and not args[i + 1].startswith("--"):
            out.append(f"{a}={args[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="evaluate_lqr.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--gamma", default="0", metavar="DEG", help="control rotation in degrees (default 0)")
    p.add_argument("--no-noise", action="store_true", help="switch off process and observation noise")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    sweep = p.add_mutually_exclusive_group()
    sweep.add_argument("--sweep", action="store_true", help="also sweep gamma from -180 to 180 in 15 degree steps")
    sweep.add_argument("--gammas", metavar="LIST", help="also sweep exactly these comma-separated degrees")
    p.add_argument("--out", metavar="DIR", help="write CSV files and PNG plots to this folder")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of tables")
    add_debug_flag(p)
    return p


def _table(K, gamma, noise, seed, results, angles, gammas=None, sweep=None) -> str:
    lines = [
        f"LQR baseline: gamma = {gamma:g} deg, noise = {'on' if noise else 'off'}, seed = {seed}",
        "K = " + np.array2string(np.asarray(K), precision=8, separator=", ").replace("\n", "\n    "),
        "",
        f"{'target':>6}  {'angle':>6}  {'J stationary':>12}  {'J moving':>10}",
    ]
    stat = np.asarray(results["stationary"].J_per_target)
    mov = np.asarray(results["moving"].J_per_target)
    for i, (a, s, m) in enumerate(zip(np.asarray(angles), stat, mov)):
        lines.append(f"{i:>6}  {a:>6.0f}  {s:>12.6f}  {m:>10.6f}")
    lines.append(
        f"{'mean':>6}  {'':>6}  {float(results['stationary'].J):>12.6f}  {float(results['moving'].J):>10.6f}"
    )
    if sweep is not None:
        s_mean, m_mean = report_io.sweep_means(sweep)
        lines += ["", f"{'gamma':>7}  {'J stationary':>12}  {'J moving':>10}"]
        for g, s, m in zip(np.asarray(gammas, np.float64), s_mean, m_mean):
            lines.append(f"{g:>7g}  {s:>12.6f}  {m:>10.6f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))

    # Validate everything before any JAX work.
    gamma = report_io.parse_gamma(args.gamma, "--gamma")
    gammas = None
    if args.gammas is not None:
        gammas = report_io.parse_gammas(args.gammas, "--gammas")
    if not 0 <= args.seed < 2**32:  # larger seeds wrap silently in JAX's 32-bit keys
        raise ConfigError(f"--seed must be an integer in [0, 2**32), got {args.seed}")
    out_dir = report_io.ensure_out_dir(args.out) if args.out is not None else None

    import jax

    from jaxtp import evaluate as ev
    from jaxtp.baselines.lqr import LQRController, lqr_gain
    from jaxtp.envs import plane
    from jaxtp.envs import targets as tg

    env_params = plane.EnvParams(rotation_deg=gamma)
    if args.no_noise:
        env_params = env_params.noise_free()
    env_params.validate()
    if args.sweep:
        gammas = np.asarray(ev.sweep_gammas(15.0), np.float32)

    K64 = lqr_gain(env_params.kappa)
    controller = LQRController(u_max=env_params.u_max)
    K = LQRController.params(env_params.kappa)
    key = jax.random.PRNGKey(args.seed)

    both = jax.device_get(ev.evaluate_both(key, controller, K, env_params))
    results = {"stationary": both["stationary"], "moving": both["moving"]}  # pytrees sort keys
    sweep = None
    if gammas is not None:
        sweep = jax.device_get(ev.gamma_sweep(key, controller, K, env_params, gammas))
    angles = np.asarray(tg.eval_angles_deg(ev.N_TARGETS))

    written = []
    if out_dir is not None:
        written.append(report_io.write_eval_csv(out_dir / "eval.csv", results, angles))
        written.append(
            report_io.plot_trajectories(
                out_dir / "trajectories.png",
                results,
                title=f"LQR, γ = {gamma:g}°, noise {'on' if not args.no_noise else 'off'}",
            )
        )
        if sweep is not None:
            written.append(report_io.write_sweep_csv(out_dir / "sweep.csv", gammas, sweep))
            written.append(report_io.plot_gamma_sweep(out_dir / "sweep.png", gammas, {"LQR": report_io.sweep_means(sweep)}))

    if args.json:
        payload = {
            "K": report_io.to_floats(K64),
            "gamma": gamma,
            "noise": not args.no_noise,
            "seed": args.seed,
            "stationary": report_io.eval_result_to_json(results["stationary"]),
            "moving": report_io.eval_result_to_json(results["moving"]),
        }
        if sweep is not None:
            payload["sweep"] = report_io.sweep_to_json(gammas, sweep)
        sys.stdout.write(json.dumps(payload) + "\n")
        for path in written:
            sys.stderr.write(f"wrote {path}\n")
    else:
        print(_table(K64, gamma, not args.no_noise, args.seed, results, angles, gammas, sweep))
        for path in written:
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_main(main)
