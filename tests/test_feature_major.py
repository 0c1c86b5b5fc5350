"""The feature-major bf16 path (``gru_fm``, ``transition_fm``, ``imagine_fm``) against the
straightforward one: autodiff of the batch-major Flax modules. Forward and every gradient, per
dtype. float32: the same arithmetic in another order, so tight tolerances. bfloat16: the large
dots round their inputs to 8 significant bits (relative error up to 2^-9 per operand, compounded
through the recurrence), so each gradient leaf is compared to float32 by relative norm."""

import dataclasses
from typing import cast

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import algorithms as alg
from jaxtp import imagine_fm
from jaxtp.config import preset
from jaxtp.memory import Episodes
from jaxtp.models import transition_fm
from jaxtp.models.gru_fm import linear, pack, unpack
from jaxtp.train import init_train_state

H, B, T = 24, 5, 9
CFG = preset(
    "tiny", transition_hidden=H, policy_hidden=H, episode_steps=24, warmup_steps=6, unroll_steps=5, ar_horizon=10
)
BF16_REL = 0.05  # relative norm error of a bf16 gradient leaf against float32


def _randomized(tree, key, scale):
    """Every leaf perturbed, biases included (their zero init would hide bias mistakes)."""
    leaves, treedef = jax.tree.flatten(tree)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(treedef, [x + scale * jax.random.normal(k, x.shape) for k, x in zip(keys, leaves)])


@pytest.fixture(scope="module")
def params():
    st = init_train_state(CFG, jax.random.PRNGKey(0))
    return _randomized(st.transition_params, jax.random.PRNGKey(1), 0.2), _randomized(
        st.policy_params, jax.random.PRNGKey(2), 0.1
    )


@pytest.fixture(scope="module")
def episodes():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(3), 3)
    n, L = 4, CFG.episode_steps
    obs = jnp.cumsum(0.05 * jax.random.normal(k1, (n, L + 1, 4)), axis=1)
    return Episodes(
        obs=obs,
        target=jax.random.uniform(k2, (n, L + 1, 4), minval=-0.7, maxval=0.7),
        action=jax.random.uniform(k3, (n, L, 2), minval=-1, maxval=1),
    )


def _leaves_close(mine, ref, rtol, atol):
    chex.assert_trees_all_equal_shapes_and_dtypes(mine, ref)
    for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(ref)[0], jax.tree.leaves(mine), strict=True):
        assert float(jnp.abs(a).max()) > 1e-4, path  # every gradient is really exercised
        np.testing.assert_allclose(b, a, rtol=rtol, atol=atol, err_msg=jax.tree_util.keystr(path))


def _leaves_rel(mine, ref, tol):
    for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(ref)[0], jax.tree.leaves(mine), strict=True):
        rel = float(jnp.linalg.norm(b - a) / jnp.linalg.norm(a))
        assert rel < tol, (jax.tree_util.keystr(path), rel)


def _seq_inputs():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(4), 3)
    x = jax.random.normal(k1, (T, B, 6))  # batch-major steps [T, B, in]
    h0 = 0.5 * jax.random.normal(k2, (B, H))
    w = jax.random.normal(k3, (T, B, 8))  # weights on the 8 head outputs, so each cotangent differs
    return h0, x, w


def _seq_reference(tparams, h0, x):
    """The straightforward path: the Flax cell and heads, batch-major, scanned step by step."""
    model = alg.transition_model(CFG)
    v = {"params": tparams}

    def step(h, x_t):
        h = cast(jax.Array, model.apply(v, h, x_t[:, :4], x_t[:, 4:], method=model.advance))
        mu, logvar = cast(tuple[jax.Array, jax.Array], model.apply(v, h, method=model.head))
        return h, jnp.concatenate([mu, logvar], -1)

    return jax.lax.scan(step, h0, x)[1]  # [T, B, 8]


def _seq_fm(tparams, h0, x, dtype):
    o = transition_fm.sequence(tparams, h0.T, jnp.swapaxes(x, 1, 2), dtype)
    mu, logvar = transition_fm.outputs(o, CFG.delta_scale)
    return jnp.swapaxes(jnp.concatenate([mu, logvar], 1), 1, 2)  # [T, B, 8]


def _seq_grads(run, tparams, h0, x, w):
    return jax.jit(jax.value_and_grad(lambda p, h: jnp.sum(w * jnp.tanh(run(p, h, x))), argnums=(0, 1)))(tparams, h0)


def test_sequence_forward_and_gradients_equal_autodiff_of_the_cell(params):
    tparams, _ = params
    h0, x, w = _seq_inputs()
    ref_out = _seq_reference(tparams, h0, x)
    chex.assert_shape(transition_fm.sequence(tparams, h0.T, jnp.swapaxes(x, 1, 2)), (T, 8, B))
    np.testing.assert_allclose(_seq_fm(tparams, h0, x, jnp.float32), ref_out, rtol=1e-5, atol=1e-6)
    (l_ref, g_ref) = _seq_grads(_seq_reference, tparams, h0, x, w)
    (l32, g32) = _seq_grads(lambda p, h, xx: _seq_fm(p, h, xx, jnp.float32), tparams, h0, x, w)
    np.testing.assert_allclose(l32, l_ref, rtol=1e-5)
    _leaves_close(g32, g_ref, rtol=1e-4, atol=1e-5)  # every weight, bias and the initial carry
    # bfloat16: forward within bf16 rounding of float32, each gradient leaf within BF16_REL
    np.testing.assert_allclose(_seq_fm(tparams, h0, x, jnp.bfloat16), ref_out, atol=0.05)
    (_, g16) = _seq_grads(lambda p, h, xx: _seq_fm(p, h, xx, jnp.bfloat16), tparams, h0, x, w)
    chex.assert_trees_all_equal_shapes_and_dtypes(g16, g_ref)
    _leaves_rel(g16, g_ref, BF16_REL)


def test_sequence_rejects_batch_major_inputs_naming_the_shape(params):
    tparams, _ = params
    with pytest.raises(ValueError, match=r"x must be \[T, 6, B\].*\(9, 5, 6\)"):
        transition_fm.sequence(tparams, jnp.zeros((H, B)), jnp.zeros((T, B, 6)))
    with pytest.raises(ValueError, match=r"h0 must be \[H, B\].*\(5, 24\)"):
        transition_fm.sequence(tparams, jnp.zeros((B, H)), jnp.zeros((T, 6, B)))


def test_linear_vjp_is_the_dot_gradient():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(5), 3)
    w, x, d = jax.random.normal(k1, (7, 3)), jax.random.normal(k2, (7, 11)), jax.random.normal(k3, (3, 11))

    def f(w, x):  # the weight enters as both layouts
        return jnp.sum(d * linear(w.T, w, x))

    g = jax.grad(f, argnums=(0, 1))(w, x)
    g_ref = jax.grad(lambda w, x: jnp.sum(d * (w.T @ x)), argnums=(0, 1))(w, x)
    _leaves_close(g, g_ref, rtol=1e-5, atol=1e-6)


def test_pack_stores_bf16_as_its_bits():
    x = jax.random.normal(jax.random.PRNGKey(6), (4, 9))
    p = pack(x, jnp.bfloat16)
    assert p.dtype == jnp.uint16
    np.testing.assert_array_equal(unpack(p), x.astype(jnp.bfloat16).astype(jnp.float32))
    assert pack(x, jnp.float32) is x


def _imagined(cfg, fm_path: bool):
    def loss(pp, tp, eps, key):
        if not fm_path:
            return alg.imagined_loss(pp, tp, cfg, eps, key)
        k_start, k_first, k_steps = jax.random.split(key, 3)
        win = alg.windows(eps, alg.rollout_starts(cfg, k_start, eps.obs.shape[0]), cfg.warmup_steps + cfg.unroll_steps)
        return imagine_fm.imagined_loss(pp, tp, cfg, win, k_first, k_steps)

    return jax.jit(jax.value_and_grad(loss))


def test_imagined_loss_feature_major_equals_the_batch_major_one(params, episodes):
    """Same keys, same draws, same equations: float32 equal to float tolerance, bf16 close."""
    tparams, pparams = params
    key = jax.random.PRNGKey(7)
    l_ref, g_ref = _imagined(CFG, fm_path=False)(pparams, tparams, episodes, key)
    l32, g32 = _imagined(CFG, fm_path=True)(pparams, tparams, episodes, key)
    np.testing.assert_allclose(l32, l_ref, rtol=1e-5)
    _leaves_close(g32, g_ref, rtol=1e-4, atol=1e-6)
    cfg16 = dataclasses.replace(CFG, matmul_dtype="bfloat16")
    assert alg.feature_major_policy(cfg16) and not alg.feature_major_policy(CFG)
    l16, g16 = _imagined(cfg16, fm_path=True)(pparams, tparams, episodes, key)
    np.testing.assert_allclose(l16, l_ref, rtol=0.02)
    _leaves_rel(g16, g_ref, BF16_REL)


def test_imagined_loss_with_a_velocity_gain_is_the_same_on_both_paths(params, episodes):
    tparams, pparams = params
    key = jax.random.PRNGKey(8)
    cfg = dataclasses.replace(CFG, velocity_gain=0.1)
    l_ref, _ = _imagined(cfg, fm_path=False)(pparams, tparams, episodes, key)
    l32, _ = _imagined(cfg, fm_path=True)(pparams, tparams, episodes, key)
    l0, _ = _imagined(CFG, fm_path=False)(pparams, tparams, episodes, key)
    np.testing.assert_allclose(l32, l_ref, rtol=1e-5)
    assert float(l_ref) > float(l0)  # the same draws, plus a weighted velocity error


def test_transition_loss_bf16_path_is_close_to_float32(params, episodes):
    tparams, _ = params
    cfg16 = dataclasses.replace(CFG, matmul_dtype="bfloat16")
    f = lambda cfg: jax.jit(jax.value_and_grad(lambda p: alg.transition_loss(p, cfg, episodes, None)[0]))  # noqa: E731
    (l32, g32), (l16, g16) = f(CFG)(tparams), f(cfg16)(tparams)
    np.testing.assert_allclose(l16, l32, rtol=0.02)
    _leaves_rel(g16, g32, BF16_REL)
