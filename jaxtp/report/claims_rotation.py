"""The paper's claims about the control rotation γ (the γ graph of its trajectory figure): no
controller reaches the targets beyond about 90°, and the learned models stay close to the LQR
under smaller rotations. Decided per seed like every claim (``jaxtp.report.claims_spread``); the
LQR's sweep is seed-independent.

``reason``: the sentence ``jaxtp.report.claims`` gives for a difference from the paper;
``unreached``: the regimes whose model does not approach the LQR even at γ = 0 (means over seeds).
"""

from __future__ import annotations

import numpy as np

from jaxtp.report.claims_spread import FAILS, HOLDS, Check, Spread, record, spread
from jaxtp.report.data import ReportData

TRACK_RATIO = 1.25  # "close to the LQR under perturbations": mean J ratio over |gamma| <= 60
FAIL_RATIO = 3.0  # "cannot reach the targets": J(gamma) >= 3 x J(0)
FAIL_GAMMAS = (-120.0, 120.0)
BORDER_GAMMAS = (-90.0, 90.0)
OK_GAMMAS = (-60.0, 60.0)
REGIMES = ("stationary", "moving")


def _ratios(data: ReportData, sweep, gammas) -> np.ndarray:
    """``J(gamma) / J(0)`` at ``gammas [K]`` of one condition's sweep ``[..., G, 8]`` -> ``[..., K]``."""
    J = np.asarray(sweep, np.float64).mean(-1)
    J0 = J[..., data.gamma_index(0.0)]
    return np.stack([J[..., data.gamma_index(g)] / J0 for g in gammas], -1)


def _names(labels: list[str]) -> str:
    return ", ".join(label.replace("_", " ") for label in labels)


def _fail_comment(per: dict[str, tuple[float, float]], reason: str, unreached: list[str]) -> str:
    """Why "no controller reaches beyond 90 degrees" fails, from the means ``per``: label -> (at120, at60)."""
    still_reach = [k for k, (a120, _) in per.items() if a120 < FAIL_RATIO]
    fail_early = [k for k, (_, a60) in per.items() if a60 >= FAIL_RATIO]
    parts = []
    if still_reach:
        low = min(per[k][0] for k in still_reach)
        parts.append(f"at ±120° J is only {low:.2f} x its γ = 0 value for {_names(still_reach)}")
    if fail_early:
        lo, hi = min(per[k][1] for k in fail_early), max(per[k][1] for k in fail_early)
        parts.append(f"already at ±60° J is {lo:.1f}-{hi:.1f} x its γ = 0 value for {_names(fail_early)}")
    text = "; ".join(parts) + " (means over seeds). "
    text = text[:1].upper() + text[1:]
    if unreached:
        return text + (
            f"The {' and '.join(unreached)} model{'s do' if len(unreached) > 1 else ' does'} not reach the targets "
            "well even at γ = 0, so the ratio cannot show a breakdown. " + reason
        )
    if any(k.startswith("LQR") for k in fail_early + still_reach):
        return text + "The LQR itself behaves differently from the paper's description here. " + reason
    return text + (
        "The learned models break down at smaller rotations than the paper reports, i.e. they appear "
        "less robust to the rotation than the LQR; " + reason[:1].lower() + reason[1:]
    )


def fail_beyond_90(data: ReportData, reason: str, unreached: list[str]) -> dict:
    curves = [("LQR", data.lqr_sweep[c], c) for c in REGIMES]
    curves += [(f"{r}_model", data.models[r].sweep[r], r) for r in REGIMES]
    m: dict[str, Spread] = {}
    checks, per = [], {}
    for label, sweep, cond in curves:
        at120 = spread(_ratios(data, sweep, FAIL_GAMMAS).min(-1))
        at90 = spread(_ratios(data, sweep, BORDER_GAMMAS).min(-1))
        at60 = spread(_ratios(data, sweep, OK_GAMMAS).max(-1))
        names = [f"{label}_{cond}_min_J(±{g:g})/J(0)" for g in (120, 90)] + [f"{label}_{cond}_max_J(±60)/J(0)"]
        m.update(zip(names, (at120, at90, at60)))
        checks += [Check(names[0], at120, ">=", FAIL_RATIO), Check(names[2], at60, "<", FAIL_RATIO)]
        per[f"{label} ({cond} targets)"] = (at120.mean, at60.mean)
    return record(
        "fail_beyond_90",
        "Neither the LQR nor the learned models reach the targets once |γ| exceeds about 90°",
        "Results text and the γ graph of the trajectory figure",
        m,
        checks,
        f"J(±120°) >= {FAIL_RATIO} x J(0) and J(±60°) < {FAIL_RATIO} x J(0), every controller",
        {
            HOLDS: f"Agrees: at ±120° every J is at least {min(a for a, _ in per.values()):.1f} x its γ = 0 value, "
            f"while at ±60° at most {max(b for _, b in per.values()):.1f} x (means over seeds).",
            FAILS: _fail_comment(per, reason, unreached),
        },
        data.seeds,
    )


def track_lqr(data: ReportData, reason: str) -> dict:
    sel = np.abs(data.gammas) <= 60.0
    m = {}
    for r in REGIMES:
        model = np.asarray(data.models[r].sweep[r], np.float64).mean(-1)[:, sel]  # [S, G']
        ratio = model / np.asarray(data.lqr_sweep[r], np.float64).mean(-1)[sel]
        m[f"mean_ratio_{r}_model_to_LQR"] = spread(ratio.mean(-1))
    worst = max(v.mean for v in m.values())
    return record(
        "track_lqr",
        "The learned models perform close to the LQR under different perturbations",
        "Caption of the trajectory figure (γ graph)",
        m,
        [Check(k, v, "<=", TRACK_RATIO) for k, v in m.items()],
        f"mean over |γ| <= 60° of J_model / J_LQR <= {TRACK_RATIO} (each model on its own targets)",
        {
            HOLDS: f"Agrees: mean J ratio to the LQR over |γ| <= 60° is at most {worst:.2f} (means over seeds).",
            FAILS: f"The learned models' J is on average up to {worst:.2f} x the LQR's over |γ| <= 60° (means over "
            "seeds). " + reason,
        },
        data.seeds,
    )
