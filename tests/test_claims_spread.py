"""Claims over several seeds (``jaxtp.report.claims_spread`` and the claims built on it), on
synthetic per-seed numbers: mean and min-max, the verdicts ``holds`` / ``mixed`` / ``does not hold``
(mixed exactly where the spread crosses the threshold), seed-pair comparisons between the two
training regimes, and the multi-seed metrics table the learning curves and MSE claims read."""

from __future__ import annotations

import csv
from types import SimpleNamespace
from typing import Any, cast

import chex
import numpy as np
import pytest

from jaxtp.config import preset
from jaxtp.report import claims as cl
from jaxtp.report import claims_rotation, gamma_plot, learning_curves
from jaxtp.report.claims_spread import FAILS, HOLDS, MIXED, Check, decide, record, spread

SEEDS = (0, 1, 2)


def test_spread_gives_mean_min_max_and_per_seed_values():
    s = spread([0.3, 0.6, 0.45])
    chex.assert_shape(s.per_seed, (3,))
    assert (s.mean, s.lo, s.hi) == pytest.approx((0.45, 0.3, 0.6))
    assert s.to_json() == {"mean": pytest.approx(0.45), "min": 0.3, "max": 0.6, "per_seed": [0.3, 0.6, 0.45]}
    assert s.text() == "0.45 [0.3–0.6]"
    one = spread(2.0)  # a seed-independent number
    chex.assert_shape(one.per_seed, (1,))
    assert one.text() == "2" and one.to_json()["per_seed"] == [2.0]
    with pytest.raises(ValueError):
        spread([])
    with pytest.raises(AssertionError):
        spread([[1.0, 2.0]])


@pytest.mark.parametrize(
    "values, verdict",
    [
        ([1.0, 1.1, 1.2], HOLDS),  # every seed below the threshold 1.25
        ([1.3, 1.4, 1.5], FAILS),  # every seed above
        ([1.0, 1.1, 1.4], MIXED),  # mean 1.17 meets it, seed 2 does not: the spread crosses 1.25
        ([1.0, 1.4, 1.5], MIXED),  # mean 1.30 misses it, seed 0 meets it
        ([1.25, 1.25, 1.25], HOLDS),  # on the threshold of "<="
    ],
)
def test_verdict_is_mixed_exactly_where_the_spread_crosses_the_threshold(values, verdict):
    v = decide([Check("ratio", spread(values), "<=", 1.25)], SEEDS)
    assert v.verdict == verdict
    chex.assert_shape(v.seeds_met, (3,))
    np.testing.assert_array_equal(v.seeds_met, np.asarray(values) <= 1.25)
    assert v.mean_met == (np.mean(values) <= 1.25)
    assert (v.reason != "") == (verdict == MIXED)


def test_mixed_reason_names_the_seeds_on_each_side_and_the_mean():
    v = decide([Check("ratio", spread([1.0, 1.4, 1.1]), "<=", 1.25)], (7, 8, 9))
    assert v.verdict == MIXED
    assert "seeds 7 and 9 meet the criterion" in v.reason
    assert "seed 8 does not (seed 8: ratio = 1.4, > 1.25)" in v.reason
    assert "the mean meets it" in v.reason


def test_a_criterion_of_several_checks_needs_every_check_per_seed():
    # Each check alone holds on the mean; seed 0 misses the first, seed 1 the second.
    a = Check("a", spread([0.5, 2.0, 2.0]), ">=", 1.0)
    b = Check("b", spread([3.0, 5.0, 3.0]), "<", 4.0)
    v = decide([a, b], SEEDS)
    assert v.verdict == MIXED and v.mean_met
    np.testing.assert_array_equal(v.seeds_met, [False, False, True])
    # A seed-independent check counts for every seed.
    lqr = Check("lqr", spread(10.0), ">=", 3.0)
    assert decide([lqr, Check("m", spread([4.0, 5.0, 6.0]), ">=", 3.0)], SEEDS).verdict == HOLDS
    assert decide([Check("lqr", spread(1.0), ">=", 3.0), b], SEEDS).verdict == FAILS
    with pytest.raises(ValueError):
        decide([Check("x", spread([1.0, 2.0]), "<", 3.0)], SEEDS)  # 2 values for 3 seeds


def test_record_keeps_per_seed_values_and_explains_a_mixed_verdict():
    ratio = spread([1.0, 1.4, 1.1])
    c = record("x", "claim", "paper", {"ratio": ratio}, [Check("ratio", ratio, "<=", 1.25)], "crit", _TEXTS, SEEDS)
    assert c["verdict"] == MIXED and c["holds"] is False and c["seeds"] == [0, 1, 2]
    assert c["measured"]["ratio"]["per_seed"] == [1.0, 1.4, 1.1]
    assert c["comment"].startswith("Mixed over the seeds") and c["comment"].endswith("On the mean: agrees.")


_TEXTS = {HOLDS: "Agrees.", FAILS: "Differs."}


def _result(J) -> Any:
    return SimpleNamespace(J=np.asarray(J, np.float64))


def _data(J_stat, J_mov, lqr=(1.0, 1.0), sweeps=None) -> Any:
    """A stand-in for ``ReportData`` with what the J and rotation claims read."""
    gammas = np.asarray([-120.0, -90.0, -60.0, 0.0, 60.0, 90.0, 120.0])
    models = {
        r: SimpleNamespace(final={r: _result(J)}, early={r: _result(np.asarray(J) * 3)}, sweep=(sweeps or {}).get(r))
        for r, J in (("stationary", J_stat), ("moving", J_mov))
    }
    optimum = SimpleNamespace(mean=lambda field, g: {"stationary": 0.29, "moving": 0.30})
    return SimpleNamespace(
        seeds=SEEDS,
        models=models,
        lqr={"stationary": _result(lqr[0]), "moving": _result(lqr[1])},
        optimum=optimum,
        views={"stationary": SimpleNamespace(config=preset("tiny"))},
        gammas=gammas,
        gamma_index=lambda g: int(np.flatnonzero(np.isclose(gammas, g))[0]),
        lqr_sweep=(sweeps or {}).get("lqr"),
    )


def test_approaches_lqr_is_mixed_when_one_seed_is_far_from_the_lqr():
    data = _data([1.1, 1.2, 1.5], [1.0, 1.0, 1.0])
    c = cl.approaches_lqr(data, "stationary")
    assert c["verdict"] == MIXED
    m = c["measured"]["ratio_policy_to_LQR"]
    assert m["per_seed"] == pytest.approx([1.1, 1.2, 1.5]) and m["mean"] == pytest.approx(1.2667, abs=1e-4)
    assert (m["min"], m["max"]) == pytest.approx((1.1, 1.5))
    assert "seeds 0 and 1 meet the criterion" in c["comment"] and "seed 2 does not" in c["comment"]
    assert cl.approaches_lqr(data, "moving")["verdict"] == HOLDS
    assert cl.approaches_lqr(_data([2.0, 1.5, 1.6], [1, 1, 1]), "stationary")["verdict"] == FAILS


def test_regimes_are_compared_seed_pair_by_seed_pair():
    # The means say "stationary clearly better" (0.7 < 0.95 x 0.9), but seed 1's pair disagrees.
    c = cl.stationary_better_J(_data([0.5, 0.9, 0.7], [1.0, 0.8, 0.9]))
    assert c["measured"]["ratio_stationary_to_moving"]["per_seed"] == pytest.approx([0.5, 1.125, 0.7 / 0.9])
    assert c["verdict"] == MIXED and "seed 1 does not" in c["comment"]
    assert cl.stationary_better_J(_data([0.5, 0.6, 0.7], [1.0, 0.8, 0.9]))["verdict"] == HOLDS


def _sweep(per_gamma_ratio, J0=1.0) -> np.ndarray:
    """``[..., G, 8]``: J(γ) = ratio x J0 at the grid of ``_data``, equal over the 8 targets."""
    r = np.asarray(per_gamma_ratio, np.float64)
    return np.repeat((r * J0)[..., None], 8, axis=-1)


def test_rotation_claim_combines_the_seed_independent_lqr_with_per_seed_models():
    lqr = _sweep([4.0, 2.5, 1.5, 1.0, 1.5, 2.5, 4.0])  # [G, 8], no seed axis
    good = [4.0, 2.0, 1.5, 1.0, 1.5, 2.0, 4.0]
    early_fail = [4.0, 3.0, 3.5, 1.0, 3.5, 3.0, 4.0]  # J(±60) already >= 3 x J(0)
    models = _sweep([good, good, early_fail])  # [S, G, 8]
    chex.assert_shape(models, (3, 7, 8))
    sweeps = {"lqr": {c: lqr for c in ("stationary", "moving")}}
    sweeps.update({r: {r: models} for r in ("stationary", "moving")})
    data = _data([1.0] * 3, [1.0] * 3, sweeps=sweeps)
    c = claims_rotation.fail_beyond_90(data, "Reason.", [])
    assert c["verdict"] == MIXED and "seed 2 does not" in c["comment"]
    assert c["measured"]["LQR_stationary_max_J(±60)/J(0)"]["per_seed"] == [1.5]
    assert c["measured"]["stationary_model_stationary_max_J(±60)/J(0)"]["per_seed"] == [1.5, 1.5, 3.5]
    t = claims_rotation.track_lqr(data, "Reason.")
    ratios = t["measured"]["mean_ratio_moving_model_to_LQR"]["per_seed"]
    assert ratios == pytest.approx([1.0, 1.0, (3.5 / 1.5 * 2 + 1) / 3])
    assert t["verdict"] == MIXED


def _rows(seeds=(0, 1, 2), iterations=5):
    """A multi-seed ``metrics.csv`` table: seed s, iteration i has J = (s + 1) * i, MSE 10^-i + s."""
    rows = []
    for s in seeds:
        for i in range(1, iterations + 1):
            row = {c: 1.0 for c in learning_curves.COLUMNS}
            rows.append({**row, "seed": s, "iteration": i, "J_stationary": (s + 1.0) * i, "pred_mse_ar": 10.0**-i + s})
    return rows


def test_multi_seed_metrics_give_per_seed_curves_and_tail_means(tmp_path):
    rows = _rows()
    c = learning_curves.curves(rows[::-1])  # any row order
    chex.assert_shape(c["J_stationary"], (3, 5))
    np.testing.assert_array_equal(c["seed"], [0, 1, 2])
    np.testing.assert_array_equal(c["iteration"], [1, 2, 3, 4, 5])
    np.testing.assert_allclose(c["J_stationary"].mean(0), 2.0 * np.arange(1, 6))  # mean of 1x, 2x, 3x
    np.testing.assert_allclose(c["J_stationary"].min(0), np.arange(1, 6))
    np.testing.assert_allclose(c["J_stationary"].max(0), 3.0 * np.arange(1, 6))
    gap = learning_curves.curves([{k: v for k, v in r.items() if k != "J_moving"} for r in rows])
    assert np.isnan(gap["J_moving"]).all()  # a column the rows lack
    tail = cl.tail_mean(rows, "J_stationary", 0.4)  # the last 2 of 5 iterations, per seed
    chex.assert_shape(tail, (3,))
    np.testing.assert_allclose(tail, [4.5, 9.0, 13.5])
    refs = {"optimum_lower_bound": {"stationary": 0.29, "moving": 0.30}}
    path = learning_curves.write_learning_csv(tmp_path / "lc.csv", {"stationary": rows}, refs)
    with open(path, newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 15 and {int(r["seed"]) for r in table} == {0, 1, 2}
    png = learning_curves.plot_learning_curves(tmp_path / "lc.png", {"stationary": rows, "moving": rows}, _REFS, 16)
    assert png.stat().st_size > 1000


_REFS = {
    k: {"stationary": 0.29, "moving": 0.30} for k in ("optimum_lower_bound", "optimum_achieved", "receding_horizon")
}


def test_gamma_csv_and_plot_carry_every_seed_of_a_learned_model(tmp_path):
    gammas = np.asarray([-90.0, 0.0, 90.0])
    model = {c: np.arange(2 * 3 * 8, dtype=np.float64).reshape(2, 3, 8) for c in ("stationary", "moving")}
    curves = {
        "model trained on stationary targets": {**model, "seeds": (4, 5)},
        "LQR": {c: np.ones((3, 8)) for c in ("stationary", "moving")},
        gamma_plot.OPTIMUM_BOUND: {c: np.full((1, 8), 0.29) for c in ("stationary", "moving")} | {"gammas": [0.0]},
    }
    path = gamma_plot.write_gamma_csv(tmp_path / "g.csv", gammas, curves)
    with open(path, newline="") as f:
        table = list(csv.DictReader(f))
    model_rows = [r for r in table if r["controller"].startswith("model")]
    assert len(model_rows) == 2 * 2 * 3 and {r["seed"] for r in model_rows} == {"4", "5"}
    assert {r["seed"] for r in table if r["controller"] == "LQR"} == {""}
    assert len([r for r in table if r["controller"] == gamma_plot.OPTIMUM_BOUND]) == 2
    png = gamma_plot.plot_gamma_sweep(tmp_path / "g.png", gammas, cast(dict, curves))
    assert png.stat().st_size > 1000


def test_a_report_refuses_runs_of_different_seeds(monkeypatch, tmp_path):
    from jaxtp.report import runs_view
    from jaxtp.validation import ConfigError

    seeds = {"stationary": (0, 1, 2), "moving": (0, 1)}
    monkeypatch.setattr(runs_view, "load_view", lambda path, name: SimpleNamespace(seeds=seeds[name]))
    dirs = {r: tmp_path / r for r in runs_view.REGIMES}
    with pytest.raises(ConfigError, match=r"same seeds .* stationary seeds 0\.\.2, moving seeds 0\.\.1"):
        runs_view.load_views(dirs=dirs)
    seeds["moving"] = (0, 1, 2)
    assert {r: v.seeds for r, v in runs_view.load_views(dirs=dirs).items()} == seeds
