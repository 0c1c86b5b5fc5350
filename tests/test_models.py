"""The Flax modules: output and carry shapes (single and batched) of the transition model, both
policies and the GRU cell; the GRU cell against ``flax.linen.GRUCell``; the bounds of the heads."""

from __future__ import annotations

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.models import FusedGRUCell, PolicyController, PolicyGRU, PolicyMLP, TransitionModel, make_policy
from jaxtp.models.gru import from_flax_gru_params
from jaxtp.models.policy import LOG_STD_MAX, LOG_STD_MIN, sample_action
from jaxtp.models.transition import LOGVAR_MAX, LOGVAR_MIN, sample_next, soft_bound

H = 16
BATCHES = [(), (3, 2)]  # unbatched, and two batch axes


def _inputs(key, batch, *dims):
    keys = jax.random.split(key, len(dims))
    return [jax.random.normal(k, batch + (d,)) for k, d in zip(keys, dims)]


# ------------------------------------------------------------------------------------------
# Shapes


@pytest.mark.parametrize("batch", BATCHES)
def test_transition_model_shapes(batch):
    model = TransitionModel(hidden=H, dense=8)
    y, u = _inputs(jax.random.PRNGKey(0), batch, 4, 2)
    h0 = model.initialize_carry(batch)
    chex.assert_shape(h0, batch + (H,))
    params = model.init(jax.random.PRNGKey(1), h0, y, u)
    h1, (mu, logvar) = model.apply(params, h0, y, u)
    chex.assert_shape(h1, batch + (H,))
    chex.assert_shape([mu, logvar], batch + (4,))
    chex.assert_tree_all_finite((h1, mu, logvar))
    # advance + head is the same step, split in two
    h_adv = model.apply(params, h0, y, u, method=TransitionModel.advance)
    chex.assert_shape(h_adv, batch + (H,))
    mu2, logvar2 = model.apply(params, h_adv, method=TransitionModel.head)
    chex.assert_shape([mu2, logvar2], batch + (4,))
    np.testing.assert_allclose(np.asarray(h_adv), np.asarray(h1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(mu2), np.asarray(mu), atol=1e-6)
    np.testing.assert_allclose(np.asarray(logvar2), np.asarray(logvar), atol=1e-6)
    # the carry matters: a non-zero carry changes the prediction
    _, (mu3, _) = model.apply(params, h0 + 1.0, y, u)
    assert not np.allclose(mu3, mu)


def test_transition_model_is_per_example_over_a_batch():
    """A batched step equals the single steps (no mixing across the batch)."""
    model = TransitionModel(hidden=H, dense=8)
    y, u = _inputs(jax.random.PRNGKey(2), (4,), 4, 2)
    h = jax.random.normal(jax.random.PRNGKey(3), (4, H))
    params = model.init(jax.random.PRNGKey(1), h, y, u)
    hb, (mub, lvb) = model.apply(params, h, y, u)
    for i in range(4):
        hi, (mui, lvi) = model.apply(params, h[i], y[i], u[i])
        np.testing.assert_allclose(hi, hb[i], atol=1e-5)
        np.testing.assert_allclose(np.asarray(mui), np.asarray(mub)[i], atol=1e-5)
        np.testing.assert_allclose(np.asarray(lvi), np.asarray(lvb)[i], atol=1e-5)


@pytest.mark.parametrize("batch", BATCHES)
def test_policy_mlp_shapes(batch):
    model = PolicyMLP(hidden=H)
    x, tgt = _inputs(jax.random.PRNGKey(0), batch, 4, 4)
    carry = model.initialize_carry(batch)
    assert carry == ()
    params = model.init(jax.random.PRNGKey(1), carry, x, tgt)
    carry1, (mu, log_std) = model.apply(params, carry, x, tgt)
    assert carry1 == ()
    chex.assert_shape([mu, log_std], batch + (2,))
    assert np.all(np.abs(mu) <= 1.0)
    log_std = np.asarray(log_std)
    assert np.all((log_std >= LOG_STD_MIN) & (log_std <= LOG_STD_MAX))


@pytest.mark.parametrize("batch", BATCHES)
def test_policy_gru_shapes(batch):
    model = PolicyGRU(hidden=H)
    x, tgt = _inputs(jax.random.PRNGKey(0), batch, 4, 4)
    carry = model.initialize_carry(batch)
    chex.assert_shape(carry, batch + (H,))
    params = model.init(jax.random.PRNGKey(1), carry, x, tgt)
    carry1, (mu, log_std) = model.apply(params, carry, x, tgt)
    chex.assert_shape(carry1, batch + (H,))
    chex.assert_shape([mu, log_std], batch + (2,))
    assert not np.allclose(carry1, 0.0)  # the recurrent state moved
    _, (mu2, _) = model.apply(params, carry1, x, tgt)
    assert not np.allclose(mu2, mu)  # and it is used


@pytest.mark.parametrize("batch", BATCHES)
def test_fused_gru_cell_shapes(batch):
    cell = FusedGRUCell(H, 6)
    (x,) = _inputs(jax.random.PRNGKey(0), batch, 6)
    h = cell.initialize_carry(batch)
    chex.assert_shape(h, batch + (H,))
    params = cell.init(jax.random.PRNGKey(1), h, x)
    h1, out = cell.apply(params, h, x)
    chex.assert_shape([h1, out], batch + (H,))
    np.testing.assert_array_equal(h1, out)  # Flax convention: output = new carry


def test_make_policy_and_controller():
    assert isinstance(make_policy("mlp", 8), PolicyMLP)
    assert isinstance(make_policy("gru", 8), PolicyGRU)
    with pytest.raises(ValueError, match="lstm"):
        make_policy("lstm", 8)
    for arch, carry_shape in (("mlp", None), ("gru", (8,))):
        ctrl = PolicyController(arch, 8, deterministic=True)
        module = ctrl.module
        params = module.init(jax.random.PRNGKey(0), module.initialize_carry(()), jnp.zeros(4), jnp.zeros(4))["params"]
        carry = ctrl.init_carry(params)
        u, carry1 = ctrl.act(params, carry, jnp.ones(4), jnp.zeros(4), jax.random.PRNGKey(1))
        chex.assert_shape(u, (2,))
        if carry_shape is None:
            assert carry1 == ()
        else:
            chex.assert_shape(carry1, carry_shape)
        hash(ctrl)  # static argument of jit


# ------------------------------------------------------------------------------------------
# FusedGRUCell == flax.linen.GRUCell


def _random_flax_gru_params(key, n_in, h):
    """Flax GRUCell params with every leaf random (its own init has zero biases)."""
    flax_cell = nn.GRUCell(features=h)
    params = flax_cell.init(key, jnp.zeros((h,)), jnp.zeros((n_in,)))["params"]
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.fold_in(key, 1), len(leaves))
    leaves = [0.5 * jax.random.normal(k, x.shape) for k, x in zip(keys, leaves)]
    return flax_cell, jax.tree.unflatten(treedef, leaves)


def test_fused_gru_equals_flax_gru_single_step():
    n_in = 6
    flax_cell, p = _random_flax_gru_params(jax.random.PRNGKey(0), n_in, H)
    cell = FusedGRUCell(H, n_in)
    fused = {"params": from_flax_gru_params(p)}
    # the converted params have exactly the module's structure and shapes
    ref_shapes = jax.tree.map(jnp.shape, cell.init(jax.random.PRNGKey(0), jnp.zeros((H,)), jnp.zeros((n_in,))))
    assert jax.tree.map(jnp.shape, fused) == ref_shapes
    for batch in ((), (7,)):
        h = jax.random.normal(jax.random.PRNGKey(1), batch + (H,))
        x = jax.random.normal(jax.random.PRNGKey(2), batch + (n_in,))
        h_flax, _ = flax_cell.apply({"params": p}, h, x)
        h_fused, _ = cell.apply(fused, h, x)
        chex.assert_shape(h_fused, batch + (H,))
        np.testing.assert_allclose(h_fused, h_flax, atol=1e-5, rtol=0)
        assert not np.allclose(h_fused, h, atol=1e-3)  # a real update, not a pass-through


def test_fused_gru_equals_flax_gru_over_a_20_step_scan():
    n_in, B, L = 6, 5, 20
    flax_cell, p = _random_flax_gru_params(jax.random.PRNGKey(3), n_in, H)
    cell = FusedGRUCell(H, n_in)
    fused = {"params": from_flax_gru_params(p)}
    xs = jax.random.normal(jax.random.PRNGKey(4), (L, B, n_in))

    def run(step):
        def body(h, x):
            h, _ = step(h, x)
            return h, h

        return jax.lax.scan(body, jnp.zeros((B, H)), xs)[1]

    hs_flax = run(lambda h, x: flax_cell.apply({"params": p}, h, x))
    hs_fused = run(lambda h, x: cell.apply(fused, h, x))
    chex.assert_shape(hs_fused, (L, B, H))
    np.testing.assert_allclose(hs_fused, hs_flax, atol=1e-5, rtol=0)
    assert np.std(np.asarray(hs_fused[-1])) > 0.05


@pytest.mark.slow  # keeps the fast set small
def test_fused_gru_bfloat16_is_close_to_float32():
    n_in = 6
    _, p = _random_flax_gru_params(jax.random.PRNGKey(5), n_in, H)
    params = {"params": from_flax_gru_params(p)}
    h = jax.random.normal(jax.random.PRNGKey(6), (4, H))
    x = jax.random.normal(jax.random.PRNGKey(7), (4, n_in))
    h32, _ = FusedGRUCell(H, n_in).apply(params, h, x)
    h16, _ = FusedGRUCell(H, n_in, dtype=jnp.bfloat16).apply(params, h, x)
    assert h16.dtype == jnp.float32
    np.testing.assert_allclose(h16, h32, atol=0.05)


# ------------------------------------------------------------------------------------------
# Heads and sampling


def test_soft_bound_range_and_near_identity_inside():
    x = jnp.linspace(-100.0, 100.0, 2001)
    y = soft_bound(x, LOGVAR_MIN, LOGVAR_MAX)
    assert float(y.min()) >= LOGVAR_MIN and float(y.max()) <= LOGVAR_MAX
    assert np.all(np.diff(np.asarray(y)) >= 0)  # monotone
    inside = jnp.asarray([-10.0, -6.0, -3.0])
    np.testing.assert_allclose(soft_bound(inside, LOGVAR_MIN, LOGVAR_MAX), inside, atol=0.05)


def test_transition_logvar_head_is_bounded_for_huge_inputs():
    model = TransitionModel(hidden=H, dense=8)
    params = model.init(jax.random.PRNGKey(0), model.initialize_carry(()), jnp.zeros(4), jnp.zeros(2))
    _, lv = model.apply(params, 1e3 * jnp.ones(H), method=TransitionModel.head)
    lv = np.asarray(lv)
    assert np.all((lv >= LOGVAR_MIN) & (lv <= LOGVAR_MAX))


def test_transition_delta_scale_scales_mu_only():
    h = jax.random.normal(jax.random.PRNGKey(1), (3, H))
    m1, m2 = TransitionModel(H, 8, delta_scale=1.0), TransitionModel(H, 8, delta_scale=0.05)
    params = m1.init(jax.random.PRNGKey(0), m1.initialize_carry(()), jnp.zeros(4), jnp.zeros(2))
    mu1, lv1 = m1.apply(params, h, method=TransitionModel.head)
    mu2, lv2 = m2.apply(params, h, method=TransitionModel.head)
    np.testing.assert_allclose(mu2, 0.05 * mu1, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(lv2), np.asarray(lv1))


def test_sample_next_mean_and_spread():
    y = jnp.ones((20000, 4))
    mu = jnp.full((20000, 4), 0.5)
    logvar = jnp.full((20000, 4), jnp.log(0.04))  # std 0.2
    np.testing.assert_array_equal(sample_next(None, y, mu, logvar, sample=False), y + mu)
    x = sample_next(jax.random.PRNGKey(0), y, mu, logvar, sample=True)
    np.testing.assert_allclose(np.mean(x), 1.5, atol=0.01)
    np.testing.assert_allclose(np.std(x), 0.2, rtol=0.03)
    g = jax.grad(lambda m: sample_next(jax.random.PRNGKey(0), y, m, logvar, True).sum())(mu)
    np.testing.assert_allclose(g, 1.0)  # reparametrized: differentiable in the mean


def test_sample_action_clips_and_deterministic_is_the_mean():
    mu = jnp.asarray([[0.9, -0.9]] * 5000)
    log_std = jnp.zeros_like(mu)
    np.testing.assert_array_equal(sample_action(None, mu, log_std, 1.0, deterministic=True), mu)
    u = sample_action(jax.random.PRNGKey(0), mu, log_std, 1.0, deterministic=False)
    assert float(jnp.max(jnp.abs(u))) <= 1.0
    assert float(jnp.mean(u[:, 0] == 1.0)) > 0.3  # std 1 around 0.9: many samples clipped
    assert float(jnp.std(u[:, 0])) > 0.3
