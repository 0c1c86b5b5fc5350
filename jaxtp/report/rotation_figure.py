"""Tables and the figure of the rotation analysis (``jaxtp.report.rotation_analysis``) of several
runs beside the LQR: ``scripts/rotation_analysis.py`` and ``docs/rotation/``."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.claims_spread import spread
from jaxtp.report.tables import write_csv

# (column, how to read it from one seed's numbers, format)
COLUMNS = (
    ("k_x at targets", lambda s: s["k_x_targets"], "{:.2f}"),
    ("k_v at targets", lambda s: s["k_v_targets"], "{:.2f}"),
    ("k_v / k_x", lambda s: s["k_v_targets"] / s["k_x_targets"], "{:.2f}"),
    ("margin − (deg)", lambda s: s["margin_targets"][0], "{:.0f}"),
    ("margin + (deg)", lambda s: s["margin_targets"][1], "{:.0f}"),
    ("J = 2·J(0) at − (deg)", lambda s: s["fail_angles"][0], "{:.0f}"),
    ("J = 2·J(0) at + (deg)", lambda s: s["fail_angles"][1], "{:.0f}"),
    ("J(0)", lambda s: s["J0"], "{:.3f}"),
    ("J(±30)/J(0)", lambda s: s.get("J_ratio_30", np.nan), "{:.2f}"),
    ("J(±60)/J(0)", lambda s: s.get("J_ratio_60", np.nan), "{:.2f}"),
    ("saturated at 0", lambda s: s["saturation"]["0"], "{:.0%}"),
    ("saturated at ±60", lambda s: (s["saturation"]["-60"] + s["saturation"]["60"]) / 2, "{:.0%}"),
)


def _cells(per_seed: Sequence[dict]) -> list[str]:
    out = []
    for _, get, fmt in COLUMNS:
        out.append(spread([get(s) for s in per_seed]).text(lambda x, f=fmt: f.format(x)))
    return out


def markdown_table(results: Sequence[dict], labels: Sequence[str]) -> str:
    """One row per run (mean [min–max] over its seeds) and one for the LQR (of the first run's
    episodes), the columns of ``COLUMNS``."""
    head = ["model", "iteration", "seeds"] + [c for c, _, _ in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, r in zip(labels, results):
        lines.append(
            "| " + " | ".join([label, str(r["iteration"]), str(len(r["seeds"]))] + _cells(r["per_seed"])) + " |"
        )
    lines.append("| " + " | ".join(["LQR", "–", "–"] + _cells([results[0]["lqr"]])) + " |")
    return "\n".join(lines)


def write_table_csv(path, results: Sequence[dict], labels: Sequence[str]) -> Path:
    """``model,seed,<COLUMNS>`` with one row per seed of every run and one for the LQR."""
    rows = []
    for label, r in zip(labels, results):
        rows += [[label, seed] + [get(s) for _, get, _ in COLUMNS] for seed, s in zip(r["seeds"], r["per_seed"])]
    rows.append(["LQR", ""] + [get(results[0]["lqr"]) for _, get, _ in COLUMNS])
    return write_csv(path, ["model", "seed"] + [c for c, _, _ in COLUMNS], rows)


def plot(path, results: Sequence[dict], labels: Sequence[str]) -> Path:
    """Left: J(γ)/J(0) of every run (mean over seeds, min–max band) and the LQR. Right: the
    linearized loop's stability margin against the rotation at which J doubles, per seed and
    side, with the identity line."""
    fig = canvas.figure_of_size(13.0, 5.0)
    ax_j, ax_m = fig.subplots(1, 2)
    colours = [f"C{i}" for i in range(len(results))]
    for label, r, c in zip(labels, results, colours):
        J = np.array([s["J_gamma"] for s in r["per_seed"]])
        canvas.mean_band(ax_j, r["gammas"], J / J[:, [r["gammas"].index(0.0)]], label, color=c, marker="o", ms=3)
        lo = np.array([[s["margin_targets"][i], s["fail_angles"][i]] for s in r["per_seed"] for i in (0, 1)])
        ax_m.scatter(np.abs(lo[:, 0]), np.abs(lo[:, 1]), color=c, s=22, label=label)
    lqr = results[0]["lqr"]
    ax_j.plot(
        results[0]["gammas"], np.array(lqr["J_gamma"]) / lqr["J0"], color=canvas.COLOURS["lqr"], ls=":", label="LQR"
    )
    ax_m.scatter(
        np.abs(lqr["margin_targets"]), np.abs(lqr["fail_angles"]), color="black", marker="*", s=120, label="LQR"
    )
    ax_j.set(xlabel=canvas.GAMMA_LABEL, ylabel="J(γ) / J(0), stationary targets", yscale="log")
    ax_j.axhline(2.0, color="grey", lw=0.8, ls="--")
    ax_j.legend(fontsize=8)
    ax_m.plot([20, 70], [20, 70], color="grey", lw=0.8, ls="--")
    ax_m.set(
        xlabel="|rotation| at which the linearized loop (three-step delay) loses stability [deg]",
        ylabel="|rotation| at which J reaches 2·J(0) [deg]",
    )
    ax_m.legend(fontsize=8)
    return canvas.save_png(fig, path)
