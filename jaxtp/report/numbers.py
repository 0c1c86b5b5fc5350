"""``results.json``'s numbers: the learned models' (every seed, with the mean and min-max spread of
each: ``{"mean", "min", "max", "per_seed": [S]}``), the LQR's, the open-loop optimum's and the
receding-horizon planner's (seed-independent), and the gamma sweeps."""

from __future__ import annotations

import numpy as np

from jaxtp.report.claims_spread import spread
from jaxtp.report.data import ReportData


def _J_seeds(res) -> dict:
    """A per-seed ``EvalResult`` (``J [S]``, ``J_per_target [S, 8]``) as its spread and per-target values."""
    return {"J": spread(res.J).to_json(), "J_per_target": np.asarray(res.J_per_target).tolist()}


def _J(res) -> dict:
    """A seed-independent ``EvalResult``."""
    return {"J": float(np.asarray(res.J)), "J_per_target": np.asarray(res.J_per_target).tolist()}


def _sweep_seeds(sweep: dict) -> dict:
    """``{cond: {"mean": [G], "min": [G], "max": [G], "per_seed": [S][G]}}`` of a per-seed sweep ``[S, G, 8]``
    (J averaged over the targets first)."""
    out = {}
    for c in ("stationary", "moving"):
        J = np.asarray(sweep[c], np.float64).mean(-1)  # [S, G]
        out[c] = {
            "mean": J.mean(0).tolist(),
            "min": J.min(0).tolist(),
            "max": J.max(0).tolist(),
            "per_seed": J.tolist(),
        }
    return out


def results_numbers(data: ReportData) -> dict:
    """The ``policy``, ``lqr``, ``optimum``, ``receding_horizon`` and ``gamma_sweep`` entries."""
    out: dict = {"seeds": list(data.seeds), "policy": {}}
    g = data.settings.perturb_gamma
    for r in data.views:
        m, v = data.models[r], data.views[r]
        out["policy"][f"trained_on_{r}"] = {
            "early_iteration": v.early_iteration,
            "final_iteration": v.final_iteration,
            "early": {c: _J_seeds(m.early[c]) for c in m.early},
            "final": {c: _J_seeds(m.final[c]) for c in m.final},
            f"final_gamma{g:g}": {c: _J_seeds(m.perturbed[c]) for c in m.perturbed},
            "pred_mse": {
                k: {"1step": spread(p.mse_1step).to_json(), "ar": spread(p.mse_ar).to_json()}
                for k, p in (("early", m.ar_early), ("final", m.ar_final), (f"final_gamma{g:g}", m.ar_perturbed))
            },
        }
    out["lqr"] = {
        "gamma0": {c: _J(data.lqr[c]) for c in data.lqr},
        f"gamma{g:g}": {c: _J(data.lqr_perturbed[c]) for c in data.lqr_perturbed},
    }
    opt = data.optimum
    out["optimum"] = {
        "gammas_deg": np.asarray(opt.gammas, np.float64).tolist(),
        "noise_free": True,
        **{f: {c: opt.sweep(f)[c].tolist() for c in ("stationary", "moving")} for f in ("lower_bound", "achieved")},
        "gamma0": {"lower_bound": opt.mean("lower_bound", 0.0), "achieved": opt.mean("achieved", 0.0)},
        "checks": {
            "realizable_of_8": {c: v.tolist() for c, v in opt.realizable.items()},
            "wall_above_lp_of_8": {c: v.tolist() for c, v in opt.wall_above_lp.items()},
        },
    }
    out["receding_horizon"] = {
        "gammas_deg": np.asarray(opt.gammas, np.float64).tolist(),
        "horizon": 20,
        "iterations": data.settings.rh_iters,
        "with_noise": {c: opt.sweep("rh_noisy")[c].mean(-1).tolist() for c in ("stationary", "moving")},
        "noise_free": {c: opt.sweep("rh_noise_free")[c].mean(-1).tolist() for c in ("stationary", "moving")},
        "noise_free_note": "computed at gamma 0 and the perturbation angle only (null elsewhere)",
    }
    out["gamma_sweep"] = {
        "gammas_deg": np.asarray(data.gammas, np.float64).tolist(),
        **{f"trained_on_{r}": _sweep_seeds(data.models[r].sweep) for r in data.views},
        "lqr": {c: np.asarray(data.lqr_sweep[c]).mean(-1).tolist() for c in ("stationary", "moving")},
    }
    return out
