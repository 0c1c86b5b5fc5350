"""Computing and writing the report section "Beyond the paper: online adaptation" (figures,
CSV, markdown lines and the numbers for ``results.json``) from the stationary run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jaxtp.report import adaptation as ad

TITLE = "Beyond the paper: online adaptation"


def compute(run_path, settings: ad.AdaptationSettings):
    """``(payloads {gamma: adapt.json object}, results {agent: ProtocolOut}, schedule)``."""
    from jaxtp.adapt import experiment as ex
    from jaxtp.adapt.protocol import Schedule
    from jaxtp.run.reader import load_run

    run = load_run(run_path)
    schedule = Schedule(1, settings.exposure, settings.washout, settings.reexposure).validate(run.config.episode_steps)
    plan = ex.seed_plan(run, min(settings.seeds, run.seeds) if run.seeds > 1 else settings.seeds)
    perts = [ex.Perturbation(float(g)) for g in settings.gammas]
    names = list(settings.adapters) + list(ex.BASELINES)
    results = ex.run_agents(run, names, perts, schedule, plan)
    payloads = {}
    for i, p in enumerate(perts):
        payloads[p.gamma] = ex.to_json(results, i, p, schedule, plan, run_path)
    return payloads, results, schedule


def _target_lines(payloads: dict, adapter: str) -> list[str]:
    lines = [
        "| γ | J0 | first exposure / J0 (≤ 1.5) | worst later block / J0 (≤ 1.1) | map error after 50 steps (≤ 5 %) |",
        "|---|---|---|---|---|",
    ]
    for g, pl in sorted(payloads.items()):
        e = pl["agents"][adapter]
        J0 = pl["J0"]
        later = [b["J"] for ph in ("exposure", "reexposure") for b in e[ph]][1:]
        worst = max(later) / J0 if later else float("nan")
        me = pl["map_error"][49] if len(pl["map_error"]) >= 50 else float("nan")
        lines.append(f"| {g:g}° | {J0:.4f} | {e['exposure'][0]['J'] / J0:.3f} | {worst:.3f} | {100 * me:.1f} % |")
    return lines


def _block_table(pl: dict) -> list[str]:
    agents = list(pl["agents"])
    labels = ad.block_series(pl, agents[0])[0]
    lines = ["| agent | " + " | ".join(labels) + " | switch |", "|---" * (len(labels) + 2) + "|"]
    for a in agents:
        m = ad.block_series(pl, a)[1]
        lines.append(f"| {a} | " + " | ".join(f"{v:.3f}" for v in m) + f" | {pl['agents'][a]['switch']['J']:.3f} |")
    return lines


def write_section(out: Path, run_path, settings: ad.AdaptationSettings = ad.AdaptationSettings()):
    """Figures into ``out/figures``, data into ``out/data``; returns ``(markdown lines, json)``."""
    from jaxtp import evaluate as ev
    from jaxtp.envs import targets as tg

    payloads, results, schedule = compute(run_path, settings)
    figs, dat = Path(out) / "figures", Path(out) / "data"
    adapter = settings.adapters[0]
    labelled = {f"γ = {g:g}°": pl for g, pl in sorted(payloads.items())}
    ad.plot_curves(figs / "adaptation_curves.png", labelled)
    ad.write_blocks_csv(dat / "adaptation_blocks.csv", labelled)
    ad.plot_after_vs_gamma(figs / "adaptation_gamma.png", payloads)
    ad.plot_map_error(figs / "adaptation_map_error.png", labelled)
    (dat / "adaptation.json").write_text(json.dumps({f"{g:g}": pl for g, pl in payloads.items()}))
    phases = np.asarray(schedule.phases)
    first, last = np.flatnonzero(phases == "exposure")[[0, -1]]
    panels = {}
    gammas = list(payloads)
    for g in settings.trajectory_gammas:
        if g in payloads:
            pos = np.asarray(results[adapter].blocks.pos[gammas.index(g), 0])  # seed 0: [B, 8, T+1, 2]
            panels[f"{adapter}, γ = {g:g}°, exposure block 1"] = pos[first]
            panels[f"{adapter}, γ = {g:g}°, exposure block {last - first + 1}"] = pos[last]
    targets = np.asarray(tg.target_at(tg.eval_targets(False, ev.N_TARGETS), 0, 0.02))[:, :2]
    if panels:
        ad.plot_trajectories(figs / "adaptation_trajectories.png", panels, targets)
    seeds = next(iter(payloads.values()))["seeds"]
    lines = [
        f"## {TITLE}",
        "",
        "Not in the paper (its future work). The stationary run's agent plays a visuomotor-adaptation protocol "
        f"(`scripts/adapt.py`): a baseline block at γ = 0, {settings.exposure} exposure blocks under the "
        f"rotation, {settings.washout} washout blocks without it (the adapter keeps running), "
        f"{settings.reexposure} re-exposure blocks; a block is the 8-target task played in sequence, the "
        "adapter's state carrying over. Adapter `map`: π acting through the inverse of the action map Â "
        "estimated every step from υ's prediction errors (recursive Gauss–Newton with forgetting, "
        "`jaxtp/adapt/estimator.py`). Baselines on the same episodes: `none` (the paper's agent), `oracle` (π "
        "through the known inverse map), `lqr`, `adaptive_lqr` (the same estimator reading the run's υ, the LQR "
        f"acting through Â⁻¹). Seeds: {seeds['count']} {seeds['kind']} seeds; spread = std over seeds. "
        "The targets in the table are ours (issue 13).",
        "",
        "![adaptation curves](figures/adaptation_curves.png)",
        "",
        "![J against gamma after adaptation](figures/adaptation_gamma.png)",
        "",
        "`none` is the paper's (non-adaptive) robustness curve, on the same episodes.",
        "",
    ]
    if panels:
        lines += ["![trajectories](figures/adaptation_trajectories.png)", ""]
    lines += [
        "![map error](figures/adaptation_map_error.png)",
        "",
        f"Targets for `{adapter}`:",
        "",
        *_target_lines(payloads, adapter),
        "",
        "Aftereffects (first washout J / J0) and savings (first exposure J − first re-exposure J):",
        "",
        "| γ | agent | first exposure | last exposure | aftereffect | savings |",
        "|---|---|---|---|---|---|",
    ]
    for g, pl in sorted(payloads.items()):
        for a in pl["agents"]:
            s = ad.aftereffects(pl, a)
            fmt = lambda v: "–" if v is None else f"{v:.3f}"  # noqa: E731
            lines.append(
                f"| {g:g}° | {a} | {s['first_exposure']:.3f} | {s['last_exposure']:.3f} | "
                f"{fmt(s['aftereffect_ratio'])} | {fmt(s['savings'])} |"
            )
    for g in (90.0, 180.0):
        if g in payloads:
            lines += [
                "",
                f"J per block at γ = {g:g}° (B baseline, E exposure, W washout, R re-exposure):",
                "",
                *_block_table(payloads[g]),
            ]
    lines += ["", "Data: `data/adaptation_blocks.csv`, `data/adaptation.json`.", ""]
    return lines, {f"{g:g}": pl for g, pl in payloads.items()}
