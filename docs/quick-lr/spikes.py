#!/usr/bin/env python
"""The transition model's spikes in a multi-seed run's metrics.csv: per seed, the number of
one-step-MSE jumps above 5x between consecutive iterations after iteration 20, the max/min ratio
of the one-step MSE over iterations 51-100, the std of J_stationary over the last 20 iterations and
the final J. Usage: python docs/quick-lr/spikes.py RUN/metrics.csv [...]"""

import csv
import statistics
import sys


def seed_rows(path: str) -> dict[str, list[dict]]:
    rows = list(csv.DictReader(open(path)))
    return {s: [r for r in rows if r["seed"] == s] for s in sorted({r["seed"] for r in rows}, key=int)}


for path in sys.argv[1:]:
    print(f"{path}\n| seed | jumps > 5x | MSE max/min (it 51-100) | std J (last 20) | final J |\n|---|---|---|---|---|")
    for seed, rows in seed_rows(path).items():
        mse = [float(r["pred_mse_1step"]) for r in rows]
        J = [float(r["J_stationary"]) for r in rows]
        jumps = sum(b > 5 * a for a, b in zip(mse[20:], mse[21:]))
        spread = max(mse[50:]) / min(mse[50:])
        print(f"| {seed} | {jumps} | {spread:.1f} | {statistics.pstdev(J[-20:]):.4f} | {J[-1]:.3f} |")
