#!/usr/bin/env python
"""Where the optimum of J lies on the 8-target task: a certified lower bound and the best achieved J.

Examples::

    python scripts/bound.py                 # gamma = 0, a table
    python scripts/bound.py --gamma 60 --json

For each of the 8 stationary and 8 moving evaluation episodes (noise-free, T = 200): the certified
lower bound on the open-loop optimum (a linear program solved by HiGHS, plus a bound for episodes
that touch the position wall; ``jaxtp.baselines.optimum``), and the J achieved by replaying the best
action sequence found (the LP's, or Adam's refinement of it) through the environment. The optimum
lies between the two. Also the perfect-model receding-horizon reference (the paper's imagined
objective, r = 20, solved on the true dynamics; ``jaxtp.baselines.receding_horizon``), noise-free
and with the paper's noise (key ``--seed``).

``--json`` prints exactly one JSON object::

    {"gamma": g, "steps": 200, "stationary": {"lower_bound": x, "achieved": y, "per_target": [[lb, ach], ...8], ...},
     "moving": {...}, "receding_horizon": {"stationary": J, "moving": J},
     "receding_horizon_noisy": {"stationary": J, "moving": J, "seed": s}, "seconds": {...}}
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main
from jaxtp.validation import check_int_range, check_seed


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="bound.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--gamma", default="0", metavar="DEG", help="control rotation in degrees (default 0)")
    p.add_argument(
        "--refine-steps",
        type=int,
        default=100,
        metavar="N",
        help="Adam steps refining the LP's plans (0 = none; default 100)",
    )
    p.add_argument(
        "--rh-iters",
        type=int,
        default=200,
        metavar="N",
        help="planner iterations per step of the receding-horizon reference (default 200)",
    )
    p.add_argument("--seed", type=int, default=0, help="key of the noisy receding-horizon episodes (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of a table")
    p.add_argument("--steps", type=int, default=None, help=argparse.SUPPRESS)  # shorter episodes, for tests
    add_debug_flag(p)
    return p


def _check_args(args) -> float:
    """Every flag through the validation layer (before any JAX import); returns gamma in degrees."""
    gamma = eval_cli.parse_gamma(args.gamma, "--gamma")
    check_int_range("--refine-steps", args.refine_steps, 0)
    check_int_range("--rh-iters", args.rh_iters, 1)
    check_seed("--seed", args.seed)
    if args.steps is not None:
        check_int_range("--steps", args.steps, 4, 10_000)
    return gamma


def _table(payload: dict) -> str:
    from jaxtp.baselines.optimum import ANGLES_DEG

    g = payload["gamma"]
    lines = [f"Open-loop optimum of J, gamma = {g:g} deg, noise-free, T = {payload['steps']}", ""]
    for cond in ("stationary", "moving"):
        c = payload[cond]
        lines.append(
            f"{cond}: the optimum lies between {c['lower_bound']:.5f} (certified) and "
            f"{c['achieved']:.5f} (achieved); gap {c['gap_pct']:.4f} %"
        )
        lines.append("  target   lower bound   achieved    gap %")
        for a, (lb, ach) in zip(ANGLES_DEG, c["per_target"]):
            lines.append(f"  {a:5.0f}°   {lb:11.6f}   {ach:9.6f}   {100 * (ach / lb - 1):7.4f}")
        ch = c["checks"]
        lines.append(
            f"  checks: LP solutions realizable {ch['realizable']}/8, wall bound above the LP bound "
            f"{ch['wall_above_lp']}/8; LP solve {c['solve_s']:.1f} s"
        )
        lines.append("")
    rh, rhn = payload["receding_horizon"], payload["receding_horizon_noisy"]
    lines.append(
        f"receding horizon (r = 20, perfect model): stationary {rh['stationary']:.5f}, moving "
        f"{rh['moving']:.5f} noise-free; {rhn['stationary']:.5f}, {rhn['moving']:.5f} with the "
        f"paper's noise (seed {rhn['seed']})"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(
        eval_cli.join_negative_values(sys.argv[1:] if argv is None else argv, ("--gamma",))
    )
    gamma = _check_args(args)

    import jax

    from jaxtp.baselines import optimum, receding_horizon
    from jaxtp.envs import plane

    env = plane.EnvParams(rotation_deg=gamma)
    if args.steps is not None:
        env = env.replace(episode_steps=args.steps)
    env.validate()
    t0 = time.time()
    bounds = optimum.solve_eval_task(env, refine_steps=args.refine_steps)
    t1 = time.time()
    rh = receding_horizon.receding_horizon_eval(env, n_iter=args.rh_iters)
    rhn = receding_horizon.receding_horizon_eval(
        env, key=jax.random.PRNGKey(args.seed), noise=True, n_iter=args.rh_iters
    )
    t2 = time.time()
    payload = {
        "gamma": gamma,
        "steps": env.episode_steps,
        **{c: optimum.condition_json(b) for c, b in bounds.items()},
        "receding_horizon": {c: float(np.mean(v)) for c, v in rh.items()},
        "receding_horizon_noisy": {**{c: float(np.mean(v)) for c, v in rhn.items()}, "seed": args.seed},
        "seconds": {"bound": t1 - t0, "receding_horizon": t2 - t1},
    }
    if args.json:
        sys.stdout.write(json.dumps(payload) + "\n")
    else:
        print(_table(payload))
    return 0


if __name__ == "__main__":
    run_main(main)
