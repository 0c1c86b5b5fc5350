"""Sharded (2 forced host devices) training equals the unsharded program to float tolerance."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, dataclasses, jax, numpy as np
from jaxtp.config import preset
from jaxtp.train import init_train_state, jit_iteration
assert jax.device_count() == 2, jax.devices()
out = {}
for dp in (False, True):
    cfg = preset("tiny", iterations=2, data_parallel=dp)
    st = init_train_state(cfg, jax.random.PRNGKey(3))
    step = jit_iteration(cfg)
    rows = []
    for _ in range(2):
        st, m = step(st)
        rows.append({k: float(v) for k, v in jax.device_get(m).items()})
    leaves = jax.tree.leaves(st.policy_params)
    out[str(dp)] = {"rows": rows, "policy_sum": float(sum(np.abs(np.asarray(x)).sum() for x in leaves))}
    if dp:
        from jaxtp.sharding import constrain_batch

        sample = jax.jit(lambda s: constrain_batch(s.memory.data.obs[:16]))(st)
        out["n_shards"] = len(sample.sharding.device_set)
print(json.dumps(out))
"""


@pytest.mark.slow
def test_sharded_training_matches_single_device():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=ROOT, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["n_shards"] == 2
    single, sharded = out["False"], out["True"]
    for a, b in zip(single["rows"], sharded["rows"]):
        for k in a:
            if k.endswith("notfinite") or k.endswith("notfinite_count"):
                assert a[k] == b[k]
                continue
            assert abs(a[k] - b[k]) <= 1e-3 * max(1.0, abs(a[k])), (k, a[k], b[k])
    assert abs(single["policy_sum"] - sharded["policy_sum"]) <= 1e-3 * single["policy_sum"]
