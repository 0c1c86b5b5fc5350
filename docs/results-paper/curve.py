#!/usr/bin/env python
"""The paper-preset run's learning curve so far, beside the quick preset's, and where it heads.

Usage: python docs/results-paper/curve.py PAPER/metrics.csv QUICK/metrics.csv OUT_DIR

Writes OUT_DIR/curve.png (J on stationary and moving targets, one-step MSE, against iterations
and against episodes played) and prints a markdown table of the paper run every 5 iterations.
The extrapolation fits ``J(i) = J_inf + c * i^(-alpha)`` (scipy's curve_fit) to the paper run's
J_stationary from iteration 10 on and evaluates it at 150; it is a fit, not a measurement.
"""

import csv
import sys
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.optimize import curve_fit


def read(path: str) -> dict[int, dict[str, np.ndarray]]:
    rows = list(csv.DictReader(open(path)))
    out = {}
    for s in sorted({int(r["seed"]) for r in rows}):
        sr = [r for r in rows if int(r["seed"]) == s]
        out[s] = {k: np.array([float(r[k]) for r in sr]) for k in sr[0] if k != "seed"}
    return out


def power(i, j_inf, c, alpha):
    return j_inf + c * i ** (-alpha)


def main(paper_csv: str, quick_csv: str, out_dir: str) -> None:
    paper, quick = read(paper_csv), read(quick_csv)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    for ax, key, label in zip(
        axes, ("J_stationary", "J_moving", "pred_mse_1step"), ("J, stationary", "J, moving", "one-step MSE")
    ):
        for s, m in quick.items():
            ax.plot(m["iteration"], m[key], color="tab:blue", lw=0.8, alpha=0.6, label="quick" if s == 0 else None)
        for s, m in paper.items():
            ax.plot(m["iteration"], m[key], color="tab:red", lw=1.5, label=f"paper (seed {s})")
        if key.startswith("J_"):
            lqr = next(iter(paper.values()))["lqr_" + key]
            ax.axhline(float(np.mean(lqr)), color="black", ls=":", label="LQR")
            ax.set_ylim(0.3, 1.5)
        else:
            ax.set_yscale("log")
        ax.set(xlabel="iteration (10 episodes each)", ylabel=label, xlim=(0, 150))
        ax.legend(fontsize=8)
    fig.savefig(out / "curve.png", dpi=100)

    for s, m in paper.items():
        it, J = m["iteration"], m["J_stationary"]
        print(f"paper seed {s}: {len(it)} iterations, {m['wall_s'][-1] if 'wall_s' in m else float('nan'):.0f} s")
        print("| iteration | J stationary | J moving | LQR (stat.) | one-step MSE | AR MSE |")
        print("|---|---|---|---|---|---|")
        for k in range(4, len(it), 5):
            print(
                f"| {int(it[k])} | {J[k]:.3f} | {m['J_moving'][k]:.3f} | {m['lqr_J_stationary'][k]:.3f} "
                f"| {m['pred_mse_1step'][k]:.2e} | {m['pred_mse_ar'][k]:.2e} |"
            )
        keep = it >= 10
        if keep.sum() >= 6:
            p, _ = curve_fit(power, it[keep], J[keep], p0=(0.35, 1.0, 0.5), maxfev=20000)
            print(f"fit J = {p[0]:.3f} + {p[1]:.3f} * i^-{p[2]:.2f}: J(150) = {power(150.0, *p):.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:4])
