"""scripts/evaluate_lqr.py and its library pieces in jaxtp.cli.eval and jaxtp.report.

Most script checks call ``main`` in-process (fast, shares compiled programs); a handful run the
real script with the venv's python to check exit codes, stdout and stderr end to end."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_exits_2_with_one_line, load_script
from PIL import Image

from jaxtp.baselines.lqr import PAPER_K
from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import run_main
from jaxtp.report import gamma_plot, tables, trajectories
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "evaluate_lqr.py"
GAMMAS_ARG = "-90,-60,0,60,90"  # the conftest sweep, so the compiled sweep is shared


@pytest.fixture(scope="module")
def script():
    mod = load_script(SCRIPT)
    return mod


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _assert_png(path, min_size=(200, 200)):
    path = Path(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        assert im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        # not a blank canvas
        assert np.unique(np.asarray(im.convert("L"))).size > 10


# ------------------------------------------------------------------------------------------
# jaxtp.cli.eval and jaxtp.report


def test_parse_gamma_and_gammas():
    assert eval_cli.parse_gamma(" -90.5 ") == -90.5
    np.testing.assert_array_equal(eval_cli.parse_gammas("-90, 0,45.5"), np.asarray([-90, 0, 45.5], np.float32))
    assert eval_cli.parse_gammas("15").dtype == np.float32
    for bad in ("nan", "inf", "-inf", "abc", "", "1e400"):
        with pytest.raises(ConfigError, match="gamma"):
            eval_cli.parse_gamma(bad)
    for bad, shown in (("1,abc", "abc"), ("0,nan", "nan"), ("1,,2", "1,,2"), ("", "''"), ("0,inf", "inf")):
        with pytest.raises(ConfigError, match=shown):
            eval_cli.parse_gammas(bad)


def test_write_csv_round_trip_and_row_length_check(tmp_path):
    path = tables.write_csv(tmp_path / "a.csv", ["x", "y"], [[1, np.float32(0.5)], ["s", np.asarray(2.25)]])
    assert _read_csv(path) == [["x", "y"], ["1", "0.5"], ["s", "2.25"]]
    with pytest.raises(ValueError, match="row 0"):
        tables.write_csv(tmp_path / "b.csv", ["x", "y"], [[1, 2, 3]])


def test_ensure_out_dir(tmp_path):
    nested = tables.ensure_out_dir(tmp_path / "a" / "b")
    assert nested.is_dir()
    assert tables.ensure_out_dir(nested) == nested  # existing folder is fine
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ConfigError, match="file.txt"):
        tables.ensure_out_dir(f)
    with pytest.raises(ConfigError, match="file.txt"):
        tables.ensure_out_dir(f / "sub")


def test_eval_result_and_sweep_to_json(lqr_eval_nf, lqr_sweep_nf):
    d = eval_cli.eval_result_to_json(lqr_eval_nf["moving"])
    assert set(d) == {"J", "J_per_target"}
    assert isinstance(d["J"], float) and len(d["J_per_target"]) == 8
    assert all(isinstance(v, float) for v in d["J_per_target"])
    np.testing.assert_allclose(d["J_per_target"], lqr_eval_nf["moving"].J_per_target)
    json.dumps(d)  # serialisable
    gammas, sweep = lqr_sweep_nf
    rows = eval_cli.sweep_to_json(gammas, sweep)
    assert [r["gamma"] for r in rows] == [-90.0, -60.0, 0.0, 60.0, 90.0]
    np.testing.assert_allclose([r["stationary"] for r in rows], np.mean(sweep["stationary"], 1), rtol=1e-6)
    np.testing.assert_allclose([r["moving"] for r in rows], np.mean(sweep["moving"], 1), rtol=1e-6)


def test_csv_writers_and_plots(tmp_path, lqr_eval_nf, lqr_sweep_nf):
    gammas, sweep = lqr_sweep_nf
    rows = _read_csv(gamma_plot.write_sweep_csv(tmp_path / "sweep.csv", gammas, sweep))
    assert rows[0] == ["gamma_deg", "J_stationary", "J_moving"]
    assert len(rows) == 1 + len(gammas)
    np.testing.assert_allclose([float(r[1]) for r in rows[1:]], np.mean(sweep["stationary"], 1), rtol=1e-6)
    rows = _read_csv(tables.write_eval_csv(tmp_path / "eval.csv", lqr_eval_nf))
    assert rows[0] == ["condition", "target", "angle_deg", "J"]
    assert len(rows) == 17 and {r[0] for r in rows[1:]} == {"stationary", "moving"}
    assert [float(r[2]) for r in rows[1:9]] == [45.0 * i for i in range(8)]

    mean = gamma_plot.sweep_mean(sweep)
    np.testing.assert_allclose(mean["moving"], np.mean(np.asarray(sweep["moving"], np.float64), 1), rtol=1e-12)
    curves = {"LQR": sweep, "other": {c: np.asarray(v) * 2 for c, v in sweep.items()}}
    _assert_png(gamma_plot.plot_gamma_sweep(tmp_path / "sweep.png", gammas, curves))
    _assert_png(trajectories.plot_trajectories(tmp_path / "traj.png", lqr_eval_nf, title="t"))


# ------------------------------------------------------------------------------------------
# The script, in-process


def test_script_json_no_noise_with_gammas(script, capsys, lqr_eval_nf, lqr_sweep_nf):
    assert script.main(["--json", "--no-noise", "--gammas", GAMMAS_ARG]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    payload = json.loads(out)
    assert {"K", "gamma", "stationary", "moving", "sweep"} <= set(payload)
    np.testing.assert_allclose(payload["K"], PAPER_K, atol=1e-6)
    assert payload["gamma"] == 0.0
    for cond in ("stationary", "moving"):
        assert len(payload[cond]["J_per_target"]) == 8
        np.testing.assert_allclose(payload[cond]["J"], float(lqr_eval_nf[cond].J), rtol=1e-6)
        np.testing.assert_allclose(payload[cond]["J_per_target"], lqr_eval_nf[cond].J_per_target, rtol=1e-6)
    gammas, sweep = lqr_sweep_nf
    assert [r["gamma"] for r in payload["sweep"]] == [-90.0, -60.0, 0.0, 60.0, 90.0]
    assert all(set(r) == {"gamma", "stationary", "moving"} for r in payload["sweep"])
    np.testing.assert_allclose([r["moving"] for r in payload["sweep"]], np.mean(sweep["moving"], 1), rtol=1e-6)
    by_gamma = {r["gamma"]: r for r in payload["sweep"]}
    assert by_gamma[90.0]["stationary"] > by_gamma[60.0]["stationary"] > by_gamma[0.0]["stationary"]


def test_script_table_and_out_files(script, capsys, tmp_path, lqr_eval_nf):
    out_dir = tmp_path / "out" / "lqr"
    assert script.main(["--no-noise", "--gammas", GAMMAS_ARG, "--out", str(out_dir)]) == 0
    text = capsys.readouterr().out
    assert "mean" in text and "J stationary" in text and "3.16227766" in text
    assert f"{float(lqr_eval_nf['stationary'].J):.6f}" in text
    assert f"{float(lqr_eval_nf['moving'].J):.6f}" in text
    sweep_rows = _read_csv(out_dir / "sweep.csv")
    assert sweep_rows[0] == ["gamma_deg", "J_stationary", "J_moving"]
    assert [float(r[0]) for r in sweep_rows[1:]] == [-90.0, -60.0, 0.0, 60.0, 90.0]
    eval_rows = _read_csv(out_dir / "eval.csv")
    assert len(eval_rows) == 17
    np.testing.assert_allclose([float(r[3]) for r in eval_rows[1:9]], lqr_eval_nf["stationary"].J_per_target, rtol=1e-6)
    _assert_png(out_dir / "sweep.png")
    _assert_png(out_dir / "trajectories.png")


def test_script_without_sweep_has_no_sweep_outputs(script, capsys, tmp_path):
    assert script.main(["--json", "--no-noise", "--gamma=-60", "--seed", "3", "--out", str(tmp_path)]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert "sweep" not in payload and payload["gamma"] == -60.0
    assert not (tmp_path / "sweep.csv").exists() and (tmp_path / "eval.csv").exists()
    assert payload["stationary"]["J"] > 0.5  # rotated control costs more than J(0) ~ 0.35


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--gamma", "nan"], "nan"),
        (["--gamma", "inf"], "inf"),
        (["--gamma", "-inf"], "-inf"),
        (["--gamma", "ninety"], "ninety"),
        (["--gammas", "1,abc"], "abc"),
        (["--gammas", "0,nan"], "nan"),
        (["--gammas", ""], "gammas"),
        (["--seed", "-1"], "seed"),
        (["--seed", str(2**32)], str(2**32)),
        (["--seed", "x"], "x"),
        (["--sweep", "--gammas", "0,1"], "--gammas"),
        (["--bogus"], "--bogus"),
    ],
)
def test_script_bad_input_exits_2_with_one_line(script, capsys, argv, shown):
    assert_exits_2_with_one_line(script.main, argv, capsys, shown)


def test_script_out_path_that_is_a_file_exits_2(script, capsys, tmp_path):
    f = tmp_path / "taken"
    f.write_text("")
    with pytest.raises(SystemExit) as exc:
        run_main(script.main, ["--out", str(f)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "taken" in err[0]


# ------------------------------------------------------------------------------------------
# The script, end to end (a handful of subprocesses: each pays the JAX import)


def _run(*args, timeout=120):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_subprocess_json_is_exactly_one_object():
    proc = _run("--json", "--no-noise", "--gamma", "-30")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)  # the whole of stdout is one JSON document
    assert proc.stdout.strip().count("\n") == 0
    assert payload["gamma"] == -30.0 and "sweep" not in payload
    np.testing.assert_allclose(payload["K"], PAPER_K, atol=1e-6)
    assert len(payload["moving"]["J_per_target"]) == 8
    assert 0.35 < payload["stationary"]["J"] < 0.5


@pytest.mark.parametrize(
    "args, shown",
    [
        (["--gamma", "nan"], "nan"),
        (["--gammas", "1,abc"], "abc"),
        (["--unknown-flag"], "--unknown-flag"),
        (["--out", "FILE"], "FILE"),
    ],
)
def test_subprocess_bad_input_exit_2_without_traceback(tmp_path, args, shown):
    if "FILE" in args:
        f = tmp_path / "FILE"
        f.write_text("")
        args = [str(f) if a == "FILE" else a for a in args]
    proc = _run(*args)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert shown in lines[0] and "Traceback" not in proc.stderr
