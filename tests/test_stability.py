"""The linearized closed loop (jaxtp.stability): one environment step, the characteristic cubic
of an isotropic gain, the LQR's margin, gains, saturation, and J's failure angles."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtp import stability as st
from jaxtp.baselines.lqr import LQRController
from jaxtp.envs import plane
from jaxtp.envs import targets as tg
from jaxtp.report.rotation_analysis import fail_angles


def rot(deg):
    return np.asarray(plane.rotation_matrix(deg), np.float64)


def isotropic(kx, kv, twist_x=0.0, twist_v=0.0):
    """``-[kx R(twist_x), kv R(twist_v)]`` as a ``[2, 4]`` gain."""
    return jnp.asarray(np.hstack([-kx * rot(twist_x), -kv * rot(twist_v)]), jnp.float32)


@pytest.mark.parametrize("gamma", [0.0, 37.0, -120.0])
def test_closed_loop_matrix_is_one_noise_free_step_of_the_task(gamma):
    params = plane.EnvParams(rotation_deg=gamma, action_map=np.array([[1.1, 0.2], [-0.3, 0.8]], np.float32))
    params = params.noise_free()
    rng = np.random.default_rng(0)
    gain = jnp.asarray(rng.normal(size=(2, 4)) * 0.5, jnp.float32)
    goal = jnp.array([0.3, -0.2])
    state = plane.init_state(goal + jnp.array([0.05, -0.03]), tg.stationary(goal), jnp.array([0.02, 0.04]))
    state = state.replace(acc=jnp.array([0.1, -0.05]))
    z = jnp.concatenate([state.pos - goal, state.vel, state.acc])
    u = gain @ z[:4]
    assert float(jnp.max(jnp.abs(u))) < params.u_max  # no clipping: the step is linear
    _, nxt, _ = plane.step(jax.random.PRNGKey(0), state, u, params)
    A = st.closed_loop_matrix(gain, params)
    chex.assert_shape(A, (6, 6))
    np.testing.assert_allclose(A @ z, jnp.concatenate([nxt.pos - goal, nxt.vel, nxt.acc]), atol=1e-6)


def cubic_roots(kx, kv, gamma, dt=0.02, kappa=5.0):
    """Eigenvalues of the loop with ``-[kx I, kv I]`` by hand: in complex coordinates ``M^T`` is
    ``c = e^{-i gamma}`` (and ``conj(c)``); ``lambda (lambda - 1)^2 = -kappa dt^2 c (kx + kv (lambda - 1)/dt)``."""
    out = []
    for c in (np.exp(-1j * np.deg2rad(gamma)), np.exp(1j * np.deg2rad(gamma))):
        out += list(np.roots([1.0, -2.0, 1.0 + kappa * dt * kv * c, kappa * c * (dt**2 * kx - dt * kv)]))
    return np.sort(np.abs(out))


@pytest.mark.parametrize("kx,kv,gamma", [(3.16, 1.5, 0.0), (3.16, 1.5, 50.0), (8.0, 1.5, -30.0), (20.0, 0.5, 10.0)])
def test_eigenvalues_of_an_isotropic_gain_are_the_roots_of_its_cubic(kx, kv, gamma):
    A = st.closed_loop_matrix(isotropic(kx, kv), plane.EnvParams(rotation_deg=gamma))
    np.testing.assert_allclose(
        np.sort(np.abs(np.linalg.eigvals(np.asarray(A, np.float64)))), cubic_roots(kx, kv, gamma), rtol=1e-4
    )


def margin_by_hand(kx, kv):
    """Bisection of the cubic's largest root modulus = 1 on (0, 180)."""
    lo, hi = 0.0, 180.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cubic_roots(kx, kv, mid).max() < 1.0 else (lo, mid)
    return hi


def test_lqr_loses_stability_at_about_61_degrees_on_both_sides():
    K = LQRController.params()
    margin = np.asarray(st.stability_margin(-K, plane.EnvParams(), step_deg=0.25))
    by_hand = margin_by_hand(float(K[0, 0]), float(K[0, 2]))
    assert 60.0 < by_hand < 62.5
    np.testing.assert_allclose(margin, [-by_hand, by_hand], atol=0.3)
    assert float(st.spectral_radius(-K, plane.EnvParams())) < 1.0


@pytest.mark.parametrize("kx,kv", [(8.0, 1.6), (3.16, 3.0), (1.0, 0.5)])
def test_margin_matches_the_cubic_for_other_gains(kx, kv):
    margin = np.asarray(st.stability_margin(isotropic(kx, kv), plane.EnvParams(), step_deg=0.25))
    np.testing.assert_allclose(margin, [-margin_by_hand(kx, kv), margin_by_hand(kx, kv)], atol=0.3)


def test_a_twisted_gain_shifts_both_margins_by_its_twist():
    K = LQRController.params()
    kx, kv = float(K[0, 0]), float(K[0, 2])
    base = np.asarray(st.stability_margin(isotropic(kx, kv), plane.EnvParams()))
    twisted = np.asarray(st.stability_margin(isotropic(kx, kv, 20.0, 20.0), plane.EnvParams()))
    # M^T G = -k R(-gamma) R(phi): stable where phi - gamma is within the untwisted margin.
    np.testing.assert_allclose(twisted, base + 20.0, atol=0.3)


def test_a_loop_unstable_at_zero_rotation_has_no_margin():
    gain = isotropic(400.0, 0.1)
    assert float(st.spectral_radius(gain, plane.EnvParams())) > 1.0
    np.testing.assert_array_equal(np.asarray(st.stability_margin(gain, plane.EnvParams())), [0.0, 0.0])


def test_controller_gain_of_the_lqr_is_minus_K_and_zero_where_it_saturates():
    K = LQRController.params()
    target = jnp.array([0.2, 0.1, 0.0, 0.0])
    small = st.controller_gain(LQRController(), K, target + jnp.array([0.01, -0.02, 0.0, 0.03]), target)
    np.testing.assert_allclose(small, -K, rtol=1e-6)
    far = st.controller_gain(LQRController(), K, target + jnp.array([0.9, 0.0, 0.0, 0.0]), target)
    np.testing.assert_allclose(far[0], 0.0)  # u_1 is clipped at -1
    np.testing.assert_allclose(far[1], -K[1], rtol=1e-6)


def test_gain_summary_recovers_the_restoring_gains_and_their_twists():
    s = st.gain_summary(isotropic(7.0, 1.2, 15.0, -40.0))
    np.testing.assert_allclose(
        [s["k_x"], s["twist_x_deg"], s["twist_v_deg"]], [7.0 * np.cos(np.deg2rad(15.0)), 15.0, -40.0], rtol=1e-5
    )
    np.testing.assert_allclose(s["k_v"], 1.2 * np.cos(np.deg2rad(-40.0)), rtol=1e-5)


def test_saturation_fraction_counts_steps_with_a_component_at_the_bound():
    actions = jnp.array([[[0.0, 1.0], [0.5, -0.3], [-0.995, 0.2], [0.98, 0.98]]])  # [1, T=4, 2]
    np.testing.assert_allclose(st.saturation_fraction(actions, 1.0), [0.5])
    np.testing.assert_allclose(st.saturation_fraction(actions, 1.0, level=0.9), [0.75])


def test_fail_angles_interpolate_where_J_reaches_twice_its_value_at_zero():
    gammas = np.array([-20.0, -10.0, 0.0, 10.0, 20.0])
    lo, hi = fail_angles(gammas, np.array([5.0, 1.0, 1.0, 1.5, 3.0]))
    assert lo == pytest.approx(-12.5) and hi == pytest.approx(10.0 + 10.0 / 3)
    assert fail_angles(gammas, np.array([1.5, 1.2, 1.0, 1.1, 1.9])) == (-180.0, 180.0)
