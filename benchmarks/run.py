#!/usr/bin/env python
"""jaxtp benchmarks: ``make bench`` (full) or ``--smoke`` (seconds, small shapes, for CI).

Runs on whatever JAX sees (CPU, GPU; ``device`` in the results). Each figure is the median of
``--repeats`` timed calls after compilation (min and max kept); compile time is measured apart
(``lower().compile()``). The matmul peaks are best-of-N, sampled between the workloads
(``Peaks``), and the ``fraction_of_*_peak`` figures divide by them. Algorithm 2 and 3 batches are timed as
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

from jaxtp import flops
from jaxtp import memory as mem
from jaxtp import train as tr
from jaxtp.config import preset
from jaxtp.envs import plane
from jaxtp.evaluate import gamma_sweep, policy_controller, sweep_gammas
from jaxtp.rollout import rollout

try:  # the per-iteration warm-up cache (absent in older trees, which the harness also times)
    from jaxtp import warm_cache
except ImportError:
    warm_cache = None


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


class Peaks:
    """The fp32 and bf16 (f32 accumulation) matmul peaks as best-of-N: each ``sample()`` times
    every dot of ``shapes`` (``(M, K, N)``, plain ``[M, K] @ [K, N]`` layout) ``repeats`` times
    and keeps the best GFLOP/s. ``run`` samples between workloads, so a moment of contention on
    a shared machine lowers neither peak, and a workload's fraction of it cannot exceed 1."""

    def __init__(self, shapes, repeats: int):
        self.repeats, self.best, self.fns = repeats, {"float32": 0.0, "bfloat16": 0.0}, []
        for dtype in self.best:
            for m, k, n in shapes:
                a = jax.random.normal(jax.random.PRNGKey(0), (m, k)).astype(dtype)
                b = jax.random.normal(jax.random.PRNGKey(1), (k, n)).astype(dtype)
                f = jax.jit(lambda x, y: jnp.matmul(x, y, preferred_element_type=jnp.float32)).lower(a, b).compile()
                self.fns.append((dtype, 2 * m * k * n, f, a, b))

    def sample(self) -> None:
        for dtype, flop, f, a, b in self.fns:
            jax.block_until_ready(f(a, b))
            for _ in range(self.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(f(a, b))
                self.best[dtype] = max(self.best[dtype], flop / (time.perf_counter() - t0) / 1e9)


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
    ``per_call`` updates scanned in one call (as in training), divided by ``per_call``. The
    per-iteration warm-up cache (``jaxtp.warm_cache``, computed once per call) is timed apart
    and charged to each Algorithm 3 batch as ``1 / cfg.policy_batches`` of it, as in training."""
    n_pi = cfg.policy_batches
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
    wc = warm_cache  # None on trees without the cache (the harness also times older code)
    if wc is not None and wc.applies(cfg):
        cache = timed(jax.jit(lambda s: wc.compute(cfg, s.transition_params, s.memory)), state, repeats=repeats)
        t = out["alg3"]
        t.update(
            {k: t[k] - cache["median"] / per_call + cache["median"] / n_pi for k in ("median", "min", "max")},
            warm_cache_s=cache["median"],
        )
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


def device() -> str:
    """What JAX runs on: ``platform:device_kind xN``."""
    d = jax.devices()[0]
    return f"{d.platform}:{d.device_kind} x{jax.device_count()}"


def run(smoke: bool, repeats: int, per_call: int = 3) -> dict:
    if smoke:
        paper = preset("tiny", transition_batch_size=16, policy_batch_size=16, transition_batches=2, policy_batches=2)
        n_envs, shapes, per_call = 16, [(256, 256, 256)], 1
    else:
        paper, n_envs = preset("paper"), 1024
        H, B = paper.transition_hidden, paper.transition_batch_size
        shapes = [(512, 512, 512), (1024, 1024, 1024), (2048, 2048, 2048), (3 * H, H, B)]  # last: a GRU step's dot
    w50 = dataclasses.replace(paper, transition_window=50, policy_rollouts=1)
    res: dict = {
        "smoke": smoke,
        "repeats": repeats,
        "batches_per_call": per_call,
        "machine": machine(),
        "device": device(),
    }
    peaks = Peaks(shapes, repeats)
    peaks.sample()
    st = tr.init_train_state(paper, jax.random.PRNGKey(0))
    res["env_steps_per_s"] = env_throughput(paper, n_envs, RandomController(), (), repeats)["steps_per_s"]
    res["env_steps_per_s_with_policy"] = env_throughput(
        paper, n_envs, policy_controller(paper, False), st.policy_params, repeats
    )["steps_per_s"]
    detail, gflops = {}, {}
    for dtype, dname in (("float32", ""), ("bfloat16", "_bf16")):
        for wname, base in (("", paper), ("_window50", w50)):
            cfg, name = dataclasses.replace(base, matmul_dtype=dtype), wname + dname
            b = batch_times(cfg, repeats, per_call)
            peaks.sample()
            cached = warm_cache is not None
            for alg, gflop in (("alg2", flops.alg2_batch(cfg)), ("alg3", flops.alg3_batch(cfg, cached=cached))):
                res[f"{alg}_batch_s{name}"], detail[f"{alg}{name}"] = b[alg]["median"], b[alg]
                res[f"{alg}_gflop{wname}"] = gflop / 1e9
                gflops[f"{alg}{name}"] = gflop / 1e9 / b[alg]["median"]
    it_repeats = repeats if smoke else max(1, repeats // 3)
    for cfg, name in (
        (paper, ""),
        (dataclasses.replace(paper, matmul_dtype="bfloat16"), "_bf16"),
        (w50, "_window50"),
        (dataclasses.replace(w50, matmul_dtype="bfloat16"), "_window50_bf16"),
    ):
        it = iteration_time(cfg, it_repeats)
        peaks.sample()
        res[f"iteration_s{name}"], detail[f"iteration{name}"] = it["median"], it
        res[f"paper_run_s_extrapolated{name}"] = it["median"] * paper.iterations
    res["fp32_peak_gflops"], res["bf16_peak_gflops"] = peaks.best["float32"], peaks.best["bfloat16"]
    for key, g in gflops.items():  # against the peaks sampled across the whole run
        alg, name = key[:4], key[4:]
        res[f"{alg}_fraction_of_fp32_peak{name}"] = g / res["fp32_peak_gflops"]
        if name.endswith("_bf16"):
            res[f"{alg}_fraction_of_bf16_peak{name[:-5]}"] = g / res["bf16_peak_gflops"]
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
    "iteration_s_bf16",
    "paper_run_s_extrapolated_bf16",
    "alg2_fraction_of_bf16_peak",
    "alg3_fraction_of_bf16_peak",
    "alg2_fraction_of_bf16_peak_window50",
    "alg3_fraction_of_bf16_peak_window50",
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
    print(f"device: {res['device']}\nmachine: {res['machine']}\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
