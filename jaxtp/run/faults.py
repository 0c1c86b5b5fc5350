"""Test-only fault injection, switched on by the environment variable ``JAXTP_FAULT``.

``JAXTP_FAULT`` holds comma-separated ``<kind>:<iterations>`` items; ``<iterations>`` is ``I``
(iteration ``I`` only, 1-based), ``I-J`` (``I`` to ``J``) or ``I+`` (``I`` and every later one):

- ``nan_transition_grad`` / ``nan_policy_grad``: every update of that model in those iterations
  gets NaN gradients while its loss stays finite;
- ``nan_transition_loss`` / ``nan_policy_loss``: the loss itself (and so its gradient) is NaN;
- ``kill_in_checkpoint``: the process SIGKILLs itself while writing that iteration's checkpoint
  (after the files are written, before the rename that publishes them);
- ``enospc_checkpoint``: writing that iteration's checkpoint fails with ``OSError(ENOSPC)``
  (after the files are written, before they are published; nothing of it remains).

Only ``jaxtp.run.runner`` reads the variable, once per ``run_training``, and turns it into two
explicit hooks: ``loss_hook`` (a hashable ``LossFaults``, passed to ``jaxtp.train.jit_iteration``
and part of its cache key) and ``before_publish`` (a ``CheckpointFaults``, passed to
``jaxtp.run.checkpoint.save``). Without faults both are None and the traced program is the
plain one. Example: ``JAXTP_FAULT=nan_policy_loss:3+ python scripts/train.py --preset tiny --out /tmp/r``.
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


def from_environment() -> tuple[str, tuple[Fault, ...]]:
    """``(value, faults)`` of ``JAXTP_FAULT`` now (``("", ())`` when unset)."""
    text = os.environ.get(ENV, "")
    return text, parse(text)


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


@dataclasses.dataclass(frozen=True)
class LossFaults:
    """A ``jaxtp.train.LossHook``: ``hook(model, loss, iteration) -> loss`` with this model's
    ``nan_*`` faults applied in the (traced, 1-based) ``iteration``. Frozen and compared by
    value, so equal fault sets share one compiled iteration."""

    faults: tuple[Fault, ...]

    def __call__(self, model: str, loss: jax.Array, iteration: jax.Array) -> jax.Array:
        loss_faults = tuple(f for f in self.faults if f.kind == f"nan_{model}_loss")
        grad_faults = tuple(f for f in self.faults if f.kind == f"nan_{model}_grad")
        nan = jnp.float32(jnp.nan)
        if loss_faults:  # multiply (a where() would give a zero, finite gradient)
            loss = loss * jnp.where(_traced_hits(loss_faults, iteration), nan, 1.0).astype(loss.dtype)
        if grad_faults:
            loss = _poison_grad(loss, jnp.where(_traced_hits(grad_faults, iteration), nan, 1.0).astype(loss.dtype))
        return loss


@dataclasses.dataclass(frozen=True)
class CheckpointFaults:
    """A ``before_publish(iteration)`` hook for ``jaxtp.run.checkpoint.save``: ``enospc_checkpoint``
    raises ``OSError(ENOSPC)``, ``kill_in_checkpoint`` SIGKILLs the process."""

    faults: tuple[Fault, ...]

    def __call__(self, iteration: int) -> None:
        hit = {f.kind for f in self.faults if f.hits(int(iteration))}
        if "enospc_checkpoint" in hit:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC) + f" (injected by {ENV})")
        if "kill_in_checkpoint" in hit:
            os.kill(os.getpid(), signal.SIGKILL)


def loss_hook(faults: tuple[Fault, ...]) -> LossFaults | None:
    """The loss hook of the ``nan_*`` faults among ``faults``; None when there are none."""
    nan = tuple(f for f in faults if f.kind.startswith("nan_"))
    return LossFaults(nan) if nan else None


def before_publish(faults: tuple[Fault, ...]) -> CheckpointFaults | None:
    """The checkpoint hook of the checkpoint faults among ``faults``; None when there are none."""
    ckpt = tuple(f for f in faults if f.kind.endswith("_checkpoint"))
    return CheckpointFaults(ckpt) if ckpt else None
