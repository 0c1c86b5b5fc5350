"""The paper's claims set beside our numbers. Each claim is decided from the measured numbers
with a stated threshold, and its wording (agreement or difference, with a cautious reason)
is generated from those numbers too, never written in advance.

A claim is ``{"id", "claim", "paper", "measured": {name: float}, "holds": bool, "criterion",
"comment"}``.
"""

from __future__ import annotations

import numpy as np

from jaxtp.config import TrainConfig
from jaxtp.report.data import ReportData

APPROACH_RATIO = 1.25  # "approaches the LQR": J_policy <= 1.25 * J_LQR
TRACK_RATIO = 1.25  # "close to the LQR under perturbations": mean J ratio over |gamma| <= 60
DIVERGE_RATIO = 2.0  # "predictions diverge": AR MSE at 60 deg >= 2 x AR MSE at 0 deg
FAIL_RATIO = 3.0  # "cannot reach the targets": J(gamma) >= 3 x J(0)
OVERSHOOT_PCT = 5.0  # "minimal overshoot": at most 5 % of the distance travelled
EASIER_MARGIN = 0.05  # "stationary is easier": its number at least 5 % below the moving one
FAIL_GAMMAS = (-120.0, 120.0)
BORDER_GAMMAS = (-90.0, 90.0)
OK_GAMMAS = (-60.0, 60.0)
REGIMES = ("stationary", "moving")

# Training-budget fields compared against the paper's Table 3 when explaining a difference.
_BUDGET = (
    "iterations",
    "episodes_per_iteration",
    "transition_hidden",
    "policy_hidden",
    "transition_batches",
    "transition_batch_size",
    "policy_batches",
    "policy_batch_size",
)


def tail_mean(rows: list[dict], column: str, fraction: float) -> float:
    """Mean of ``column`` over the last ``fraction`` of the iterations (at least one)."""
    rows = sorted(rows, key=lambda r: r["iteration"])
    k = max(1, int(round(fraction * len(rows))))
    return float(np.mean([float(r[column]) for r in rows[-k:]]))


def budget_gap(cfg: TrainConfig) -> str:
    """How this run's training budget differs from the paper's Table 3 ("" when it does not)."""
    paper = TrainConfig()
    diffs = [
        f"{f} {getattr(cfg, f)} (paper {getattr(paper, f)})" for f in _BUDGET if getattr(cfg, f) != getattr(paper, f)
    ]
    return "; ".join(diffs)


def _reason(data: ReportData) -> str:
    if budget_gap(data.views["stationary"].config):
        return (
            "our runs use a smaller training budget than the paper (see 'Training budget' below), which may "
            "explain the difference; only a run with the `paper` preset can tell."
        )
    return (
        "our runs use the paper's budget, so the difference may come from choices the paper leaves open "
        "(DEVELOPERS.md) or from seed-to-seed variation (one seed per regime here)."
    )


def _reason_sentence(data: ReportData) -> str:
    """``_reason`` as a sentence of its own."""
    text = _reason(data)
    return text[:1].upper() + text[1:]


def _easier(a: float, b: float) -> bool:
    """``a`` clearly below ``b`` (by at least ``EASIER_MARGIN`` of ``b``)."""
    return a < (1.0 - EASIER_MARGIN) * b


def _J(result) -> float:
    return float(np.asarray(result.J))


def _claim(cid, claim, paper, measured, holds, criterion, comment) -> dict:
    measured = {k: float(v) for k, v in measured.items()}
    return {
        "id": cid,
        "claim": claim,
        "paper": paper,
        "measured": measured,
        "holds": bool(holds),
        "criterion": criterion,
        "comment": comment,
    }


def approaches_lqr(data: ReportData, cond: str) -> dict:
    J = _J(data.models[cond].final[cond])
    lqr = _J(data.lqr[cond])
    ratio = J / lqr
    lb, ach = data.optimum.mean("lower_bound", 0.0)[cond], data.optimum.mean("achieved", 0.0)[cond]
    holds = ratio <= APPROACH_RATIO
    if holds and ratio < 1.0:
        comment = (
            f"Approaches it, but unlike the paper's 'never reaches' our policy scores below the LQR "
            f"(ratio {ratio:.2f}). That is possible: the LQR minimizes a quadratic cost of the "
            f"unclipped continuous-time model, not J, and the open-loop optimum of J lies between "
            f"{lb:.4f} (certified lower bound) and {ach:.4f} (achieved)."
        )
    elif holds:
        comment = f"Agrees with the paper: the final J is {ratio:.2f} x the LQR's, above it but close."
    else:
        comment = f"Our final policy's J is {ratio:.2f} x the LQR's, not close to it. " + _reason_sentence(data)
    return _claim(
        f"approaches_lqr_{cond}",
        f"The policy approaches (but does not reach) the LQR on {cond} targets",
        "Fig. 'Model performance improves during learning': J close to the LQR's dotted line",
        {
            "J_policy": J,
            "J_LQR": lqr,
            "ratio_policy_to_LQR": ratio,
            "J_optimum_certified_bound": lb,
            "J_optimum_achieved": ach,
            "J_policy_early": _J(data.models[cond].early[cond]),
        },
        holds,
        f"J_policy / J_LQR <= {APPROACH_RATIO}",
        comment,
    )


def stationary_lower_mse(data: ReportData) -> dict:
    frac = data.settings.tail_fraction
    m = {
        f"{col}_{r}": tail_mean(data.views[r].metrics, f"pred_mse_{col}", frac)
        for col in ("1step", "ar")
        for r in REGIMES
    }
    lower_1 = _easier(m["1step_stationary"], m["1step_moving"])
    lower_ar = _easier(m["ar_stationary"], m["ar_moving"])
    holds = lower_1 and lower_ar
    if holds:
        comment = (
            f"Agrees: one-step MSE {m['1step_stationary']:.3g} vs {m['1step_moving']:.3g}, "
            f"AR MSE {m['ar_stationary']:.3g} vs {m['ar_moving']:.3g} (stationary vs moving)."
        )
    else:
        which = "neither" if not (lower_1 or lower_ar) else ("only the one-step" if lower_1 else "only the AR")
        comment = (
            f"For {which} MSE is the stationary-trained model clearly (by {EASIER_MARGIN:.0%}) lower: "
            f"one-step {m['1step_stationary']:.3g} vs {m['1step_moving']:.3g}, AR {m['ar_stationary']:.3g} "
            f"vs {m['ar_moving']:.3g} (stationary vs moving). Both are measured on the same 16 "
            f"evaluation episode kinds played by each model's own policy, one seed each, so small "
            f"differences may be noise. " + _reason_sentence(data)
        )
    return _claim(
        "stationary_lower_mse",
        "Stationary targets are easier: lower transition prediction MSE",
        "Results text and Fig. 'Model performance...': lower predicted-state MSE for stationary targets",
        m,
        holds,
        f"mean MSE of the last {frac:.0%} of iterations at least {EASIER_MARGIN:.0%} lower for the "
        "stationary-trained model (one-step and AR)",
        comment,
    )


def stationary_better_J(data: ReportData) -> dict:
    Js = _J(data.models["stationary"].final["stationary"])
    Jm = _J(data.models["moving"].final["moving"])
    rs, rm = Js / _J(data.lqr["stationary"]), Jm / _J(data.lqr["moving"])
    holds = _easier(Js, Jm)
    comment = (
        f"Agrees: J {Js:.3f} (stationary model, stationary targets) < {Jm:.3f} (moving model, moving targets)."
        if holds
        else f"J {Js:.3f} (stationary) is not clearly (by {EASIER_MARGIN:.0%}) below {Jm:.3f} "
        "(moving). " + _reason_sentence(data)
    )
    comment += f" Relative to the LQR the ratios are {rs:.2f} and {rm:.2f}."
    return _claim(
        "stationary_better_J",
        "Stationary targets are easier: better task performance J",
        "Results text: 'a higher evaluation task performance' for stationary targets",
        {
            "J_stationary_model_on_stationary": Js,
            "J_moving_model_on_moving": Jm,
            "ratio_to_LQR_stationary": rs,
            "ratio_to_LQR_moving": rm,
        },
        holds,
        f"J of the stationary-trained model on stationary targets at least {EASIER_MARGIN:.0%} below J of "
        "the moving-trained one on moving targets",
        comment,
    )


def predictions_diverge(data: ReportData) -> dict:
    g = data.settings.perturb_gamma
    m = {}
    for r in REGIMES:
        a0, a60 = data.models[r].ar_final.mse_ar, data.models[r].ar_perturbed.mse_ar
        m[f"ar_mse_gamma0_{r}_model"] = a0
        m[f"ar_mse_gamma{g:g}_{r}_model"] = a60
        m[f"ratio_{r}_model"] = a60 / a0
    ratios = [m[f"ratio_{r}_model"] for r in REGIMES]
    holds = min(ratios) >= DIVERGE_RATIO
    if holds:
        comment = f"Agrees: the AR MSE grows {min(ratios):.1f}-{max(ratios):.1f} x under γ = {g:g}°."
    else:
        comment = f"The AR MSE under γ = {g:g}° is only {min(ratios):.2f} x that at 0° for at least one model. "
        if min(m[f"ar_mse_gamma0_{r}_model"] for r in REGIMES) > 1e-3:
            comment += "The predictions are already poor at γ = 0 (AR MSE above 1e-3), so the rotation adds little. "
        comment += _reason_sentence(data)
    return _claim(
        "predictions_diverge",
        f"Transition predictions diverge from the true states under γ = {g:g}°",
        "Fig. 'Auto-regressive transition model predictions' (right panel)",
        m,
        holds,
        f"AR MSE at γ = {g:g}° >= {DIVERGE_RATIO} x AR MSE at γ = 0 (both models)",
        comment,
    )


def _ratios(data: ReportData, sweep: dict, cond: str, gammas) -> list[float]:
    J0 = float(np.mean(sweep[cond][data.gamma_index(0.0)]))
    return [float(np.mean(sweep[cond][data.gamma_index(g)])) / J0 for g in gammas]


def _names(labels: list[str]) -> str:
    return ", ".join(label.replace("_", " ") for label in labels)


def fail_beyond_90(data: ReportData) -> dict:
    curves = [("LQR", data.lqr_sweep, c) for c in REGIMES] + [(f"{r}_model", data.models[r].sweep, r) for r in REGIMES]
    m, per = {}, {}
    for label, sweep, cond in curves:
        at120 = min(_ratios(data, sweep, cond, FAIL_GAMMAS))
        at90 = min(_ratios(data, sweep, cond, BORDER_GAMMAS))
        at60 = max(_ratios(data, sweep, cond, OK_GAMMAS))
        m[f"{label}_{cond}_min_J(±120)/J(0)"] = at120
        m[f"{label}_{cond}_min_J(±90)/J(0)"] = at90
        m[f"{label}_{cond}_max_J(±60)/J(0)"] = at60
        per[f"{label} ({cond} targets)"] = (at120, at60)
    still_reach = [k for k, (a120, _) in per.items() if a120 < FAIL_RATIO]
    fail_early = [k for k, (_, a60) in per.items() if a60 >= FAIL_RATIO]
    fail = [a for a, _ in per.values()]
    ok = [b for _, b in per.values()]
    holds = not still_reach and not fail_early
    if holds:
        comment = (
            f"Agrees: at ±120° every J is at least {min(fail):.1f} x its γ = 0 value, while at ±60° "
            f"at most {max(ok):.1f} x."
        )
    else:
        parts = []
        if still_reach:
            parts.append(
                f"at ±120° J is only {min(per[k][0] for k in still_reach):.2f} x its γ = 0 value for "
                f"{_names(still_reach)}"
            )
        if fail_early:
            parts.append(
                f"already at ±60° J is {min(per[k][1] for k in fail_early):.1f}-"
                f"{max(per[k][1] for k in fail_early):.1f} x its γ = 0 value for {_names(fail_early)}"
            )
        text = "; ".join(parts)
        comment = text[:1].upper() + text[1:] + ". "
        bad = [r for r in REGIMES if _J(data.models[r].final[r]) > APPROACH_RATIO * _J(data.lqr[r])]
        if bad:
            comment += (
                f"The {' and '.join(bad)} model{'s do' if len(bad) > 1 else ' does'} not reach the targets "
                "well even at γ = 0, so the ratio cannot show a breakdown. " + _reason_sentence(data)
            )
        elif any(k.startswith("LQR") for k in fail_early + still_reach):
            comment += "The LQR itself behaves differently from the paper's description here. " + _reason_sentence(data)
        else:
            comment += (
                "The learned models break down at smaller rotations than the paper reports, i.e. they appear "
                "less robust to the rotation than the LQR; " + _reason(data)
            )
    return _claim(
        "fail_beyond_90",
        "Neither the LQR nor the learned models reach the targets once |γ| exceeds about 90°",
        "Results text and the γ graph of the trajectory figure",
        m,
        holds,
        f"J(±120°) >= {FAIL_RATIO} x J(0) and J(±60°) < {FAIL_RATIO} x J(0), every controller",
        comment,
    )


def track_lqr(data: ReportData) -> dict:
    sel = np.abs(data.gammas) <= 60.0
    m = {}
    for r in REGIMES:
        ratio = data.models[r].sweep[r].mean(-1)[sel] / data.lqr_sweep[r].mean(-1)[sel]
        m[f"mean_ratio_{r}_model_to_LQR"] = float(np.mean(ratio))
    worst = max(m.values())
    holds = worst <= TRACK_RATIO
    comment = (
        f"Agrees: mean J ratio to the LQR over |γ| <= 60° is at most {worst:.2f}."
        if holds
        else f"The learned models' J is on average up to {worst:.2f} x the LQR's over |γ| <= 60°. "
        + _reason_sentence(data)
    )
    return _claim(
        "track_lqr",
        "The learned models perform close to the LQR under different perturbations",
        "Caption of the trajectory figure (γ graph)",
        m,
        holds,
        f"mean over |γ| <= 60° of J_model / J_LQR <= {TRACK_RATIO} (each model on its own targets)",
        comment,
    )


def lqr_overshoot(data: ReportData) -> dict:
    s = data.lqr_states
    holds = s.overshoot_pct <= OVERSHOOT_PCT
    if holds and s.overshoot == 0.0:
        comment = (
            "Agrees in spirit: we measure no overshoot at all (the paper says 'minimal'); the noise-free "
            "LQR approaches the target from one side."
        )
        if s.peak_speed >= 0.999 * s.v_max:
            comment += f" As in the paper's figure, the speed first saturates at v_max = {s.v_max:g}."
    elif holds:
        comment = f"Agrees: {s.overshoot_pct:.2f}% of the distance ({s.overshoot:.3g} units)."
    else:
        comment = f"The LQR overshoots by {s.overshoot_pct:.1f}% of the distance, more than 'minimal'."
    return _claim(
        "lqr_overshoot",
        "The LQR shows only minimal overshoot at the target",
        "Appendix figure 'State dynamics under LQR control'",
        {"overshoot_pct": s.overshoot_pct, "overshoot_units": s.overshoot, "final_distance": s.final_distance},
        holds,
        f"overshoot <= {OVERSHOOT_PCT}% of the distance travelled",
        comment,
    )


def all_claims(data: ReportData) -> list[dict]:
    return [
        approaches_lqr(data, "stationary"),
        approaches_lqr(data, "moving"),
        stationary_lower_mse(data),
        stationary_better_J(data),
        predictions_diverge(data),
        fail_beyond_90(data),
        track_lqr(data),
        lqr_overshoot(data),
    ]


THRESHOLDS = {
    "approach_ratio": APPROACH_RATIO,
    "track_ratio": TRACK_RATIO,
    "diverge_ratio": DIVERGE_RATIO,
    "fail_ratio": FAIL_RATIO,
    "overshoot_pct": OVERSHOOT_PCT,
    "easier_margin": EASIER_MARGIN,
}
