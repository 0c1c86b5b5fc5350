"""The progress callbacks scripts pass to ``run_training(progress_fn=...)``: the progress line
(ETA from the iterations of this session) and JSON lines."""

from __future__ import annotations

import io
import json

import pytest

from jaxtp.run import progress as pg

ROW = {
    "iteration": 3,
    "seed": 0,
    "transition_loss": -1.23456,
    "policy_loss": 0.012345,
    "J_stationary": 0.5,
    "J_moving": 0.75,
    "lqr_J_stationary": 0.369,
    "lqr_J_moving": 0.405,
    "wall_s": 2.0,
}


def test_progress_line_shows_the_bar_eta_and_metrics(monkeypatch):
    clock = iter([100.0, 130.0, 150.0])  # created at 100 s; iteration 3 done at 130 s, 4 at 150 s
    monkeypatch.setattr(pg.time, "time", lambda: next(clock))
    out = io.StringIO()
    bar = pg.Progress(10, stream=out)
    bar(3, ROW)  # a resumed run: its first iteration here is the third
    bar(4, {**ROW, "iteration": 4})
    first, second = out.getvalue().splitlines()
    # 30 s for 1 iteration of this session, 7 to go
    assert first == (
        "iter 3/10 [######..............] ETA 3m30s  L_trans -1.235  L_pol 0.0123  J_stat 0.500  "
        "J_mov 0.750  (LQR 0.369/0.405)"
    )
    assert second.startswith("iter 4/10 [########............] ETA 2m30s ")  # 50 s for 2, 6 to go


def test_progress_line_tolerates_missing_metrics():
    out = io.StringIO()
    pg.Progress(2, stream=out)(1, {})
    assert "L_trans nan" in out.getvalue() and "(LQR nan/nan)" in out.getvalue()


@pytest.mark.parametrize("seconds, shown", [(59, "0m59s"), (3600 + 120, "1h02m"), (-5, "0m00s")])
def test_eta_format(seconds, shown):
    assert pg._fmt_s(seconds) == shown


def test_json_lines_one_object_per_iteration():
    out = io.StringIO()
    log = pg.JsonLines(out)
    log(3, ROW)
    log(4, {**ROW, "iteration": 4, "policy_loss": float("nan")})
    lines = out.getvalue().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == [3, 4]
    assert json.loads(lines[0]) == ROW and json.loads(lines[1])["policy_loss"] is None


def test_given_a_seed_both_callbacks_show_only_its_rows():
    line, lines = io.StringIO(), io.StringIO()
    bar, log = pg.Progress(10, stream=line, seed=1), pg.JsonLines(lines, seed=1)
    for seed in (0, 1, 2):  # the runner calls once per seed, in seed order
        bar(3, {**ROW, "seed": seed, "J_stationary": 0.1 * (seed + 1)})
        log(3, {**ROW, "seed": seed})
    assert len(line.getvalue().splitlines()) == 1 and "J_stat 0.200" in line.getvalue()
    assert [json.loads(x)["seed"] for x in lines.getvalue().splitlines()] == [1]
