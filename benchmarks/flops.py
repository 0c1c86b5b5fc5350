"""The analytic FLOP counts live in ``jaxtp.flops`` (the resource estimate uses them too)."""

from jaxtp.flops import alg2_batch, alg3_batch, gru_step, policy_step, transition_head

__all__ = ["alg2_batch", "alg3_batch", "gru_step", "policy_step", "transition_head"]
