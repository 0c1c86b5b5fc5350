"""``gru_scan`` (hand-written backward pass) against scanning ``FusedGRUCell`` with autodiff."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp.models import FusedGRUCell
from jaxtp.models.gru_scan import gru_scan

H, N_IN, B, T = 32, 6, 5, 12


def _setup(dtype=jnp.float32, seed=0):
    k_p, k_n, k_x, k_h, k_t = jax.random.split(jax.random.PRNGKey(seed), 5)
    cell = FusedGRUCell(H, N_IN, dtype=dtype)
    params = cell.init(k_p, jnp.zeros((1, H)), jnp.zeros((1, N_IN)))["params"]
    # every leaf random, biases included (their init is zero, which would hide bias mistakes)
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(k_n, len(leaves))
    params = jax.tree.unflatten(tree, [x + 0.3 * jax.random.normal(k, x.shape) for k, x in zip(keys, leaves)])
    x = jax.random.normal(k_x, (T, B, N_IN))
    h0 = 0.5 * jax.random.normal(k_h, (B, H))
    target = jax.random.normal(k_t, (T, B, H))
    return cell, params, h0, x, target


def _cell_scan(cell, params, h0, x):
    def step(h, x_t):
        h, _ = cell.apply({"params": params}, h, x_t)
        return h, h

    return jax.lax.scan(step, h0, x)[1]


def _loss(run, target):
    # weights per step and unit, so every output's cotangent differs
    w = jnp.linspace(0.5, 1.5, T)[:, None, None]
    return lambda p, h0, x: jnp.sum(w * (run(p, h0, x) - target) ** 2)


def test_gru_scan_forward_equals_the_cell_scanned():
    cell, params, h0, x, _ = _setup()
    hs = gru_scan(params, h0, x)
    chex.assert_shape(hs, (T, B, H))
    chex.assert_type(hs, jnp.float32)
    np.testing.assert_allclose(hs, _cell_scan(cell, params, h0, x), atol=1e-6)


@pytest.mark.parametrize(
    "x_shape, h0_shape, needle",
    [
        ((B, T, N_IN + 1), (B, H), "x must be"),
        ((B, N_IN), (B, H), "x must be"),
        ((T, B, N_IN), (B + 1, H), "h0 must be"),
    ],
)
def test_gru_scan_rejects_bad_shapes_naming_them(x_shape, h0_shape, needle):
    _, params, _, _, _ = _setup()
    with pytest.raises(ValueError, match=needle) as err:
        gru_scan(params, jnp.zeros(h0_shape), jnp.zeros(x_shape))
    assert str(tuple(x_shape if needle.startswith("x") else h0_shape)) in str(err.value)


def test_gru_scan_gradients_equal_autodiff_of_the_cell():
    cell, params, h0, x, target = _setup()

    def grad(run):
        return jax.grad(_loss(run, target), argnums=(0, 1, 2))(params, h0, x)

    mine = grad(gru_scan)
    ref = grad(lambda p, h, xx: _cell_scan(cell, p, h, xx))
    chex.assert_trees_all_equal_shapes_and_dtypes(mine, ref)
    for path, a, b in zip(
        jax.tree_util.tree_flatten_with_path(ref)[0], jax.tree.leaves(ref), jax.tree.leaves(mine), strict=True
    ):
        assert float(jnp.abs(a).max()) > 1e-3, path  # every gradient is really exercised
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5, err_msg=jax.tree_util.keystr(path[0]))


def test_gru_scan_gradient_matches_finite_differences():
    """Independent of JAX's autodiff: a directional derivative by central differences (float64)."""
    with jax.enable_x64(True):
        params, h0, x, target = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), _setup(seed=1)[1:])

        def f(p):
            return _loss(gru_scan, target)(p, h0, x)

        g = jax.grad(f)(params)
        direction = jax.tree.map(lambda a: jax.random.normal(jax.random.PRNGKey(7), a.shape, a.dtype), params)
        eps = 1e-5

        def shift(s):
            return jax.tree.map(lambda p, d: p + s * eps * d, params, direction)

        fd = (f(shift(1.0)) - f(shift(-1.0))) / (2 * eps)
        analytic = sum(jnp.vdot(a, d) for a, d in zip(jax.tree.leaves(g), jax.tree.leaves(direction)))
        assert abs(float(fd)) > 1.0
        np.testing.assert_allclose(analytic, fd, rtol=1e-6)


@pytest.mark.slow  # its own compile; keeps the fast set small
def test_gru_scan_bfloat16_stays_close_to_float32():
    cell, params, h0, x, target = _setup()
    hs16 = gru_scan(params, h0, x, jnp.bfloat16)
    chex.assert_type(hs16, jnp.float32)
    np.testing.assert_allclose(hs16, gru_scan(params, h0, x), atol=0.05)
    # the bf16 forward is the bf16 cell's forward
    np.testing.assert_allclose(hs16, _cell_scan(FusedGRUCell(H, N_IN, dtype=jnp.bfloat16), params, h0, x), atol=1e-5)
    g32 = jax.grad(_loss(gru_scan, target))(params, h0, x)
    g16 = jax.grad(_loss(lambda p, h, xx: gru_scan(p, h, xx, jnp.bfloat16), target))(params, h0, x)
    for a, b in zip(jax.tree.leaves(g32), jax.tree.leaves(g16)):
        rel = float(jnp.linalg.norm(b - a) / jnp.linalg.norm(a))
        assert rel < 0.05, rel
