"""Test-only fault switches, set through the environment variable ``JAXTP_FAULT``.

``JAXTP_FAULT`` holds comma-separated ``<kind>:<iterations>`` items; ``<iterations>`` is ``I``
(iteration ``I`` only, 1-based), ``I-J`` (``I`` to ``J``) or ``I+`` (``I`` and every later one):

- ``nan_transition_grad`` / ``nan_policy_grad``: every update of that model in those iterations
  gets NaN gradients while its loss stays finite;
- ``nan_transition_loss`` / ``nan_policy_loss``: the loss itself (and so its gradient) is NaN;
- ``kill_in_checkpoint``: the process SIGKILLs itself while writing that iteration's checkpoint
  (after the files are written, before the rename that publishes them);
- ``enospc_checkpoint``: writing that iteration's checkpoint fails with ``OSError(ENOSPC)``.

The ``nan_*`` switches are read when the iteration is traced (``jaxtp.train.jit_iteration``
compiles once per config and process: set the variable before the first iteration); without
them the traced program is unchanged. The others are read when the checkpoint is written.
Example: ``JAXTP_FAULT=nan_policy_loss:3+ python scripts/train.py --preset tiny --out /tmp/r``.
"""

from __future__ import annotations

import dataclasses
import errno
import os
import signal

import jax
import jax.numpy as jnp

from jaxtp.validation import ConfigError

ENV = "JAXTP_FAULT"
MODELS = ("transition", "policy")
KINDS = tuple(f"nan_{m}_{w}" for m in MODELS for w in ("grad", "loss")) + ("kill_in_checkpoint", "enospc_checkpoint")


@dataclasses.dataclass(frozen=True)
class Fault:
    kind: str
    first: int  # 1-based iteration
    last: int | None  # None: forever

    def hits(self, iteration: int) -> bool:
        return self.first <= iteration and (self.last is None or iteration <= self.last)


def parse(text: str) -> tuple[Fault, ...]:
    """The faults of a ``JAXTP_FAULT`` value; ``ConfigError`` for a malformed one."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        kind, _, when = item.partition(":")
        if kind not in KINDS:
            raise ConfigError(f"{ENV}: unknown fault {kind!r} in {text!r}; known: {', '.join(KINDS)}")
        try:
            if when.endswith("+"):
                first, last = int(when[:-1]), None
            elif "-" in when:
                a, b = when.split("-", 1)
                first, last = int(a), int(b)
            else:
                first = last = int(when)
        except ValueError:
            raise ConfigError(f"{ENV}: {item!r} needs iterations as I, I-J or I+") from None
        if first < 1 or (last is not None and last < first):
            raise ConfigError(f"{ENV}: bad iteration range in {item!r}")
        out.append(Fault(kind, first, last))
    return tuple(out)


def active(kind: str) -> tuple[Fault, ...]:
    """The configured faults of ``kind`` (read from the environment now)."""
    return tuple(f for f in parse(os.environ.get(ENV, "")) if f.kind == kind)


def hits(kind: str, iteration: int) -> bool:
    return any(f.hits(int(iteration)) for f in active(kind))


def _traced_hits(faults: tuple[Fault, ...], iteration):
    """Whether traced ``iteration`` (1-based) falls in any of ``faults``."""
    on = jnp.zeros(jnp.shape(iteration), bool)
    for f in faults:
        hit = iteration >= f.first
        if f.last is not None:
            hit = hit & (iteration <= f.last)
        on = on | hit
    return on


@jax.custom_vjp
def _poison_grad(x, scale):
    return x


def _poison_fwd(x, scale):
    return x, scale


def _poison_bwd(scale, g):
    return g * scale, jnp.zeros_like(scale)


_poison_grad.defvjp(_poison_fwd, _poison_bwd)


def wrap_loss(model: str, loss_fn, completed):
    """``loss_fn(params, key) -> (loss, aux)`` with this model's ``nan_*`` faults applied to the
    iteration after ``completed`` (``TrainState.iteration``); ``loss_fn`` itself when none is set."""
    grad_faults, loss_faults = active(f"nan_{model}_grad"), active(f"nan_{model}_loss")
    if not grad_faults and not loss_faults:
        return loss_fn

    def wrapped(params, key):
        loss, aux = loss_fn(params, key)
        iteration = completed + 1
        nan = jnp.float32(jnp.nan)
        if loss_faults:  # multiply (a where() would give a zero, finite gradient)
            loss = loss * jnp.where(_traced_hits(loss_faults, iteration), nan, 1.0).astype(loss.dtype)
        if grad_faults:
            loss = _poison_grad(loss, jnp.where(_traced_hits(grad_faults, iteration), nan, 1.0).astype(loss.dtype))
        return loss, aux

    return wrapped


def checkpoint_write(iteration: int, stage: str) -> None:
    """Runtime faults inside ``jaxtp.checkpoint.save``: ``stage`` is ``"write"`` (before the files
    are written) or ``"publish"`` (written, not yet renamed into place)."""
    if stage == "write" and hits("enospc_checkpoint", iteration):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC) + f" (injected by {ENV})")
    if stage == "publish" and hits("kill_in_checkpoint", iteration):
        os.kill(os.getpid(), signal.SIGKILL)


def configured() -> tuple[Fault, ...]:
    """Every fault in ``JAXTP_FAULT`` (``ConfigError`` when malformed)."""
    return parse(os.environ.get(ENV, ""))
