"""The paper's claims set beside our numbers. Each claim is decided from the measured numbers of
every seed with a stated threshold (``jaxtp.report.claims_spread``: mean and min-max over seeds,
verdict ``holds`` / ``mixed`` / ``does not hold``), and its wording (agreement or difference, with
a cautious reason) is generated from those numbers too, never written in advance.

A claim is ``{"id", "claim", "paper", "measured": {name: {"mean", "min", "max", "per_seed"}},
"verdict", "holds": verdict == "holds", "criterion", "comment", "seeds"}``.
"""

from __future__ import annotations

import numpy as np

from jaxtp.config import TrainConfig
from jaxtp.report.claims_rotation import FAIL_RATIO, REGIMES, TRACK_RATIO, fail_beyond_90, track_lqr
from jaxtp.report.claims_spread import FAILS, HOLDS, Check, Spread, record, spread
from jaxtp.report.data import ReportData

APPROACH_RATIO = 1.25  # "approaches the LQR": J_policy <= 1.25 * J_LQR
DIVERGE_RATIO = 2.0  # "predictions diverge": AR MSE at 60 deg >= 2 x AR MSE at 0 deg
OVERSHOOT_PCT = 5.0  # "minimal overshoot": at most 5 % of the distance travelled
EASIER_MARGIN = 0.05  # "stationary is easier": its number at least 5 % below the moving one
EASIER = 1.0 - EASIER_MARGIN  # "a clearly below b": a / b < EASIER (seed pair by seed pair)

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


def tail_mean(rows: list[dict], column: str, fraction: float) -> np.ndarray:
    """``[S]``: per seed (rows' ``seed``, ascending), the mean of ``column`` over the last
    ``fraction`` of the iterations (at least one)."""
    seeds = sorted({int(r.get("seed", 0)) for r in rows})
    out = []
    for s in seeds:
        mine = sorted((r for r in rows if int(r.get("seed", 0)) == s), key=lambda r: r["iteration"])
        k = max(1, int(round(fraction * len(mine))))
        out.append(float(np.mean([float(r[column]) for r in mine[-k:]])))
    return np.asarray(out)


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
        f"(DEVELOPERS.md) or from seed-to-seed variation ({len(data.seeds)} seeds per regime here)."
    )


def _reason_sentence(data: ReportData) -> str:
    """``_reason`` as a sentence of its own."""
    text = _reason(data)
    return text[:1].upper() + text[1:]


def _J(result) -> np.ndarray:
    """``[S]`` (or ``[]`` for a seed-independent result): mean J over the 8 targets."""
    return np.asarray(result.J, np.float64)


def _f2(x: float) -> str:
    return f"{x:.2f}"


def approaches_lqr(data: ReportData, cond: str) -> dict:
    J = spread(_J(data.models[cond].final[cond]))
    lqr = float(_J(data.lqr[cond]))
    ratio = spread(J.per_seed / lqr)
    lb, ach = data.optimum.mean("lower_bound", 0.0)[cond], data.optimum.mean("achieved", 0.0)[cond]
    if ratio.hi < 1.0:
        agree = (
            f"Approaches it, but unlike the paper's 'never reaches' our policy scores below the LQR "
            f"(ratio {ratio.text(_f2)}). That is possible: the LQR minimizes a quadratic cost of the "
            f"unclipped continuous-time model, not J, and the open-loop optimum of J lies between "
            f"{lb:.4f} (certified lower bound) and {ach:.4f} (achieved)."
        )
    else:
        agree = f"Agrees with the paper: the final J is {ratio.text(_f2)} x the LQR's, close to it."
    return record(
        f"approaches_lqr_{cond}",
        f"The policy approaches (but does not reach) the LQR on {cond} targets",
        "Fig. 'Model performance improves during learning': J close to the LQR's dotted line",
        {
            "J_policy": J,
            "J_LQR": spread(lqr),
            "ratio_policy_to_LQR": ratio,
            "J_optimum_certified_bound": spread(lb),
            "J_optimum_achieved": spread(ach),
            "J_policy_early": spread(_J(data.models[cond].early[cond])),
        },
        [Check("ratio_policy_to_LQR", ratio, "<=", APPROACH_RATIO)],
        f"J_policy / J_LQR <= {APPROACH_RATIO}",
        {
            HOLDS: agree,
            FAILS: f"Our final policy's J is {ratio.text(_f2)} x the LQR's, not close to it. " + _reason_sentence(data),
        },
        data.seeds,
    )


def stationary_lower_mse(data: ReportData) -> dict:
    frac = data.settings.tail_fraction
    m = {
        f"{col}_{r}": spread(tail_mean(data.views[r].metrics, f"pred_mse_{col}", frac))
        for col in ("1step", "ar")
        for r in REGIMES
    }
    ratio = {col: spread(m[f"{col}_stationary"].per_seed / m[f"{col}_moving"].per_seed) for col in ("1step", "ar")}
    lower_1, lower_ar = ratio["1step"].mean < EASIER, ratio["ar"].mean < EASIER
    numbers = (
        f"one-step {m['1step_stationary'].text()} vs {m['1step_moving'].text()}, AR {m['ar_stationary'].text()} "
        f"vs {m['ar_moving'].text()} (stationary vs moving; per seed pair the ratios are {ratio['1step'].text(_f2)} "
        f"and {ratio['ar'].text(_f2)})"
    )
    which = "neither" if not (lower_1 or lower_ar) else ("only the one-step" if lower_1 else "only the AR")
    return record(
        "stationary_lower_mse",
        "Stationary targets are easier: lower transition prediction MSE",
        "Results text and Fig. 'Model performance...': lower predicted-state MSE for stationary targets",
        {**m, **{f"ratio_{col}_stationary_to_moving": v for col, v in ratio.items()}},
        [Check(f"ratio_{col}_stationary_to_moving", v, "<", EASIER) for col, v in ratio.items()],
        f"mean MSE of the last {frac:.0%} of iterations at least {EASIER_MARGIN:.0%} lower for the "
        "stationary-trained model than for the moving-trained one of the same seed (one-step and AR)",
        {
            HOLDS: f"Agrees: {numbers}.",
            FAILS: f"For {which} MSE is the stationary-trained model clearly (by {EASIER_MARGIN:.0%}) lower: "
            f"{numbers}. Both are measured on the same 16 evaluation episode kinds played by each model's own "
            "policy, so small differences may be noise. " + _reason_sentence(data),
        },
        data.seeds,
    )


def stationary_better_J(data: ReportData) -> dict:
    Js = spread(_J(data.models["stationary"].final["stationary"]))
    Jm = spread(_J(data.models["moving"].final["moving"]))
    pair = spread(Js.per_seed / Jm.per_seed)
    rs = spread(Js.per_seed / float(_J(data.lqr["stationary"])))
    rm = spread(Jm.per_seed / float(_J(data.lqr["moving"])))
    tail = f" Relative to the LQR the ratios are {rs.text(_f2)} and {rm.text(_f2)}."
    return record(
        "stationary_better_J",
        "Stationary targets are easier: better task performance J",
        "Results text: 'a higher evaluation task performance' for stationary targets",
        {
            "J_stationary_model_on_stationary": Js,
            "J_moving_model_on_moving": Jm,
            "ratio_stationary_to_moving": pair,
            "ratio_to_LQR_stationary": rs,
            "ratio_to_LQR_moving": rm,
        },
        [Check("ratio_stationary_to_moving", pair, "<", EASIER)],
        f"J of the stationary-trained model on stationary targets at least {EASIER_MARGIN:.0%} below J of "
        "the moving-trained one (same seed) on moving targets",
        {
            HOLDS: f"Agrees: J {Js.text()} (stationary model, stationary targets) < {Jm.text()} (moving model, "
            f"moving targets); per seed pair the ratio is {pair.text(_f2)}." + tail,
            FAILS: f"J {Js.text()} (stationary) is not clearly (by {EASIER_MARGIN:.0%}) below {Jm.text()} (moving); "
            f"per seed pair the ratio is {pair.text(_f2)}. " + _reason_sentence(data) + tail,
        },
        data.seeds,
    )


def predictions_diverge(data: ReportData) -> dict:
    g = data.settings.perturb_gamma
    m: dict[str, Spread] = {}
    for r in REGIMES:
        a0, a60 = data.models[r].ar_final.mse_ar, data.models[r].ar_perturbed.mse_ar  # [S]
        m[f"ar_mse_gamma0_{r}_model"] = spread(a0)
        m[f"ar_mse_gamma{g:g}_{r}_model"] = spread(a60)
        m[f"ratio_{r}_model"] = spread(np.asarray(a60) / np.asarray(a0))
    grows = " and ".join(f"{m[f'ratio_{r}_model'].text(lambda x: f'{x:.1f}')} x ({r} model)" for r in REGIMES)
    fails = f"The AR MSE under γ = {g:g}° is only {min(m[f'ratio_{r}_model'].mean for r in REGIMES):.2f} x that at 0° "
    fails += "for at least one model (means over seeds). "
    if min(m[f"ar_mse_gamma0_{r}_model"].mean for r in REGIMES) > 1e-3:
        fails += "The predictions are already poor at γ = 0 (AR MSE above 1e-3), so the rotation adds little. "
    return record(
        "predictions_diverge",
        f"Transition predictions diverge from the true states under γ = {g:g}°",
        "Fig. 'Auto-regressive transition model predictions' (right panel)",
        m,
        [Check(f"ratio_{r}_model", m[f"ratio_{r}_model"], ">=", DIVERGE_RATIO) for r in REGIMES],
        f"AR MSE at γ = {g:g}° >= {DIVERGE_RATIO} x AR MSE at γ = 0 (both models)",
        {HOLDS: f"Agrees: the AR MSE grows {grows} under γ = {g:g}°.", FAILS: fails + _reason_sentence(data)},
        data.seeds,
    )


def lqr_overshoot(data: ReportData) -> dict:
    s = data.lqr_states
    pct = spread(s.overshoot_pct)
    if s.overshoot == 0.0:
        agree = (
            "Agrees in spirit: we measure no overshoot at all (the paper says 'minimal'); the noise-free "
            "LQR approaches the target from one side."
        )
        if s.peak_speed >= 0.999 * s.v_max:
            agree += f" As in the paper's figure, the speed first saturates at v_max = {s.v_max:g}."
    else:
        agree = f"Agrees: {s.overshoot_pct:.2f}% of the distance ({s.overshoot:.3g} units)."
    return record(
        "lqr_overshoot",
        "The LQR shows only minimal overshoot at the target",
        "Appendix figure 'State dynamics under LQR control'",
        {"overshoot_pct": pct, "overshoot_units": spread(s.overshoot), "final_distance": spread(s.final_distance)},
        [Check("overshoot_pct", pct, "<=", OVERSHOOT_PCT)],
        f"overshoot <= {OVERSHOOT_PCT}% of the distance travelled (seed-independent)",
        {HOLDS: agree, FAILS: f"The LQR overshoots by {s.overshoot_pct:.1f}% of the distance, more than 'minimal'."},
        data.seeds,
    )


def all_claims(data: ReportData) -> list[dict]:
    lqr = {r: float(_J(data.lqr[r])) for r in REGIMES}
    unreached = [r for r in REGIMES if _J(data.models[r].final[r]).mean() > APPROACH_RATIO * lqr[r]]
    return [
        approaches_lqr(data, "stationary"),
        approaches_lqr(data, "moving"),
        stationary_lower_mse(data),
        stationary_better_J(data),
        predictions_diverge(data),
        fail_beyond_90(data, _reason_sentence(data), unreached),
        track_lqr(data, _reason_sentence(data)),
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
