"""The report section on model-free RL: curves from CSV rows, the paper's agent in steps played,
J at the paper's budget, the figure and its CSV (synthetic numbers with known answers)."""

import csv

import numpy as np
import pytest
from PIL import Image

from jaxtp.report import rl_baselines as rb


def _curve_rows(algo, steps, J):
    """``J(seed, step)`` for both training variants; moving J = 2 x stationary J."""
    return [
        {"algo": algo, "train_targets": v, "seed": s, "step": st, "J_stationary": J(s, st), "J_moving": 2 * J(s, st)}
        for v in ("stationary", "moving")
        for s in range(3)
        for st in steps
    ]


def test_rl_series_and_summary_at_the_paper_budget(tmp_path):
    steps = [0, 100_000, 290_000, 310_000, 3_000_000]
    rows = _curve_rows("ppo", steps, lambda s, st: 5.0 - st / 1e6 + 0.1 * s)
    path = tmp_path / "ppo-3M" / "curve.csv"
    path.parent.mkdir()
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    curves = rb.load_rl_curves(tmp_path)
    assert list(curves) == ["ppo-3M"]
    st, J = rb.rl_series(curves["ppo-3M"], "moving")
    assert st.tolist() == steps and J.shape == (3, 5)
    np.testing.assert_allclose(J[:, 2], 2 * (5.0 - 0.29 + 0.1 * np.arange(3)))
    agent = {r: [{"iteration": i, "seed": s, f"J_{r}": 1.0 / i} for i in (1, 2, 3) for s in (0, 1)] for r in rb.REGIMES}
    data = rb.series(curves, agent, steps_per_iteration=2000)
    a_steps, a_J = data["stationary"]["paper's agent"]
    assert a_steps.tolist() == [2000, 4000, 6000] and a_J.shape == (2, 3)
    rows = rb.summary_rows(data)
    budget = next(r for r in rows if r["curve"] == "ppo-3M" and r["regime"] == "stationary" and r["budget"] != "end")
    # the last evaluation within 300 k steps is at 290 k: J = 4.71 + 0.1 s, s = 0..2
    assert budget["step"] == 290_000 and budget["J_mean"] == pytest.approx(4.81)
    assert budget["J_min"] == pytest.approx(4.71) and budget["J_max"] == pytest.approx(4.91)
    end = next(r for r in rows if r["curve"] == "paper's agent" and r["regime"] == "moving")
    assert end["budget"] == "end" and end["step"] == 6000 and end["J_mean"] == pytest.approx(1 / 3)
    section = rb.build_section(
        tmp_path / "out",
        curves,
        agent,
        2000,
        {"stationary": 0.37, "moving": 0.40},
        {"stationary": 0.30, "moving": 0.33},
        ["a note"],
    )
    img = Image.open(tmp_path / "out" / section["figure"])
    assert img.size == (1200, 500) and np.asarray(img.convert("L")).var() > 100
    with open(tmp_path / "out" / section["data"], newline="") as f:
        written = list(csv.DictReader(f))
    assert len(written) == 2 * (3 * 5 + 2 * 3 + 2)  # per regime: ppo points, agent points, LQR and optimum
    text = "\n".join(section["markdown"])
    assert text.startswith(f"## {rb.TITLE}")
    assert "| stationary | ppo-3M | <= 300,000 | 290,000 | 3 | 4.810 ± 0.082" in text
    assert "open-loop optimum (achieved, noise-free)" in text and "- a note" in text
    # the agent's mean J (1/i: 1, 0.5, 0.333 at 2000, 4000, 6000 steps) is lowest within 300 k steps
    assert "stationary targets, within 300,000 steps: the lowest mean J is paper's agent's (0.333 at 6,000" in text
    # 1.1 x LQR = 0.44 (moving): the agent first at 6000 steps, ppo's 2 x J never
    assert "the LQR's (0.440): ppo-3M not within 3,000,000, paper's agent 6,000." in text
