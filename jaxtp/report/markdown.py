"""``report.md``: configuration, wall times, the claims table, the figures inline (relative
paths) and the J table, all generated from the numbers. A number measured on several seeds is
shown as ``mean [min–max]``."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from jaxtp.config import TrainConfig
from jaxtp.report import claims as cl
from jaxtp.report.claims_spread import VERDICTS, spread
from jaxtp.report.data import ReportData


def _fmt(x: float) -> str:
    x = float(x)
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e4):
        return f"{x:.3g}"
    return f"{x:.4g}"


def _rel(path: Path, out: Path) -> str:
    try:
        return os.path.relpath(Path(path).resolve(), Path(out).resolve())
    except ValueError:
        return str(path)


def _seconds(s: float) -> str:
    s = float(s)
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"


def _cell(text) -> str:
    """Markdown table cell: a literal ``|`` would end the cell."""
    return str(text).replace("|", "\\|")


def _seeds_text(values) -> str:
    """``mean [min–max]`` of per-seed values (a single value alone)."""
    return spread(values).text(_fmt)


def claims_table(claims: list[dict]) -> list[str]:
    lines = ["| # | Paper's claim | Where in the paper | Measured | Criterion | Verdict |", "|---|---|---|---|---|---|"]
    for i, c in enumerate(claims, 1):
        measured = "<br>".join(f"{_cell(k)} = {_seeds_text(v['per_seed'])}" for k, v in c["measured"].items())
        verdict = f"**{c['verdict']}**"
        lines.append(
            f"| {i} | {_cell(c['claim'])} | {_cell(c['paper'])} | {measured} | {_cell(c['criterion'])} | {verdict} |"
        )
    return lines


def j_table(data: ReportData) -> list[str]:
    g = data.settings.perturb_gamma
    lines = [
        "| Controller | J stationary (γ = 0) | J moving (γ = 0) | J stationary (γ = %g°) | J moving (γ = %g°) |"
        % (g, g),
        "|---|---|---|---|---|",
    ]
    for r in cl.REGIMES:
        v, m = data.views[r], data.models[r]
        lines.append(
            f"| policy trained on {r} targets, iteration {v.early_iteration} ({v.early_source}) | "
            f"{_seeds_text(m.early['stationary'].J)} | {_seeds_text(m.early['moving'].J)} | – | – |"
        )
        lines.append(
            f"| policy trained on {r} targets, final (iteration {v.final_iteration}) | "
            f"{_seeds_text(m.final['stationary'].J)} | {_seeds_text(m.final['moving'].J)} | "
            f"{_seeds_text(m.perturbed['stationary'].J)} | {_seeds_text(m.perturbed['moving'].J)} |"
        )
    lines.append(
        f"| LQR | {_fmt(data.lqr['stationary'].J)} | {_fmt(data.lqr['moving'].J)} | "
        f"{_fmt(data.lqr_perturbed['stationary'].J)} | {_fmt(data.lqr_perturbed['moving'].J)} |"
    )
    opt = data.optimum
    has_g = bool(np.any(np.isclose(opt.gammas, g)))

    def row(label, field, fmt=_fmt):
        at0 = opt.mean(field, 0.0)
        atg = opt.mean(field, g) if has_g else None
        pert = f"{fmt(atg['stationary'])} | {fmt(atg['moving'])}" if atg else "– | –"
        lines.append(f"| {label} | {fmt(at0['stationary'])} | {fmt(at0['moving'])} | {pert} |")

    row(
        "receding horizon r = 20, perfect model (the paper's objective solved on the true dynamics), task's noise",
        "rh_noisy",
    )
    row("receding horizon r = 20, perfect model, noise-free", "rh_noise_free")
    lb0, ach0 = opt.mean("lower_bound", 0.0), opt.mean("achieved", 0.0)
    lbg, achg = (opt.mean("lower_bound", g), opt.mean("achieved", g)) if has_g else (None, None)

    def bracket(c, lb, ach):
        return f"{lb[c]:.5f} – {ach[c]:.5f}" if lb else "–"

    lines.append(
        "| open-loop optimum, noise-free: certified lower bound – achieved | "
        f"{bracket('stationary', lb0, ach0)} | {bracket('moving', lb0, ach0)} | "
        f"{bracket('stationary', lbg, achg)} | {bracket('moving', lbg, achg)} |"
    )
    return lines


def optimum_sentence(data: ReportData) -> str:
    lb, ach = data.optimum.mean("lower_bound", 0.0), data.optimum.mean("achieved", 0.0)
    return (
        "At γ = 0 the open-loop optimum of J lies between "
        f"{lb['stationary']:.5f} and {ach['stationary']:.5f} on stationary targets and between "
        f"{lb['moving']:.5f} and {ach['moving']:.5f} on moving targets (certified lower bound and achieved "
        "J, noise-free; Methods)."
    )


def _checks(data: ReportData) -> str:
    opt = data.optimum
    n = len(opt.gammas)
    real = {c: int(np.sum(v)) for c, v in opt.realizable.items()}
    wall = {c: int(np.sum(v)) for c, v in opt.wall_above_lp.items()}
    return (
        f"of the {8 * n} LP solutions per condition ({n} rotations × 8 targets), "
        f"{real['stationary']} (stationary) and {real['moving']} (moving) are produced exactly by controls, so "
        "the relaxation was tight there; the wall bound exceeds the LP bound in "
        f"{wall['stationary']} and {wall['moving']} of them, so touching the wall cannot help there. "
        f"{opt.solve_s:.0f} s of linear programs."
    )


def config_table(data: ReportData) -> list[str]:
    paper = TrainConfig()
    cfgs = {r: data.views[r].config for r in cl.REGIMES}
    lines = ["| Field | stationary run | moving run | paper (Table 3) |", "|---|---|---|---|"]
    for f in dataclasses.fields(TrainConfig):
        vals = [getattr(cfgs[r], f.name) for r in cl.REGIMES]
        p = getattr(paper, f.name)
        mark = "" if all(v == p for v in vals) else " ⚠"
        lines.append(f"| {f.name}{mark} | {vals[0]} | {vals[1]} | {p} |")
    return lines


def write_report(
    path: Path,
    data: ReportData,
    claims: list[dict],
    figures: list[dict],
    csvs: list[Path],
    wall: dict[str, float],
    preset: str | None,
    generated: str,
) -> Path:
    out = Path(path).parent
    count = {v: sum(c["verdict"] == v for c in claims) for v in VERDICTS}
    n_seeds = len(data.seeds)
    seeds = f"seed {data.seeds[0]}" if n_seeds == 1 else f"seeds {', '.join(map(str, data.seeds))}"
    L = [
        "# Reproduction report: Huebotter et al. 2022, "
        "*Learning Policies for Continuous Control via Transition Models*",
        "",
    ]
    L += [
        f"Generated by `scripts/reproduce.py` on {generated}; preset **{preset or 'from existing runs'}**. "
        f"Runs: "
        + ", ".join(
            f"`{_rel(v.path, out)}` ({v.final_iteration} iterations, trained on {r} targets)"
            for r, v in data.views.items()
        )
        + ".",
        "",
    ]
    L += [
        f"Of the paper's {len(claims)} claims checked below, **{count['holds']} "
        f"{'holds' if count['holds'] == 1 else 'hold'}**, **{count['mixed']} {'is' if count['mixed'] == 1 else 'are'} "
        f"mixed** and **{count['does not hold']} {'does' if count['does not hold'] == 1 else 'do'} not hold** "
        f"by our numbers over {n_seeds} seed{'s' if n_seeds > 1 else ''} per training regime ({seeds}) and the "
        "stated criteria (thresholds are ours; the paper gives none). Every measured number is the mean over "
        "the seeds with its [min–max]; a claim holds where the mean and every seed meet its criterion, does not "
        "hold where neither the mean nor any seed does, and is mixed otherwise (the spread crosses the "
        "threshold). A comparison of the two regimes pairs seed i of one with seed i of the other.",
        "",
    ]
    L += ["## Claims", ""] + claims_table(claims) + [""]
    L += ["### Where we differ and why", ""]
    for i, c in enumerate(claims, 1):
        L.append(f"{i}. *{c['claim']}* — {c['verdict']}. {c['comment']}")
    gap = cl.budget_gap(data.views["stationary"].config)
    L += [
        "",
        "### Training budget",
        "",
        (
            f"Compared with the paper's Table 3 our runs differ in: {gap}. Claims about the quality of the learned "
            "models can only be expected to hold with a budget close to the paper's."
            if gap
            else "Our runs use the paper's training budget (Table 3)."
        ),
        "",
    ]
    L += (
        [
            "## J on the 8-target task",
            "",
            "J = Δt Σ |position − target| over the 200 steps, mean over the 8 targets (units · s); policies: mean "
            "over the seeds [min–max]. Policies and the LQR are evaluated with the paper's noise and the evaluation "
            "key of the training metrics (each seed its own; the LQR the first seed's). " + optimum_sentence(data),
            "",
        ]
        + j_table(data)
        + [""]
    )
    L += ["## Figures", ""]
    for fig in figures:
        L += [
            f"### {fig['title']}",
            "",
            f"![{fig['title']}]({fig['path']})",
            "",
            fig["caption"],
            f"Data: `{fig['data']}`." if fig.get("data") else "",
            "",
        ]
    L += ["## Wall times", "", "| Stage | Wall time |", "|---|---|"]
    L += [f"| {k} | {_seconds(v)} |" for k, v in wall.items()] + [""]
    L += ["## Configuration", "", "Fields marked ⚠ differ from the paper's Table 3.", ""] + config_table(data) + [""]
    s = data.settings
    L += ["Report settings: " + ", ".join(f"{f.name} = {getattr(s, f.name)}" for f in dataclasses.fields(s)) + ".", ""]
    L += [
        "## Methods and caveats",
        "",
        f"- Early-in-training states: iteration {', '.join(str(v.early_iteration) for v in data.views.values())} "
        f"({', '.join(v.early_source for v in data.views.values())}); the paper shows iteration 20 of 150.",
        "- The open-loop optimum of J (the best any controller could do knowing the task, the rotation and the "
        "targets' future, noise-free) is bracketed by a certified lower bound and an achieved J "
        "(`jaxtp/baselines/optimum.py`). The bound is a linear program (HiGHS): the clipped dynamics are relaxed "
        "exactly where that is possible (the reachable accelerations form a convex polygon for every rotation; the "
        "velocity clip only shrinks an acceleration component), |·| by cutting planes, and its value is "
        "recomputed by weak duality from the solver's duals; episodes that touch the position wall are bounded "
        "separately. The achieved J replays the LP's controls through the environment. Checks: "
        f"{_checks(data)}",
        "- The receding-horizon reference solves the paper's imagined objective (squared distance to the recorded "
        f"targets over r = 20 steps) on the true dynamics from the true state at every step ({s.rh_iters} projected-"
        "gradient iterations per step, warm-started), applies the first action and repeats: what the method could "
        "reach with a perfect transition model. It is an achieved J of that objective's optimum, not a bound.",
        "- Prediction MSE claims average the last "
        f"{s.tail_fraction:.0%} of iterations of `pred_mse_1step` / `pred_mse_ar` (16 evaluation episodes, "
        "30 warm-up steps, 100 predicted steps); J claims use the final policy.",
        "- The paper's trajectory caption names the LQR panels 'C & D'; "
        "we read it as C & G (γ = 0) and D & H (γ = 60°).",
        f"- {n_seeds} seed{'s' if n_seeds > 1 else ''} per training regime ({seeds}), trained in one vmapped "
        "program per regime; every learned model's number is computed for each seed. The LQR, the optimum and the "
        "receding-horizon planner do not depend on the training seed. The figures of single episodes (predictions, "
        f"trajectories, animation) show seed {data.seeds[0]}.",
        "",
    ]
    L += ["## Files", ""] + [f"- `{_rel(p, out)}`" for p in csvs] + ["- `results.json` (every number above)", ""]
    Path(path).write_text("\n".join(L))
    return Path(path)
