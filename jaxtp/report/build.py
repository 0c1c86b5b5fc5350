"""Write the whole report directory from two runs::

<out>/report.md  results.json  figures/*.png, figures/reaching.gif  data/*.csv
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jaxtp.report import animation, canvas, gamma_plot, learning_curves, lqr_states, markdown, predictions, trajectories
from jaxtp.report import claims as cl
from jaxtp.report.data import ReportData, Settings, compute, first_seed
from jaxtp.report.numbers import results_numbers
from jaxtp.report.runs_view import RunView
from jaxtp.report.tables import ensure_out_dir

if TYPE_CHECKING:
    from jaxtp.report.adaptation import AdaptationSettings


def _finite_or_none(x):
    """JSON-safe: non-finite floats become null (so a missing number is visible, not NaN)."""
    if isinstance(x, dict):
        return {str(k): _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, (np.ndarray, np.generic)):
        return _finite_or_none(x.tolist())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


def _figures(data: ReportData, figs: Path, dat: Path) -> tuple[list[dict], list[Path]]:
    """Draw every figure and write its CSV; returns the figure entries and the CSV paths."""
    env, s, views, models = data.env, data.settings, data.views, data.models
    entries, csvs = [], []

    def add(name, title, caption, png, csv):
        entries.append(
            {
                "name": name,
                "title": title,
                "caption": caption,
                "path": f"figures/{Path(png).name}",
                "data": f"data/{Path(csv).name}" if csv else None,
            }
        )
        if csv:
            csvs.append(Path(csv))

    steps = env.episode_steps
    add(
        "eval_task",
        "The 8-target evaluation task",
        "Paper: 'Eight equidistant targets (blue) are presented to the agent in sequence, starting from the center "
        "position (red) each time.'",
        trajectories.plot_eval_task(figs / "eval_task.png", float(env.dt), steps),
        trajectories.write_eval_task_csv(dat / "eval_task.csv", float(env.dt), steps),
    )

    metrics = {r: views[r].metrics for r in views}
    opt = data.optimum
    refs = {
        "optimum_lower_bound": opt.mean("lower_bound", 0.0),
        "optimum_achieved": opt.mean("achieved", 0.0),
        "receding_horizon": opt.mean("rh_noisy", 0.0),
    }
    E = views["stationary"].config.episodes_per_iteration
    add(
        "learning_curves",
        "Learning curves",
        "Paper: 'Model performance improves during learning. The transition model shows better predictions when "
        "the target is stationary. The policy closely approaches but never reaches the LQR baseline scores for both "
        "stationary (red dotted line) and moving targets (green dotted line).' Dash-dotted: the certified lower "
        "bound on the open-loop optimum of J (noise-free); dashed: the perfect-model receding-horizon planner "
        f"(r = 20, the task's noise). Every curve is the mean over the {len(data.seeds)} seeds with a min-max band.",
        learning_curves.plot_learning_curves(figs / "learning_curves.png", metrics, refs, E),
        learning_curves.write_learning_csv(dat / "learning_curves.csv", metrics, refs),
    )

    ep = s.example_target
    g = s.perturb_gamma
    seed0 = data.seeds[0]  # the example seed of the prediction, trajectory and animation figures
    panels = {}
    for r in views:
        m, v = models[r], views[r]
        panels[r] = {
            "early": m.ar_early.seed(0),
            "final": m.ar_final.seed(0),
            f"final_gamma{g:g}": m.ar_perturbed.seed(0),
        }
        titles = {
            "early": f"iteration {v.early_iteration} (early)",
            "final": f"iteration {v.final_iteration} (final)",
            f"final_gamma{g:g}": f"iteration {v.final_iteration}, episode at γ = {g:g}°",
        }
        index = ep if r == "stationary" else 8 + ep  # the example target's episode of the own condition
        name = "predictions" if r == "stationary" else "predictions_moving"
        png = predictions.plot_predictions(
            figs / f"{name}.png",
            name,
            panels[r],
            titles,
            index,
            float(env.dt),
            f"Trained on {r} targets, seed {seed0}, {r}-target episode {ep}: {v.config.ar_horizon} steps predicted "
            f"after {v.config.warmup_steps} warm-up steps",
        )
        add(
            name,
            f"Auto-regressive predictions (model trained on {r} targets)",
            "Paper: 'Auto-regressive transition model predictions (blue to yellow) for 100 time steps over the true "
            "state development (green) are poor at the beginning of training (left), but can closely follow the true "
            "state development at the end of the training (center). Perturbing the action with a rotation angle "
            "γ = 60° induces a mismatch between state prediction and true trajectory (right).' Each panel's episode is "
            f"played by the policy of the same iteration; seed {seed0} of {len(data.seeds)} (the MSEs of every seed "
            "are in results.json).",
            png,
            None,
        )
    csv = predictions.write_predictions_csv(dat / "predictions.csv", panels, ep, float(env.dt))
    for e in entries[-2:]:
        e["data"] = f"data/{csv.name}"
    csvs.append(csv)

    rows = []
    for r, letters in (("stationary", "ABCD"), ("moving", "EFGH")):
        m, v = models[r], views[r]
        rows.append(
            (
                f"{r} targets",
                [
                    trajectories.Panel(letters[0], f"policy, iteration {v.early_iteration}", r, first_seed(m.early[r])),
                    trajectories.Panel(letters[1], f"policy, iteration {v.final_iteration}", r, first_seed(m.final[r])),
                    trajectories.Panel(letters[2], "LQR", r, data.lqr[r]),
                    trajectories.Panel(letters[3], f"LQR, γ = {g:g}°", r, data.lqr_perturbed[r]),
                ],
            )
        )
    add(
        "trajectories",
        "Trajectories of the 8-target task",
        "Paper: 'Example trajectory plots from the evaluation task for stationary targets (top row) and moving "
        "targets (bottom row) show the improvement during learning from iteration 20 (A & E) to iteration 150 "
        "(B & F). The LQR baseline performs the target reaching optimally (C & G), but struggles when the control "
        "input u is rotated by γ = 60° (D & H).' Each row's policy was trained on that row's targets "
        f"(seed {seed0} of {len(data.seeds)}).",
        trajectories.plot_trajectory_grid(figs / "trajectories.png", rows),
        trajectories.write_trajectories_csv(dat / "trajectories.csv", rows),
    )

    curves = {
        "model trained on stationary targets": {**models["stationary"].sweep, "seeds": data.seeds},
        "model trained on moving targets": {**models["moving"].sweep, "seeds": data.seeds},
        "LQR": data.lqr_sweep,
        gamma_plot.RECEDING_HORIZON: {**opt.sweep("rh_noisy"), "gammas": opt.gammas},
        gamma_plot.OPTIMUM_BOUND: {**opt.sweep("lower_bound"), "gammas": opt.gammas},
        gamma_plot.OPTIMUM_ACHIEVED: {**opt.sweep("achieved"), "gammas": opt.gammas},
    }
    add(
        "gamma_sweep",
        "J against the rotation γ",
        "Paper: 'both models learned on stationary as well as moving targets perform close to the LQR under "
        "different perturbation conditions, but no model can reach the targets when the rotation becomes larger "
        "than γ = 90°.' The open-loop optimum (bracketed by a certified lower bound and an achieved J, "
        "noise-free) and the receding-horizon planner (with the task's noise) know the rotation; they are "
        f"computed at γ = {', '.join(f'{g:g}' for g in opt.gammas)}°. Each learned model: the mean over its "
        f"{len(data.seeds)} seeds with a min-max band.",
        gamma_plot.plot_gamma_sweep(figs / "gamma_sweep.png", data.gammas, curves, fail_gamma=90.0),
        gamma_plot.write_gamma_csv(dat / "gamma_sweep.csv", data.gammas, curves),
    )

    st = data.lqr_states
    add(
        "lqr_states",
        "LQR state evolution",
        "Paper (appendix): 'State dynamics under LQR control show that initially, velocity is increased towards the "
        "target at the maximum rate, before it plateaus and declines at the same maximum rate. The tuned controller "
        f"only has minimal overshoot at the target position.' Measured overshoot: {st.overshoot_pct:.2f}% of the "
        f"distance ({st.overshoot:.3g} units).",
        lqr_states.plot_lqr_states(figs / "lqr_states.png", st, float(env.v_max), float(env.u_max)),
        lqr_states.write_lqr_csv(dat / "lqr_states.csv", st),
    )

    final_s, final_m = (
        first_seed(models["stationary"].final["stationary"]),
        first_seed(models["moving"].final["moving"]),
    )
    gif_panels = {
        f"stationary targets (trained on stationary), J = {float(final_s.J):.3f}": final_s,
        f"moving targets (trained on moving), J = {float(final_m.J):.3f}": final_m,
    }
    add(
        "reaching",
        "Animation: the final policies reaching the 8 targets",
        f"Every {s.gif_stride}th step of panels B and F of the trajectory figure (seed {seed0}).",
        animation.save_reaching_gif(figs / "reaching.gif", gif_panels, float(env.dt), s.gif_stride),
        animation.write_animation_csv(
            dat / "reaching.csv",
            {"B": final_s, "F": final_m},
            s.gif_stride,
        ),
    )
    return entries, csvs


def _rl_section(out: Path, data: ReportData, rl_dir: Path, notes) -> dict | None:
    """The section "Beyond the paper: model-free RL" from ``rl_dir/*/curve.csv`` (None if none)."""
    from jaxtp.report import rl_baselines

    curves = rl_baselines.load_rl_curves(rl_dir)
    if not curves:
        return None
    cfg = data.views["stationary"].config
    lqr = {c: float(np.asarray(data.lqr[c].J)) for c in ("stationary", "moving")}
    agent = {r: data.views[r].metrics for r in data.views}
    return rl_baselines.build_section(
        out,
        curves,
        agent,
        cfg.episodes_per_iteration * cfg.episode_steps,
        lqr,
        data.optimum.mean("achieved", 0.0),
        notes,
    )


def _append_section(report: Path, lines) -> None:
    """Append a section's markdown ``lines`` to ``report``, after a blank line."""
    with open(report, "a", encoding="utf-8") as f:
        f.write("\n" + "\n".join(lines) + "\n")


def build_report(
    out: Path,
    views: dict[str, RunView],
    settings: Settings = Settings(),
    preset: str | None = None,
    wall: dict[str, float] | None = None,
    adaptation: AdaptationSettings | str | None = "default",
    rl_dir: Path | None = None,
    rl_notes=(),
) -> dict:
    """Compute, draw and write the report into ``out``; returns the ``results.json`` dict.

    ``adaptation``: the ``AdaptationSettings`` of the section "Beyond the paper: online adaptation"
    (``"default"``: the defaults; None: no section). ``rl_dir``: curves of ``scripts/baselines_rl.py``
    (``rl_dir/*/curve.csv``) for the section "Beyond the paper: model-free RL at the same
    experience". Both sections are appended to ``report.md``."""
    t_start = time.time()
    out = ensure_out_dir(out)
    figs, dat = ensure_out_dir(out / "figures"), ensure_out_dir(out / "data")
    data = compute(views, settings)
    t_fig = time.time()
    entries, csvs = _figures(data, figs, dat)
    data.timings["figures_s"] = time.time() - t_fig
    claims = cl.all_claims(data)
    wall_times = {f"training ({r} targets, {v.final_iteration} iterations)": v.wall_s for r, v in views.items()}
    wall_times.update(wall or {})
    wall_times.update({f"report: {k[:-2].replace('_', ' ')}": v for k, v in data.timings.items()})
    wall_times["report: total"] = time.time() - t_start
    results = {
        "claims": claims,
        "thresholds": cl.THRESHOLDS,
        **results_numbers(data),
        "lqr_state_evolution": data.lqr_states.to_json(),
        "overshoot_pct": data.lqr_states.overshoot_pct,
        "wall_times_s": wall_times,
        "config": {
            "preset": preset,
            "runs": {
                r: {"path": str(v.path), "early_source": v.early_source, **v.config.to_dict()} for r, v in views.items()
            },
            "report_settings": dataclasses.asdict(settings),
        },
        "figures": [
            {**e, "pixels": list(canvas.pixel_size(e["name"])) if e["name"] in canvas.FIGURE_SIZES else None}
            for e in entries
        ],
    }
    generated = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    markdown.write_report(out / "report.md", data, claims, entries, csvs, wall_times, preset, generated)
    if adaptation is not None:
        from jaxtp.report import adaptation as ad
        from jaxtp.report import adaptation_section

        t_ad = time.time()
        settings_ad = adaptation if isinstance(adaptation, ad.AdaptationSettings) else ad.AdaptationSettings()
        lines, numbers = adaptation_section.write_section(out, views["stationary"].path, settings_ad)
        _append_section(out / "report.md", lines)
        results["adaptation"] = numbers
        results["wall_times_s"]["report: adaptation"] = time.time() - t_ad
    from jaxtp.report import rotation_section

    t_rot = time.time()
    lines, results["rotation_analysis"] = rotation_section.write_section(out, views)
    _append_section(out / "report.md", lines)
    results["wall_times_s"]["report: rotation analysis"] = time.time() - t_rot
    rl = _rl_section(out, data, Path(rl_dir), rl_notes) if rl_dir is not None else None
    if rl is not None:
        _append_section(out / "report.md", rl["markdown"])
        results["rl_baselines"] = {
            "rl_dir": str(rl_dir),
            "figure": rl["figure"],
            "data": rl["data"],
            "summary": rl["summary"],
        }
    (out / "results.json").write_text(json.dumps(_finite_or_none(results), indent=2))
    return results
