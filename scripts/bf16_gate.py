#!/usr/bin/env python
"""The bf16-as-default quality gate on two multi-seed runs of the same preset (issue 11):
``--fp32 RUN --bf16 RUN``. Per seed, the last iteration's J_stationary and pred_mse_1step from
each run's metrics.csv; the gate holds when the mean and the worst J of bf16 are within
``--j-tol`` (5 %) of fp32's and no seed's one-step MSE exceeds ``--mse-ratio`` (3x) its fp32
twin's. Prints a per-seed table (``--json``: one JSON object); exit 0 either way.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli.common import ArgumentParser, add_debug_flag, run_main

FIELDS = ("J_stationary", "pred_mse_1step")


def final_per_seed(run: Path) -> tuple[int, dict[int, dict[str, float]]]:
    """``(last iteration, {seed: {field: value}})`` from ``run/metrics.csv``."""
    path = run / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.csv in run directory {run}")
    rows = list(csv.DictReader(path.open()))
    if not rows:
        raise ValueError(f"{path} has no rows")
    last = max(int(r["iteration"]) for r in rows)
    return last, {int(r["seed"]): {f: float(r[f]) for f in FIELDS} for r in rows if int(r["iteration"]) == last}


def gate(fp32: dict, bf16: dict, j_tol: float, mse_ratio: float) -> dict[str, Any]:
    seeds = sorted(set(fp32) & set(bf16))
    if not seeds:
        raise ValueError("the two runs share no seed")
    j32, j16 = [fp32[s]["J_stationary"] for s in seeds], [bf16[s]["J_stationary"] for s in seeds]
    ratios = {s: bf16[s]["pred_mse_1step"] / fp32[s]["pred_mse_1step"] for s in seeds}
    mean32, mean16, worst32, worst16 = sum(j32) / len(j32), sum(j16) / len(j16), max(j32), max(j16)
    checks = {
        "mean_J": mean16 <= (1 + j_tol) * mean32,
        "worst_J": worst16 <= (1 + j_tol) * worst32,
        "mse_1step": max(ratios.values()) <= mse_ratio,
    }
    return {
        "seeds": seeds,
        "per_seed": {s: {"fp32": fp32[s], "bf16": bf16[s], "mse_ratio": ratios[s]} for s in seeds},
        "mean_J": [mean32, mean16],
        "worst_J": [worst32, worst16],
        "checks": checks,
        "holds": all(checks.values()),
    }


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="bf16_gate.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--fp32", type=Path, required=True, help="the fp32 run directory")
    p.add_argument("--bf16", type=Path, required=True, help="the bf16 run directory")
    p.add_argument("--j-tol", type=float, default=0.05, help="allowed relative excess of mean and worst J")
    p.add_argument("--mse-ratio", type=float, default=3.0, help="allowed per-seed one-step MSE ratio bf16 / fp32")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_debug_flag(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    (it32, fp32), (it16, bf16) = final_per_seed(args.fp32), final_per_seed(args.bf16)
    if it32 != it16:
        raise ValueError(f"runs end at different iterations: fp32 {it32}, bf16 {it16} (is one still training?)")
    res: dict[str, Any] = {**gate(fp32, bf16, args.j_tol, args.mse_ratio), "iteration": it32}
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"iteration {it32}\nseed  J fp32  J bf16  mse1 fp32  mse1 bf16  ratio")
    for s, d in res["per_seed"].items():
        print(
            f"{s:>4}  {d['fp32']['J_stationary']:6.3f}  {d['bf16']['J_stationary']:6.3f}  "
            f"{d['fp32']['pred_mse_1step']:9.2e}  {d['bf16']['pred_mse_1step']:9.2e}  {d['mse_ratio']:5.2f}"
        )
    print(
        f"mean J {res['mean_J'][0]:.3f} -> {res['mean_J'][1]:.3f}; worst J {res['worst_J'][0]:.3f} -> "
        f"{res['worst_J'][1]:.3f}; checks {res['checks']}; gate {'holds' if res['holds'] else 'fails'}"
    )
    return 0


if __name__ == "__main__":
    run_main(main)
