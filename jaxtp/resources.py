"""What a training config will cost, estimated before anything is allocated or compiled.

``estimate(cfg, n_seeds) -> Estimate``: the peak resident memory from named terms (the runtime,
the episode memory, parameters with Adam state and the evaluation episodes, plus the larger of
the activations of one Algorithm 2 and one Algorithm 3 batch, which never coexist), the FLOPs
of one iteration (``jaxtp.flops``) and the time of one iteration, ``FLOPs / peak + sequential
steps x step cost``. ``check_fits`` refuses a config whose peak exceeds the memory available
(``/proc/meminfo`` MemAvailable and the address-space limit, or ``$JAXTP_MEMORY_AVAILABLE``) or
whose time exceeds ``$JAXTP_TIME_LIMIT_S``, naming the biggest term. Pure Python: no JAX import.

The constants are measured on the development machine (2 vCPU Xeon, jax 0.10.2): the runtime
is the peak RSS of a ``tiny`` run that compiles its programs (whose arrays are a few MB), the throughput the paper
iteration's (17.6 TFLOP in 115 s, ``benchmarks/results.json``), the step cost a ``tiny``
iteration's (4490 sequential scan steps in 0.28 s). ``tests/test_resources.py`` holds the
estimate against measured peak RSS (README: within a factor 1.5); for the paper preset it gives
3.1 GB and 118 s, where ``make bench`` measured a 3.1 GB peak and 115 s per iteration.
"""

from __future__ import annotations

import dataclasses
import os
import resource
from typing import Mapping

from jaxtp import flops
from jaxtp.config import TrainConfig
from jaxtp.validation import ConfigError, check_int_range, check_seed

# Python, JAX, XLA and compiling the programs: the peak RSS of a tiny run that compiles (no warm
# persistent compilation cache: 1.10-1.18 GB measured; with a warm cache it peaks at ~0.7 GB)
RUNTIME_BYTES = 1150 * 2**20
VM_OVERHEAD_BYTES = 2 * 2**30  # address space beyond RSS (VmPeak - peak RSS: 1.4 GB tiny, 1.8 GB mid-sized)
PEAK_FLOPS = 150e9  # achieved matmul throughput of a paper iteration ($JAXTP_GFLOPS overrides)
STEP_S = 60e-6  # cost of one sequential scan step, beyond its FLOPs
# Writing a checkpoint holds the state 5 times: the live arrays, their host bytes (tobytes), the
# msgpack buffer (grown by doubling) and the packed blob (measured: 4.7 copies of a 460 MB memory).
STATE_COPIES = 5
TRANSITION_ACTIVATIONS = 10  # floats saved per hidden unit and step for the backward pass (GRU gates, heads)
POLICY_ACTIVATIONS = 10  # the same per imagined step, for the transition and the policy
EVAL_EPISODES = 16  # 8 stationary and 8 moving targets
F32 = 4  # bytes
ENV_MEMORY = "JAXTP_MEMORY_AVAILABLE"
ENV_TIME = "JAXTP_TIME_LIMIT_S"
ENV_GFLOPS = "JAXTP_GFLOPS"

# term -> the flags that size it (for the refusal message)
_FLAGS = {
    "runtime": "nothing (the fixed cost of JAX and XLA)",
    "episode memory": "--memory-size, --episode-steps, --seeds",
    "parameters and Adam state": "--transition-hidden, --policy-hidden, --seeds",
    "transition batch activations": "--transition-batch-size, --transition-hidden, --episode-steps or "
    "--transition-window, --seeds",
    "policy batch activations": "--policy-batch-size, --policy-rollouts or --episode-steps / --warmup-steps, "
    "--unroll-steps, --seeds",
    "evaluation episodes": "--episode-steps, --seeds",
}


@dataclasses.dataclass(frozen=True)
class Estimate:
    """``peak_bytes`` from ``terms`` (name -> bytes; ``peak_bytes()``); ``iteration_flops``, the seconds of
    one iteration ``iteration_s`` and of the whole run ``run_s`` (``iterations`` of them)."""

    peak_bytes: int
    terms: Mapping[str, int]
    iteration_flops: int
    iteration_s: float
    iterations: int
    seeds: int

    @property
    def run_s(self) -> float:
        return self.iteration_s * self.iterations

    def biggest(self) -> tuple[str, int]:
        name = max(self.terms, key=lambda k: self.terms[k])
        return name, self.terms[name]

    def to_json(self) -> dict:
        return {
            "peak_bytes": int(self.peak_bytes),
            "terms": {k: int(v) for k, v in self.terms.items()},
            "iteration_flops": int(self.iteration_flops),
            "iteration_s": float(self.iteration_s),
            "iterations": int(self.iterations),
            "run_s": float(self.run_s),
            "seeds": int(self.seeds),
        }

    def lines(self) -> list[str]:
        out = [
            f"estimated peak memory {fmt_bytes(self.peak_bytes)} ({self.seeds} seed(s)):",
            *(f"  {k:<30} {fmt_bytes(v):>10}" for k, v in self.terms.items()),
            f"estimated time per iteration {fmt_s(self.iteration_s)} ({self.iteration_flops / 1e9:.3g} GFLOP at "
            f"{peak_flops() / 1e9:.0f} GFLOP/s plus the sequential steps); {self.iterations} iterations: "
            f"{fmt_s(self.run_s)} (compilation not included)",
        ]
        return out


def fmt_bytes(n: float) -> str:
    for unit, size in (("TB", 2**40), ("GB", 2**30), ("MB", 2**20), ("kB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def fmt_s(s: float) -> str:
    if s >= 86400 * 365:
        return f"{s / (86400 * 365):.3g} years"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    return f"{s:.3g} s"


def peak_flops() -> float:
    text = os.environ.get(ENV_GFLOPS)
    if not text:
        return PEAK_FLOPS
    try:
        value = float(text) * 1e9
    except ValueError:
        value = -1.0
    if not value > 0 or value == float("inf"):
        raise ConfigError(f"{ENV_GFLOPS} must be a positive number of GFLOP/s, got {text!r}")
    return value


def _params(cfg: TrainConfig) -> int:
    """Parameter count of both models: every weight does one multiply-add (2 FLOPs) per step."""
    H = cfg.transition_hidden
    return (flops.gru_step(6, H) + flops.transition_head(H, H) + flops.policy_step(cfg)) // 2


def memory_terms(cfg: TrainConfig, n_seeds: int) -> dict[str, int]:
    """Bytes per term of the peak, for ``n_seeds`` seeds in one vmapped program."""
    S = max(n_seeds, 1)
    T, H, P = cfg.episode_steps, cfg.transition_hidden, cfg.policy_hidden
    episode_floats = (T + 1) * 8 + T * 2  # obs and target [T+1, 4], action [T, 2]
    steps = cfg.transition_window or T
    rollouts = cfg.policy_rollouts or len(cfg.rollout_starts)
    n_imagined = cfg.policy_batch_size * rollouts
    return {
        "runtime": RUNTIME_BYTES,
        "episode memory": S * STATE_COPIES * cfg.memory_size * episode_floats * F32,
        "parameters and Adam state": S * STATE_COPIES * 3 * _params(cfg) * F32,
        "transition batch activations": S
        * cfg.transition_batch_size
        * (steps * H * TRANSITION_ACTIVATIONS + episode_floats)
        * F32,
        "policy batch activations": S
        * (n_imagined * cfg.unroll_steps * (H + P) * POLICY_ACTIVATIONS + cfg.policy_batch_size * episode_floats)
        * F32,
        "evaluation episodes": S * EVAL_EPISODES * (T + 1) * (episode_floats // (T + 1) + 3 * H) * F32,
    }


def sequential_steps(cfg: TrainConfig) -> int:
    """Scan steps one iteration runs one after another (forward and backward)."""
    steps = cfg.transition_window or cfg.episode_steps
    w, r, T = cfg.warmup_steps, cfg.unroll_steps, cfg.episode_steps
    evaluation = 2 * T + w + cfg.ar_horizon
    return cfg.transition_batches * 2 * steps + cfg.policy_batches * (w + 2 * r) + T + evaluation


TRAINING_ONLY = ("transition batch activations", "policy batch activations")


def peak_bytes(terms: Mapping[str, int]) -> int:
    """The resident terms plus the larger of the two batches' activations: Algorithm 2's batches
    are done (their buffers free) before Algorithm 3's start."""
    batches = [terms[k] for k in TRAINING_ONLY if k in terms]
    return sum(v for k, v in terms.items() if k not in TRAINING_ONLY) + max(batches, default=0)


def estimate(cfg: TrainConfig, n_seeds: int = 1, training: bool = True) -> Estimate:
    """The estimate for ``cfg`` with ``n_seeds`` seeds (validated here: int32, and the seeds'
    keys within 32 bits); ``training=False``: reading and evaluating a saved run (no batches)."""
    S = check_int_range("--seeds", n_seeds, 1, what="an integer of at least 1")
    check_seed("config field seed", cfg.seed, S)
    terms = memory_terms(cfg, S)
    if not training:
        terms = {k: v for k, v in terms.items() if k not in TRAINING_ONLY}
    peak = peak_bytes(terms)
    it_flops = S * (cfg.transition_batches * flops.alg2_batch(cfg) + cfg.policy_batches * flops.alg3_batch(cfg))
    it_s = it_flops / peak_flops() + sequential_steps(cfg) * STEP_S
    return Estimate(peak, terms, it_flops, it_s, cfg.iterations, S)


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def parse_bytes(text: str, name: str) -> int:
    """``"6000000000"``, ``"6G"``, ``"512M"`` as bytes."""
    raw = text.strip().upper().removesuffix("B")
    scale = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}.get(raw[-1:], 1)
    try:
        value = float(raw[:-1] if scale > 1 else raw) * scale
    except ValueError:
        value = -1.0
    if not 0 < value < 2**63:
        raise ConfigError(f"{name} must be a positive number of bytes (e.g. 8G), got {text!r}")
    return int(value)


def available_memory() -> tuple[int | None, str]:
    """``(bytes, where from)``: ``$JAXTP_MEMORY_AVAILABLE``, else the smaller of MemAvailable and
    the address-space limit (less the runtime's address space beyond its RSS)."""
    text = os.environ.get(ENV_MEMORY)
    if text:
        return parse_bytes(text, ENV_MEMORY), f"${ENV_MEMORY}"
    found = []
    mem = _meminfo_available()
    if mem is not None:
        found.append((mem, "MemAvailable in /proc/meminfo"))
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        found.append((max(soft - VM_OVERHEAD_BYTES, 0), "the address-space limit (ulimit -v)"))
    if not found:
        return None, "unknown"
    return min(found)


def time_limit() -> float | None:
    text = os.environ.get(ENV_TIME)
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ConfigError(f"{ENV_TIME} must be a positive number of seconds, got {text!r}")
    return value


def check_fits(est: Estimate, iterations_left: int | None = None) -> None:
    """Refuse (``ConfigError``) an estimate beyond the memory available, naming the biggest term
    and the flags that size it; or beyond ``$JAXTP_TIME_LIMIT_S`` for the iterations left."""
    avail, where = available_memory()
    if avail is not None and est.peak_bytes > avail:
        name, size = est.biggest()
        raise ConfigError(
            f"this config needs an estimated {fmt_bytes(est.peak_bytes)} of memory but {fmt_bytes(avail)} is "
            f"available ({where}); the biggest term is the {name}, {fmt_bytes(size)} (set by {_FLAGS[name]})"
        )
    limit = time_limit()
    left = est.iterations if iterations_left is None else iterations_left
    if limit is not None and est.iteration_s * left > limit:
        raise ConfigError(
            f"this run needs an estimated {fmt_s(est.iteration_s * left)} ({left} iterations of "
            f"{fmt_s(est.iteration_s)}) but ${ENV_TIME} allows {fmt_s(limit)}"
        )
