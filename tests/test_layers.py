"""Dependencies point one way: reading a run (``jaxtp.run.reader``, the report) never imports the
writer (runner, lock, signals) nor the fault switch; the core (``train``, ``checkpoint``) does
not import the fault switch; the evaluation scripts' CLI module imports no JAX until it
evaluates. Checked on ``sys.modules`` of a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = {  # what to import, in this order, in one fresh interpreter
    "cli": ["jaxtp.cli.eval", "jaxtp.cli.common"],
    "reader": ["jaxtp.run.reader", "jaxtp.report.runs_view", "jaxtp.report.build", "jaxtp.report.data"],
    "core": ["jaxtp.train", "jaxtp.run.checkpoint", "jaxtp.evaluate"],
    "writer": ["jaxtp.run.runner"],
}
WRITER = {"jaxtp.run.runner", "jaxtp.run.lock", "jaxtp.run.signals", "jaxtp.run.faults", "jaxtp.run.progress"}
PROBE = """
import importlib, json, sys
seen = {}
for step, modules in json.loads(sys.argv[1]).items():
    for m in modules:
        importlib.import_module(m)
    seen[step] = sorted(sys.modules)
print(json.dumps(seen))
"""


def test_imports_point_one_way():
    res = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(STEPS)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    seen = {step: set(mods) for step, mods in json.loads(res.stdout).items()}
    assert "jax" not in seen["cli"] and not any(m.startswith("jax.") for m in seen["cli"])
    assert set(STEPS["reader"]) <= seen["reader"]  # (the probe really imported them)
    assert not WRITER & seen["reader"], WRITER & seen["reader"]
    assert not WRITER & seen["core"], WRITER & seen["core"]
    assert WRITER - {"jaxtp.run.progress"} <= seen["writer"]  # the names checked above are the real ones
