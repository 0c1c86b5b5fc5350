#!/usr/bin/env python
"""jaxtp benchmarks: ``make bench`` (full) or ``--smoke`` (seconds, small shapes, for CI).

Each figure is the median of ``--repeats`` timed calls after compilation (min and max kept);
compile time is measured apart (``lower().compile()``). Algorithm 2 and 3 batches are timed as
they run in training: ``--batches-per-call`` batches in one scanned call, divided by that number.
Figures suffixed ``_bf16`` use ``matmul_dtype="bfloat16"``. Writes ``benchmarks/results.json``
(or ``--out``) and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp

from benchmarks import flops
from jaxtp import memory as mem
from jaxtp import train as tr
from jaxtp.config import preset
from jaxtp.envs import plane
from jaxtp.evaluate import gamma_sweep, policy_controller, sweep_gammas
from jaxtp.rollout import rollout


@dataclasses.dataclass(frozen=True)
class RandomController:
    """Uniform random actions in ``±u_max`` (environment throughput)."""

    u_max: float = 1.0

    def init_carry(self, params: Any) -> Any:
        return ()

    def act(self, params: Any, carry: Any, obs: jax.Array, target: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
        return jax.random.uniform(key, (2,), minval=-self.u_max, maxval=self.u_max), carry


def timed(jitted, *args, repeats: int, warmup: bool = True) -> dict:
    """Compile (timed apart), an untimed warm-up call unless ``warmup=False``, then ``repeats``
    timed calls: {median, min, max, compile_s}."""
    t0 = time.perf_counter()
    fn = jitted.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    if warmup:
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return {"median": statistics.median(times), "min": min(times), "max": max(times), "compile_s": compile_s}


def matmul_peak(dtype, n: int, repeats: int) -> float:
    """GFLOP/s of an ``[n, n] @ [n, n]`` dot in the plain layout (bf16 inputs: f32 accumulation)."""
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n)).astype(dtype)
    b = jax.random.normal(jax.random.PRNGKey(1), (n, n)).astype(dtype)
    f = jax.jit(lambda x, y: jnp.matmul(x, y, preferred_element_type=jnp.float32))
    return 2 * n**3 / timed(f, a, b, repeats=repeats)["median"] / 1e9


def env_throughput(cfg, n_envs: int, ctrl, params, repeats: int) -> dict:
    env = cfg.env_params()

    @jax.jit
    def play(key):
        k_r, k_p = jax.random.split(key)
        _, states = jax.vmap(plane.reset, in_axes=(0, None))(jax.random.split(k_r, n_envs), env)
        keys = jax.random.split(k_p, n_envs)
        return jax.vmap(rollout, in_axes=(0, None, None, None, 0))(keys, ctrl, params, env, states).obs

    t = timed(play, jax.random.PRNGKey(0), repeats=repeats)
    return {**t, "steps_per_s": n_envs * cfg.episode_steps / t["median"]}


def filled_state(cfg):
    """A training state whose memory holds a full buffer of played episodes."""
    state = tr.init_train_state(cfg, jax.random.PRNGKey(0))
    n = min(cfg.memory_size, 64)
    eps = jax.jit(lambda p, k: tr.play_episodes(dataclasses.replace(cfg, episodes_per_iteration=n), p, k))(
        state.policy_params, jax.random.PRNGKey(1)
    )
    return state.replace(memory=mem.add(state.memory, eps))


def batch_times(cfg, repeats: int, per_call: int) -> dict:
    """Seconds per Algorithm 2 and per Algorithm 3 update at ``cfg``'s batch sizes, timed as
    ``per_call`` updates scanned in one call (as in training), divided by ``per_call``."""
    cfg = dataclasses.replace(cfg, transition_batches=per_call, policy_batches=per_call)
    state = filled_state(cfg)
    a2 = jax.jit(lambda s, k: tr.update_transition(cfg, s, k))
    a3 = jax.jit(lambda s, k: tr.update_policy(cfg, s, k))
    out = {
        "alg2": timed(a2, state, jax.random.PRNGKey(2), repeats=repeats),
        "alg3": timed(a3, state, jax.random.PRNGKey(3), repeats=repeats),
    }
    for t in out.values():
        t.update({k: t[k] / per_call for k in ("median", "min", "max")}, per_call=per_call)
    return out


def iteration_time(cfg, repeats: int) -> dict:
    """A whole iteration as training runs it: each call allocates (and page-faults) its
    buffers afresh, so no warm-up call is made."""
    state = filled_state(cfg)
    step = jax.jit(lambda s: tr.train_iteration(cfg, s))  # not donated: the same state is reused
    return timed(step, state, repeats=repeats, warmup=False)


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", jax.__version__),
        "device_kind": jax.devices()[0].device_kind,
        "devices": jax.device_count(),
        "python": platform.python_version(),
    }


def run(smoke: bool, repeats: int, per_call: int = 3) -> dict:
    if smoke:
        paper = preset("tiny", transition_batch_size=16, policy_batch_size=16, transition_batches=2, policy_batches=2)
        n_envs, mm, per_call = 16, 256, 1
    else:
        paper, n_envs, mm = preset("paper"), 1024, 2048
    w50 = dataclasses.replace(paper, transition_window=50, policy_rollouts=1)
    res: dict = {"smoke": smoke, "repeats": repeats, "batches_per_call": per_call, "machine": machine()}
    res["fp32_peak_gflops"] = matmul_peak(jnp.float32, mm, repeats)
    res["bf16_peak_gflops"] = matmul_peak(jnp.bfloat16, mm, repeats)
    st = tr.init_train_state(paper, jax.random.PRNGKey(0))
    res["env_steps_per_s"] = env_throughput(paper, n_envs, RandomController(), (), repeats)["steps_per_s"]
    res["env_steps_per_s_with_policy"] = env_throughput(
        paper, n_envs, policy_controller(paper, False), st.policy_params, repeats
    )["steps_per_s"]
    detail = {}
    for dtype, dname in (("float32", ""), ("bfloat16", "_bf16")):
        for wname, base in (("", paper), ("_window50", w50)):
            cfg, name = dataclasses.replace(base, matmul_dtype=dtype), wname + dname
            b = batch_times(cfg, repeats, per_call)
            for alg, gflop in (("alg2", flops.alg2_batch(cfg)), ("alg3", flops.alg3_batch(cfg))):
                res[f"{alg}_batch_s{name}"], detail[f"{alg}{name}"] = b[alg]["median"], b[alg]
                res[f"{alg}_gflop{wname}"] = gflop / 1e9
                res[f"{alg}_fraction_of_fp32_peak{name}"] = gflop / 1e9 / b[alg]["median"] / res["fp32_peak_gflops"]
    it_repeats = repeats if smoke else max(1, repeats // 3)
    for cfg, name in (
        (paper, ""),
        (w50, "_window50"),
        (dataclasses.replace(w50, matmul_dtype="bfloat16"), "_window50_bf16"),
    ):
        it = iteration_time(cfg, it_repeats)
        res[f"iteration_s{name}"], detail[f"iteration{name}"] = it["median"], it
        res[f"paper_run_s_extrapolated{name}"] = it["median"] * paper.iterations
    res["compile_s"] = detail["iteration"]["compile_s"]
    ctrl = policy_controller(paper, True)
    sweep = jax.jit(lambda p: gamma_sweep(jax.random.PRNGKey(0), ctrl, p, paper.env_params(), sweep_gammas()))
    res["gamma_sweep_s"] = timed(sweep, st.policy_params, repeats=repeats)["median"]
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res["detail"] = detail
    return res


KEYS = (
    "env_steps_per_s",
    "env_steps_per_s_with_policy",
    "alg2_batch_s",
    "alg3_batch_s",
    "alg2_batch_s_window50",
    "alg3_batch_s_window50",
    "iteration_s",
    "iteration_s_window50",
    "paper_run_s_extrapolated",
    "fp32_peak_gflops",
    "bf16_peak_gflops",
    "alg2_fraction_of_fp32_peak",
    "alg3_fraction_of_fp32_peak",
    "compile_s",
    "peak_rss_mb",
    "gamma_sweep_s",
)
EXTRA_KEYS = (
    "alg2_batch_s_bf16",
    "alg3_batch_s_bf16",
    "alg2_fraction_of_fp32_peak_bf16",
    "alg3_fraction_of_fp32_peak_bf16",
    "alg2_batch_s_window50_bf16",
    "alg3_batch_s_window50_bf16",
    "alg2_fraction_of_fp32_peak_window50",
    "alg3_fraction_of_fp32_peak_window50",
    "iteration_s_window50_bf16",
    "paper_run_s_extrapolated_window50",
    "paper_run_s_extrapolated_window50_bf16",
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--smoke", action="store_true", help="tiny shapes, one repeat: checks the harness, not speed")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per figure (default 5; smoke 1)")
    p.add_argument("--batches-per-call", type=int, default=3, help="Algorithm 2/3 batches per timed call")
    p.add_argument("--out", type=Path, default=Path(__file__).with_name("results.json"))
    args = p.parse_args(argv)
    if args.batches_per_call < 1:
        p.error(f"--batches-per-call must be >= 1, got {args.batches_per_call}")
    repeats = args.repeats or (1 if args.smoke else 5)
    res = run(args.smoke, repeats, args.batches_per_call)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    width = max(map(len, KEYS + EXTRA_KEYS))
    for k in KEYS + EXTRA_KEYS:
        print(f"{k:<{width}}  {res[k]:>14.4g}")
    print(f"machine: {res['machine']}\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
