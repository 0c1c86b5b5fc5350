"""The report's section "Why the learned models are less robust to rotation" (issue 12 item 4):
``jaxtp.report.rotation_analysis`` of both runs, its table, figure and CSV, and sentences
generated from the numbers."""

from __future__ import annotations

from pathlib import Path

from jaxtp.report import rotation_analysis as ra
from jaxtp.report import rotation_figure as rf
from jaxtp.report.claims_spread import spread
from jaxtp.report.runs_view import RunView

FIGURE = "figures/rotation_analysis.png"
DATA = "data/rotation_analysis.csv"


def _sentences(results: list[dict], labels: list[str]) -> list[str]:
    lqr = results[0]["lqr"]
    lines = []
    for label, r in zip(labels, results):
        kx = spread([s["k_x_targets"] for s in r["per_seed"]])
        kv = spread([s["k_v_targets"] for s in r["per_seed"]])
        lo = spread([s["margin_targets"][0] for s in r["per_seed"]])
        hi = spread([s["margin_targets"][1] for s in r["per_seed"]])
        sat = spread([(s["saturation"]["-60"] + s["saturation"]["60"]) / 2 for s in r["per_seed"]])
        lines.append(
            f"- **{label}**: position gain k_x = {kx.text(lambda x: f'{x:.2f}')} "
            f"({kx.mean / lqr['k_x_targets']:.1f}× the LQR's), velocity gain k_v = {kv.text(lambda x: f'{x:.2f}')} "
            f"({kv.mean / lqr['k_v_targets']:.1f}×); its linearized loop loses stability at "
            f"{lo.text(lambda x: f'{x:.0f}')}° and +{hi.text(lambda x: f'{x:.0f}')}° "
            f"(the LQR's ±{lqr['margin_targets'][1]:.0f}°); "
            f"at ±60° its action saturates on {sat.text(lambda x: f'{x:.0%}')} of the steps (the LQR's "
            f"{(lqr['saturation']['-60'] + lqr['saturation']['60']) / 2:.0%})."
        )
    return lines


def _reading(results: list[dict], velocity_gains: list[float]) -> str:
    """What the numbers say, decided from them: whether the models' margins are below the LQR's
    and whether that comes with a higher position gain and a lower damping ratio k_v/k_x."""
    lqr = results[0]["lqr"]
    seeds = [s for r in results for s in r["per_seed"]]
    margin = min(-lqr["margin_targets"][0], lqr["margin_targets"][1])
    smaller = sum(min(-s["margin_targets"][0], s["margin_targets"][1]) < margin for s in seeds)
    ratio_lqr = lqr["k_v_targets"] / lqr["k_x_targets"]
    underdamped = sum(
        s["k_x_targets"] > lqr["k_x_targets"] and s["k_v_targets"] / s["k_x_targets"] < ratio_lqr for s in seeds
    )
    text = (
        f"{smaller} of the {len(seeds)} learned models lose stability (linearized) at a smaller rotation than the "
        f"LQR's ±{margin:.0f}° on some side; {underdamped} have a higher position gain and a lower damping ratio "
        f"k_v/k_x than the LQR's {ratio_lqr:.2f}. The right panel compares each model's margin with the rotation at "
        "which its J doubles. "
    )
    return text + (
        "The paper's imagined objective is the squared distance over r steps weighed by the target gain x_g "
        f"(here (1, 1, g, g) with g = {', '.join(f'{g:g}' for g in velocity_gains)}; the appendix's g = 0) and has "
        "no control cost, while the LQR's Q and R weigh velocity and control by 0.1. "
        "Experiments with the horizon, sampling in imagination and a velocity weight in x_g: `docs/rotation/README.md`."
    )


def write_section(out: Path, views: dict[str, RunView], gammas=ra.DEFAULT_GAMMAS) -> tuple[list[str], dict]:
    """Analyse both runs; write the figure and CSV under ``out``; return ``(markdown lines,
    numbers for results.json)``."""
    labels = [f"trained on {name} targets" for name in views]
    results = [ra.analyze_run(v.path, gammas) for v in views.values()]
    rf.plot(out / FIGURE, results, labels)
    rf.write_table_csv(out / DATA, results, labels)
    lines = [
        "## Why the learned models are less robust to rotation",
        "",
        "Each seed's deterministic policy is linearized at the 8 targets: its gain du/dy, as a restoring "
        "position gain k_x and velocity gain k_v (the LQR's u = −K(y − x̃) has 3.16 and 1.50). With the task's "
        "three-step delay (a control reaches the position three steps later) the linearized closed loop loses "
        "stability at a rotation that the table calls the margin (`jaxtp/stability.py`; the LQR's is ±61°). "
        "Beside it, the rotation at which J first reaches twice J(0) (stationary targets). Mean [min–max] over seeds; "
        "criteria and analysis are ours (the paper gives none).",
        "",
        rf.markdown_table(results, labels),
        "",
        *_sentences(results, labels),
        "",
        _reading(results, sorted({v.config.velocity_gain for v in views.values()})),
        "",
        f"![rotation analysis]({FIGURE})",
        "",
        f"Data: `{DATA}` (one row per seed).",
    ]
    return lines, {"labels": labels, "runs": results}
