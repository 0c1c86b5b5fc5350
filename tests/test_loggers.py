"""Experiment loggers: TensorBoard event files and W&B offline runs hold every metric of every
iteration and seed (read back from disk); train.py --logger wires them to the runner; bad
names and a missing extra exit 2 with one line."""

import csv
import glob
import importlib
import json
import math
import struct
import time
from pathlib import Path

import pytest
from conftest import assert_exits_2_with_one_line, load_script

from jaxtp.run import loggers as lg
from jaxtp.validation import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def read_tensorboard(log_dir) -> dict[tuple[str, int], float]:
    """``{(tag, step): value}`` of every scalar in the event files under ``log_dir`` (TFRecord
    framing: u64 length, u32 crc, payload, u32 crc; payloads are ``Event`` protos)."""
    from tensorboardX.proto import event_pb2

    out = {}
    for path in glob.glob(str(Path(log_dir) / "events.out.tfevents.*")):
        data = Path(path).read_bytes()
        pos = 0
        while pos < len(data):
            (n,) = struct.unpack("<Q", data[pos : pos + 8])
            payload = data[pos + 12 : pos + 12 + n]
            event = event_pb2.Event.FromString(payload)  # pyright: ignore[reportAttributeAccessIssue] (protobuf-generated)
            pos += 12 + n + 4
            for v in event.summary.value:
                out[(v.tag, event.step)] = v.simple_value
    return out


def read_wandb_history(directory, timeout_s: float = 120.0) -> list[dict]:
    """The ``history`` records of the offline run under ``directory/wandb`` (the run file is
    LevelDB's log format after a 7-byte W&B header: 32 KiB blocks, 7-byte chunk headers).
    wandb's service writes the file after ``finish()`` returns: wait for its ``exit`` record."""
    deadline = time.time() + timeout_s
    while True:
        kinds, history = _wandb_records(directory)
        if "exit" in kinds or time.time() > deadline:
            return history
        time.sleep(0.2)


def _wandb_records(directory) -> tuple[list[str], list[dict]]:
    from wandb.proto import wandb_internal_pb2 as pb

    (path,) = glob.glob(str(Path(directory) / "wandb" / "offline-run-*" / "run-*.wandb"))
    data = Path(path).read_bytes()
    if len(data) < 7:
        return [], []
    assert data[:4] == b":W&B"
    pos, block, buf, records = 7, 32768, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, n, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if kind == 0:
            pos += left
            continue
        chunk, pos = data[pos + 7 : pos + 7 + n], pos + 7 + n
        buf = chunk if kind in (1, 2) else buf + chunk
        if kind in (1, 4):
            records.append(buf)
    kinds, history = [], []
    for raw in records:
        rec = pb.Record.FromString(raw)  # pyright: ignore[reportAttributeAccessIssue] (protobuf-generated)
        kinds.append(rec.WhichOneof("record_type"))
        if kinds[-1] == "history":
            history.append({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in rec.history.item})
    return kinds, history


ROWS = [
    {"iteration": it, "seed": s, "J_stationary": 1.0 / it + s, "loss": -2.0 * it, "flag": "x", "bad": math.nan}
    for it in (1, 2, 3)
    for s in (0, 1)
]


def test_scalars_keeps_finite_numbers_only():
    assert lg.scalars(ROWS[0]) == {"J_stationary": 1.0, "loss": -2.0}


def test_tensorboard_logger_writes_every_metric_per_seed(tmp_path):
    log = lg.TensorBoardLogger(tmp_path / "tb")
    for r in ROWS:
        log(r["iteration"], r)
    log.close()
    for s in (0, 1):
        got = read_tensorboard(tmp_path / "tb" / f"seed_{s}")
        want = {(k, r["iteration"]): v for r in ROWS if r["seed"] == s for k, v in lg.scalars(r).items()}
        assert got.keys() == want.keys()
        assert all(got[k] == pytest.approx(v) for k, v in want.items())


@pytest.fixture
def wandb_env(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    return tmp_path


def test_wandb_logger_writes_an_offline_run(wandb_env):
    log = lg.WandbLogger(wandb_env / "run", config={"policy_lr": 1e-3})
    for r in ROWS:
        log(r["iteration"], r)
    log.close()
    history = read_wandb_history(wandb_env / "run")
    assert [h["_step"] for h in history] == [1, 2, 3]
    for h, it in zip(history, (1, 2, 3)):
        for s in (0, 1):
            row = next(r for r in ROWS if r["iteration"] == it and r["seed"] == s)
            for k, v in lg.scalars(row).items():
                assert h[f"seed_{s}/{k}"] == pytest.approx(v)


def test_two_seed_run_calls_progress_fn_with_every_seeds_row(tmp_path):
    from jaxtp.config import preset
    from jaxtp.run.runner import run_training

    calls = []
    run = tmp_path / "run"
    run_training(preset("tiny", iterations=2), run, n_seeds=2, progress_fn=lambda it, row: calls.append((it, row)))
    with open(run / "metrics.csv", newline="") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    # once per iteration and seed, in seed order, each call that seed's row of metrics.csv
    assert [(it, row["seed"]) for it, row in calls] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    assert [row for _, row in calls] == rows
    assert calls[0][1]["J_stationary"] != calls[1][1]["J_stationary"]  # two seeds, two rows


def test_train_script_sends_every_row_to_the_loggers(tmp_path, wandb_env, capsys):
    train = load_script(ROOT / "scripts" / "train.py").main
    out = tmp_path / "run"
    code = train(
        [
            "--preset",
            "tiny",
            "--iterations",
            "2",
            "--seeds",
            "2",
            "--out",
            str(out),
            "--json-progress",
            "--logger",
            "tensorboard",
            "--logger",
            "wandb",
            "--logger",
            "csv",
        ]
    )
    assert code == 0
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    # the progress output gets one row per iteration: the last seed's
    progress = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    assert [(p["iteration"], p["seed"]) for p in progress] == [(1, 1), (2, 1)]
    last_seed = [r for r in rows if r["seed"] == "1"]
    assert [p["J_stationary"] for p in progress] == [float(r["J_stationary"]) for r in last_seed]
    history = read_wandb_history(out)
    assert [h["_step"] for h in history] == [1, 2]
    for r in rows:
        it, s = int(r["iteration"]), int(r["seed"])
        tb = read_tensorboard(out / "tensorboard" / f"seed_{s}")
        metrics = lg.scalars({k: float(v) for k, v in r.items()})
        assert {"J_stationary", "policy_loss", "pred_mse_1step", "wall_s"} <= metrics.keys()
        for k, v in metrics.items():
            assert tb[(k, it)] == pytest.approx(v, rel=1e-6)
            assert history[it - 1][f"seed_{s}/{k}"] == pytest.approx(v, rel=1e-6)


def test_unknown_logger_is_refused():
    with pytest.raises(ConfigError, match="unknown logger 'mlflow'"):
        lg.check_names(["csv", "mlflow"])
    assert lg.check_names(None) == ["csv"] and lg.check_names(["wandb", "csv", "wandb"]) == ["csv", "wandb"]


def test_missing_extra_names_it(monkeypatch, tmp_path):
    real = importlib.import_module

    def no_tensorboardx(name, *a, **k):
        if name == "tensorboardX":
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", no_tensorboardx)
    with pytest.raises(ConfigError, match=r"pip install -e \.\[log\]"):
        lg.make_loggers(["tensorboard"], tmp_path)


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--logger", "mlflow"], "unknown logger 'mlflow'"),
        (["--logger", "tensorboard"], "pip install -e .[log]"),
    ],
)
def test_train_script_bad_logger_exits_2(argv, shown, capsys, tmp_path, monkeypatch):
    if "tensorboard" in argv:
        real = importlib.import_module
        monkeypatch.setattr(
            importlib,
            "import_module",
            lambda n, *a, **k: (_ for _ in ()).throw(ImportError(n)) if n == "tensorboardX" else real(n, *a, **k),
        )
    train = load_script(ROOT / "scripts" / "train.py").main
    assert_exits_2_with_one_line(train, ["--preset", "tiny", "--out", str(tmp_path / "r"), *argv], capsys, shown)
    assert not (tmp_path / "r").exists()
