"""Report section "Beyond the paper: model-free RL at the same experience".

J on the 8-target task against environment steps played, for rejax's SAC and PPO
(``scripts/baselines_rl.py`` curves: ``curve.csv`` files) and for the paper's agent (its
``metrics.csv``: iteration ``i`` has played ``i * episodes_per_iteration * T`` steps), each as the
mean over seeds with the min-max spread as a band, and the LQR and the open-loop optimum of J
(the achieved J of ``jaxtp.baselines.optimum``, noise-free; the optimum lies between its certified
lower bound and this) as lines. Agents trained on stationary targets are scored on stationary
ones, agents trained on moving targets on moving ones (the two panels).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxtp.report import canvas
from jaxtp.report.tables import write_csv

TITLE = "Beyond the paper: model-free RL at the same experience"
REGIMES = ("stationary", "moving")
FIGURE_SIZE = (12.0, 5.0)
PAPER_BUDGET_STEPS = 150 * 10 * 200  # Table 3: 150 iterations x 10 episodes x 200 steps
STYLE = {"sac": "tab:blue", "ppo": "tab:orange", "paper's agent": "tab:red"}


def read_curve_csv(path) -> list[dict]:
    """Rows of a ``baselines_rl.py`` ``curve.csv`` (numbers parsed)."""
    with open(path, newline="") as f:
        return [
            {
                **r,
                "seed": int(r["seed"]),
                "step": int(r["step"]),
                "J_stationary": float(r["J_stationary"]),
                "J_moving": float(r["J_moving"]),
            }
            for r in csv.DictReader(f)
        ]


def load_rl_curves(rl_dir) -> dict[str, list[dict]]:
    """``{label: rows}`` for every ``rl_dir/*/curve.csv``; the label is the subdirectory's name."""
    rl_dir = Path(rl_dir)
    return {p.parent.name: read_curve_csv(p) for p in sorted(rl_dir.glob("*/curve.csv"))}


def rl_series(rows: list[dict], regime: str) -> tuple[np.ndarray, np.ndarray]:
    """``(steps [P], J [S, P])``: agents trained on ``regime`` targets, J on the same targets."""
    rows = [r for r in rows if r["train_targets"] == regime]
    steps = np.asarray(sorted({r["step"] for r in rows}), np.int64)
    seeds = sorted({r["seed"] for r in rows})
    J = np.full((len(seeds), len(steps)), np.nan)
    for r in rows:
        J[seeds.index(r["seed"]), np.searchsorted(steps, r["step"])] = r[f"J_{regime}"]
    return steps, J


def agent_series(metrics: list[dict], regime: str, steps_per_iteration: int) -> tuple[np.ndarray, np.ndarray]:
    """``(steps [P], J [S, P])`` of the paper's agent from its ``metrics.csv`` rows."""
    its = np.asarray(sorted({int(r["iteration"]) for r in metrics}), np.int64)
    seeds = sorted({int(r.get("seed", 0)) for r in metrics})
    J = np.full((len(seeds), len(its)), np.nan)
    for r in metrics:
        J[seeds.index(int(r.get("seed", 0))), np.searchsorted(its, int(r["iteration"]))] = float(r[f"J_{regime}"])
    return its * steps_per_iteration, J


def at_budget(steps: np.ndarray, J: np.ndarray, budget: int) -> tuple[int, np.ndarray] | None:
    """``(step, J [S])`` at the last evaluation within ``budget`` steps (None if there is none)."""
    idx = np.nonzero(steps <= budget)[0]
    return None if idx.size == 0 else (int(steps[idx[-1]]), J[:, idx[-1]])


def series(curves: dict[str, list[dict]], agent: dict[str, list[dict]] | None, steps_per_iteration: int) -> dict:
    """``{regime: {label: (steps, J)}}`` for every RL curve and the paper's agent."""
    out = {}
    for regime in REGIMES:
        out[regime] = {label: rl_series(rows, regime) for label, rows in curves.items()}
        out[regime] = {k: v for k, v in out[regime].items() if v[0].size}
        if agent and regime in agent:
            out[regime]["paper's agent"] = agent_series(agent[regime], regime, steps_per_iteration)
    return out


def summary_rows(data: dict, budgets=(PAPER_BUDGET_STEPS,)) -> list[dict]:
    """One row per regime, curve and budget (and its end): J mean, std, min, max over seeds."""
    rows = []
    for regime, by_label in data.items():
        for label, (steps, J) in by_label.items():
            points = [("end", at_budget(steps, J, int(steps[-1])))]
            points += [(f"<= {b:,}", at_budget(steps, J, b)) for b in budgets if b < steps[-1]]
            for name, point in points:
                if point is None:
                    continue
                step, j = point
                rows.append(
                    {
                        "regime": regime,
                        "curve": label,
                        "budget": name,
                        "step": step,
                        "seeds": int(j.size),
                        "J_mean": float(np.mean(j)),
                        "J_std": float(np.std(j)),
                        "J_min": float(np.min(j)),
                        "J_max": float(np.max(j)),
                    }
                )
    return rows


def steps_to_reach(steps: np.ndarray, J: np.ndarray, level: float) -> int | None:
    """The first evaluation step at which the mean J over seeds is at most ``level``."""
    idx = np.nonzero(np.nanmean(J, 0) <= level)[0]
    return None if idx.size == 0 else int(steps[idx[0]])


def efficiency_lines(data: dict, lqr: dict, budget: int = PAPER_BUDGET_STEPS, tolerance: float = 1.1) -> list[str]:
    """Plain statements: which curve has the lowest mean J within ``budget`` steps, and how many
    steps each needs to come within ``tolerance`` x the LQR's J (our criterion)."""
    lines = []
    for regime, by_label in data.items():
        at: dict[str, tuple[int, float]] = {}
        for k, (st, J) in by_label.items():
            point = at_budget(st, J, budget)
            if point is not None:
                at[k] = (point[0], float(np.mean(point[1])))
        if at:
            best = min(at, key=lambda k: at[k][1])
            others = ", ".join(f"{k} {j:.3f}" for k, (_, j) in sorted(at.items(), key=lambda kv: kv[1][1]) if k != best)
            lines.append(
                f"{regime} targets, within {budget:,} steps: the lowest mean J is {best}'s "
                f"({at[best][1]:.3f} at {at[best][0]:,} steps)" + (f"; then {others}." if others else ".")
            )
        level = tolerance * lqr.get(regime, np.nan)
        reach = {k: steps_to_reach(st, J, level) for k, (st, J) in by_label.items()}
        lines.append(
            f"{regime} targets, steps until the mean J is within {tolerance:g} x the LQR's ({level:.3f}): "
            + ", ".join(
                f"{k} {'not within ' + format(int(st[-1]), ',') if v is None else format(v, ',')}"
                for (k, v), (st, _) in zip(reach.items(), by_label.values())
            )
            + "."
        )
    return lines


def write_rl_csv(path, data: dict, lqr: dict, optimum: dict) -> Path:
    """``regime,curve,seed,step,J`` for every point, plus the LQR and optimum lines (seed -1)."""
    rows = []
    for regime, by_label in data.items():
        for label, (steps, J) in by_label.items():
            for s in range(J.shape[0]):
                rows += [[regime, label, s, int(st), J[s, k]] for k, st in enumerate(steps)]
        rows.append([regime, "LQR", -1, 0, lqr.get(regime, np.nan)])
        rows.append([regime, "open-loop optimum (achieved, noise-free)", -1, 0, optimum.get(regime, np.nan)])
    return write_csv(path, ["regime", "curve", "seed", "step", "J"], rows)


def _colour(label: str) -> str:
    return STYLE.get(label.split("-")[0].lower(), STYLE.get(label, "tab:gray"))


def plot_rl_baselines(path, data: dict, lqr: dict, optimum: dict) -> Path:
    """Two panels (stationary, moving): J against environment steps, mean and min-max band."""
    fig = canvas.figure_of_size(*FIGURE_SIZE)
    axes = fig.subplots(1, 2)
    styles = ["-", "--", "-.", ":"]
    for ax, regime in zip(axes, REGIMES):
        seen: dict[str, int] = {}
        for label, (steps, J) in data.get(regime, {}).items():
            colour = _colour(label)
            ls = styles[seen.get(colour, 0) % len(styles)]  # a second budget of one algorithm: dashed
            seen[colour] = seen.get(colour, 0) + 1
            label = f"{label} (mean of {J.shape[0]})"
            canvas.mean_band(ax, np.maximum(steps, 1), J, label, colour, alpha=0.15, ls=ls, lw=1.6)
        ax.axhline(lqr.get(regime, np.nan), color=canvas.COLOURS["lqr"], ls=":", lw=1.8, label="LQR")
        ax.axhline(
            optimum.get(regime, np.nan),
            color=canvas.COLOURS["optimum"],
            ls="-.",
            lw=1.2,
            label="open-loop optimum (noise-free)",
        )
        ax.axvline(PAPER_BUDGET_STEPS, color="gray", lw=0.8, alpha=0.6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("environment steps played (per seed)")
        ax.set_ylabel(canvas.J_LABEL)
        ax.set_title(f"trained and evaluated on {regime} targets", fontsize="medium")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small")
    fig.suptitle("J on the 8-target task against experience (band: min-max over seeds; grey line: 300 k steps)")
    return canvas.save_png(fig, path)


def markdown(rows: list[dict], lqr: dict, optimum: dict, figure: str, data_csv: str, notes: list[str]) -> list[str]:
    """The section's markdown lines: the table of J at the paper's budget and at each curve's end."""
    L = [
        f"## {TITLE}",
        "",
        "The paper compares its agent with the LQR only. Here rejax's SAC and PPO (model-free, configured with "
        "rejax's published Brax-reacher hyperparameters) learn the same task from the same training episodes, and "
        "play the same 8-target evaluation episodes with the same noise. x-axis: environment steps played per seed; "
        f"the paper's budget is 150 × 10 episodes × 200 steps = {PAPER_BUDGET_STEPS:,} steps.",
        "",
        f"![{TITLE}]({figure})",
        "",
        f"Data: `{data_csv}`.",
        "",
        "| targets | curve | budget | at step | seeds | J mean ± std | J min – max |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        L.append(
            f"| {r['regime']} | {r['curve']} | {r['budget']} | {r['step']:,} | {r['seeds']} | "
            f"{r['J_mean']:.3f} ± {r['J_std']:.3f} | {r['J_min']:.3f} – {r['J_max']:.3f} |"
        )
    for regime in REGIMES:
        L.append(f"| {regime} | LQR | – | – | – | {lqr.get(regime, np.nan):.3f} | – |")
        L.append(
            f"| {regime} | open-loop optimum (achieved, noise-free) | – | – | – | "
            f"{optimum.get(regime, np.nan):.3f} | – |"
        )
    return L + [""] + [f"- {n}" for n in notes] + [""]


def build_section(
    out: Path,
    curves: dict[str, list[dict]],
    agent: dict[str, list[dict]] | None,
    steps_per_iteration: int,
    lqr: dict,
    optimum: dict,
    notes: Sequence[str] = (),
) -> dict:
    """Write ``out/figures/rl_baselines.png`` and ``out/data/rl_baselines.csv``; returns
    ``{"markdown": [lines], "summary": rows, "figure", "data"}`` (paths relative to ``out``)."""
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "data").mkdir(parents=True, exist_ok=True)
    data = series(curves, agent, steps_per_iteration)
    plot_rl_baselines(out / "figures" / "rl_baselines.png", data, lqr, optimum)
    write_rl_csv(out / "data" / "rl_baselines.csv", data, lqr, optimum)
    rows = summary_rows(data)
    notes = efficiency_lines(data, lqr) + list(notes)
    lines = markdown(rows, lqr, optimum, "figures/rl_baselines.png", "data/rl_baselines.csv", notes)
    return {"markdown": lines, "summary": rows, "figure": "figures/rl_baselines.png", "data": "data/rl_baselines.csv"}
