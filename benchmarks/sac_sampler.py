#!/usr/bin/env python
"""SAC's cost per gradient step with rejax's replay sampler and with ``jaxtp.baselines.rl_sac``'s.

    .venv/bin/python benchmarks/sac_sampler.py [--buffer 300000] [--rows 6] [--iterations 40]

rejax 0.1.3 samples each minibatch without replacement (``jax.random.choice(replace=False, p=...)``,
a sort over the whole buffer); ``rl_sac.SAC`` samples uniformly with replacement. Both train the
task config of ``jaxtp.baselines.rl_train`` (``--epochs`` gradient steps per iteration) for
``--iterations`` iterations on ``--rows`` vmapped agents with a ``--buffer``-entry buffer, learning
from the first step (``fill_buffer=0``). Each figure is the median of ``--repeats`` calls after one
compiling call; prints JSON ``{"rejax_ms_per_grad_step", "uniform_ms_per_grad_step", "speedup", ...}``
(milliseconds per gradient step of all rows together). Needs the ``rl`` extra.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import rejax

from jaxtp.baselines import rl_sac, rl_train


def ms_per_grad_step(cls, buffer: int, rows: int, iterations: int, epochs: int, repeats: int) -> float:
    """Median milliseconds per gradient step (all ``rows`` together) of ``cls`` training."""
    steps = rl_train.config_of("sac")["num_envs"] * iterations
    ours = rl_train.make_algo("sac", steps, points=1, fill_buffer=0, num_epochs=epochs).replace(buffer_size=buffer)
    algo = cls(**{f.name: getattr(ours, f.name) for f in dataclasses.fields(ours)})  # same fields, cls's buffer
    train = jax.jit(jax.vmap(lambda k: algo.replace(eval_callback=lambda a, ts, r: ts.global_step).train(k)))
    keys = jax.random.split(jax.random.PRNGKey(0), rows)
    jax.block_until_ready(train(keys))  # compiles
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(train(keys))
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times) / (iterations * epochs)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--buffer", type=int, default=300_000, help="replay buffer entries (default 300000)")
    p.add_argument("--rows", type=int, default=6, help="vmapped agents (default 6: 3 seeds x 2 target kinds)")
    p.add_argument("--iterations", type=int, default=40, help="training iterations per timed call")
    p.add_argument("--epochs", type=int, default=8, help="gradient steps per iteration (default 8)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per figure (default 3)")
    args = p.parse_args(argv)
    for name in ("buffer", "rows", "iterations", "epochs", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    shape = (args.buffer, args.rows, args.iterations, args.epochs, args.repeats)
    rejax_ms = ms_per_grad_step(rejax.SAC, *shape)
    uniform_ms = ms_per_grad_step(rl_sac.SAC, *shape)
    out = {
        "rejax_ms_per_grad_step": rejax_ms,
        "uniform_ms_per_grad_step": uniform_ms,
        "speedup": rejax_ms / uniform_ms,
        "buffer": args.buffer,
        "rows": args.rows,
        "batch_size": rl_train.config_of("sac")["batch_size"],
        "device": f"{jax.default_backend()}:{jax.devices()[0].device_kind}",
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
