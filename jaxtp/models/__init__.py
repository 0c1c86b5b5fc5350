"""Flax modules: the GRU transition model and the MLP / GRU policies."""

from jaxtp.models.gru import FusedGRUCell
from jaxtp.models.policy import PolicyController, PolicyGRU, PolicyMLP, make_policy, sample_action
from jaxtp.models.transition import TransitionModel, sample_next

__all__ = [
    "FusedGRUCell",
    "PolicyController",
    "PolicyGRU",
    "PolicyMLP",
    "TransitionModel",
    "make_policy",
    "sample_action",
    "sample_next",
]
