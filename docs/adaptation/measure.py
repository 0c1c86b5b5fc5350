#!/usr/bin/env python
"""Measure issue 13's targets on a trained run: every agent on many perturbations at once (one
compiled program per agent, vmapped over perturbations and seeds). Writes into --out:
``measure.json`` ({label: adapt.json object}), ``blocks.csv``, ``adaptation_curves.png``,
``map_error.png`` and ``summary.md`` (the targets table).

    python docs/adaptation/measure.py --run /work/runs/quick8-stationary --seeds 5 --out docs/adaptation
    python docs/adaptation/measure.py --run R --agents residual,plan,none,lqr --gammas 0,90,180 --maps none \
        --blocks 2 --washout 0 --reexposure 0 --tag planning
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from jaxtp.adapt import experiment as ex
from jaxtp.adapt.protocol import Schedule
from jaxtp.report import adaptation as ad
from jaxtp.run.reader import load_run

GAMMAS = (-135.0, -90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0, 135.0, 180.0)
MAPS = {  # (gamma, A): maps beyond rotations
    "mirror x": (0.0, ((-1.0, 0.0), (0.0, 1.0))),
    "swap axes": (0.0, ((0.0, 1.0), (1.0, 0.0))),
    "gain 0.5 + shear": (0.0, ((0.5, 0.3), (0.0, 0.5))),
    "rotation 120 x 1.5": (120.0, ((1.5, 0.0), (0.0, 1.5))),
    "rotation -45 + shear": (-45.0, ((1.0, 0.5), (0.0, 1.0))),
}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--agents", default="map,none,oracle,lqr,adaptive_lqr")
    p.add_argument("--gammas", default=",".join(f"{g:g}" for g in GAMMAS))
    p.add_argument("--maps", default="all")
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--washout", type=int, default=2)
    p.add_argument("--reexposure", type=int, default=2)
    p.add_argument("--tag", default="measure")
    p.add_argument("--out", default="docs/adaptation")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    perts = {f"γ = {float(g):g}°": ex.Perturbation(float(g)) for g in a.gammas.split(",")}
    if a.maps == "all":
        perts.update({k: ex.Perturbation(g, m) for k, (g, m) in MAPS.items()})
    run = load_run(a.run)
    plan = ex.seed_plan(run, a.seeds)
    schedule = Schedule(1, a.blocks, a.washout, a.reexposure).validate(run.config.episode_steps)
    t = time.time()
    results = ex.run_agents(
        run,
        a.agents.split(","),
        list(perts.values()),
        schedule,
        plan,
        log=lambda m: print(m, file=sys.stderr, flush=True),
    )
    payloads = {k: ex.to_json(results, i, pt, schedule, plan, a.run) for i, (k, pt) in enumerate(perts.items())}
    for pl in payloads.values():
        pl["seeds"]["noise_seed"] = 0
    (out / f"{a.tag}.json").write_text(json.dumps(payloads, indent=1))
    ad.write_blocks_csv(out / f"{a.tag}_blocks.csv", payloads)
    ad.plot_curves(out / f"{a.tag}_curves.png", payloads)
    ad.plot_map_error(out / f"{a.tag}_map_error.png", payloads)
    rotations = {pt.gamma: payloads[k] for k, pt in perts.items() if np.allclose(pt.action_map, np.eye(2))}
    if len(rotations) > 1:
        ad.plot_after_vs_gamma(out / f"{a.tag}_gamma.png", rotations)
    adapter = next((n for n in ("map", "residual") if n in results), None)
    if adapter is not None:
        from jaxtp import evaluate as ev
        from jaxtp.envs import targets as tg

        phases = np.asarray(schedule.phases)
        first, last = np.flatnonzero(phases == "exposure")[[0, -1]]
        panels = {}
        for i, (k, pt) in enumerate(perts.items()):
            if pt.gamma in (90.0, 135.0, 180.0) and np.allclose(pt.action_map, np.eye(2)):
                pos = np.asarray(results[adapter].blocks.pos[i, 0])
                panels[f"{adapter}, {k}, exposure block 1"] = pos[first]
                panels[f"{adapter}, {k}, exposure block {last - first + 1}"] = pos[last]
        if panels:
            targets = np.asarray(tg.target_at(tg.eval_targets(False, ev.N_TARGETS), 0, 0.02))[:, :2]
            ad.plot_trajectories(out / f"{a.tag}_trajectories.png", panels, targets)
    lines = [f"# {a.tag}: {a.run}, {plan.count} {plan.kind} seeds, schedule {schedule}, {time.time() - t:.0f} s", ""]
    agents = a.agents.split(",")
    lines.append(
        "| perturbation | J0 | "
        + " | ".join(f"{n} first/J0 | {n} worst later/J0" for n in agents)
        + " | map err @50 | map err @200 |"
    )
    lines.append("|---" * (2 + 2 * len(agents) + 2) + "|")
    for k, pl in payloads.items():
        cells = []
        for n in agents:
            e = pl["agents"][n]
            later = [b["J"] for ph in ("exposure", "reexposure") for b in e[ph]][1:]
            cells += [f"{e['exposure'][0]['J'] / pl['J0']:.3f}", f"{max(later) / pl['J0']:.3f}" if later else "–"]
        me = pl["map_error"]
        lines.append(
            f"| {k} | {pl['J0']:.4f} | "
            + " | ".join(cells)
            + (f" | {me[49]:.3f} | {me[-1]:.3f} |" if me else " | – | – |")
        )
    (out / f"{a.tag}_summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
