"""The gymnax environment: API conformance, auto-reset, vmap over keys and params, and exact
agreement with ``jaxtp.envs.plane`` (trajectories for the same keys and actions, return = -J)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")

from jaxtp import evaluate as ev  # noqa: E402
from jaxtp.baselines.lqr import LQRController  # noqa: E402
from jaxtp.envs import plane  # noqa: E402
from jaxtp.envs.gymnax_env import PlaneGymnax, PlaneGymnaxParams, eval_starts, moving_params  # noqa: E402

T = plane.EnvParams().episode_steps


def _actions(key, n):
    return jax.random.uniform(key, (n, 2), minval=-1.2, maxval=1.2)  # some beyond u_max: clipped by both


def test_is_a_gymnax_environment_with_8d_observation_and_box_actions():
    env = PlaneGymnax()
    assert isinstance(env, gymnax.environments.environment.Environment)
    params = env.default_params
    assert isinstance(params.env, plane.EnvParams) and params.max_steps_in_episode == T
    obs_space, act_space = env.observation_space(params), env.action_space(params)
    assert isinstance(obs_space, gymnax.environments.spaces.Box) and obs_space.shape == (8,)
    assert isinstance(act_space, gymnax.environments.spaces.Box) and act_space.shape == (2,)
    assert float(act_space.low) == -1.0 and float(act_space.high) == 1.0
    assert np.all(np.asarray(obs_space.high) > 0) and np.allclose(obs_space.low, -np.asarray(obs_space.high))
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    chex.assert_shape(obs, (8,))
    # the last four entries are the target vector of the state
    np.testing.assert_allclose(obs[4:], plane.target_vector(state, params.env))
    assert bool(obs_space.contains(obs))
    assert PlaneGymnax(moving=True).default_params.env.moving_fraction == 1.0
    assert env.default_params.env.moving_fraction == 0.0


def test_step_env_is_plane_step_with_the_same_key():
    env, params = PlaneGymnax(), PlaneGymnaxParams()
    key = jax.random.PRNGKey(3)
    _, state = env.reset(key, params)
    u = jnp.array([0.4, -0.9])
    k = jax.random.PRNGKey(7)
    obs, nxt, reward, done, info = env.step_env(k, state, u, params)
    p_obs, p_nxt, dist = plane.step(k, state, u, params.env)
    np.testing.assert_array_equal(obs[:4], p_obs)
    chex.assert_trees_all_equal(nxt, p_nxt)
    assert float(reward) == pytest.approx(-params.env.dt * float(dist), rel=1e-6)
    assert not bool(done)
    # reward_scale multiplies the reward only: same observation and next state
    scaled = params.replace(reward_scale=100.0)
    s_obs, s_nxt, s_reward, _, _ = env.step_env(k, state, u, scaled)
    np.testing.assert_array_equal(s_obs, obs)
    chex.assert_trees_all_equal(s_nxt, nxt)
    assert float(s_reward) == pytest.approx(-100.0 * params.env.dt * float(dist), rel=1e-6)


def _scan_episode(env, params, key, actions):
    """One episode through gymnax's ``step`` (the key split as gymnax does it) in lax.scan."""
    obs0, state0 = env.reset(key, params)
    keys = jax.random.split(jax.random.fold_in(key, 1), actions.shape[0])

    def body(carry, xs):
        obs, st = carry
        k, u = xs
        obs, st, r, d, _ = env.step(k, st, u, params)
        return (obs, st), (obs, st.pos, r, d)

    return obs0, state0, keys, jax.lax.scan(body, (obs0, state0), (keys, actions))[1]


def test_trajectory_equals_plane_and_return_is_minus_J():
    env, params = PlaneGymnax(), PlaneGymnaxParams()
    key = jax.random.PRNGKey(11)
    actions = _actions(jax.random.PRNGKey(5), T)
    obs0, state0, keys, (obs, pos, rewards, dones) = jax.jit(_scan_episode, static_argnums=0)(env, params, key, actions)
    # reference: plane.reset with the same key and plane.step with gymnax's step keys
    p_obs0, st = plane.reset(key, params.env)
    np.testing.assert_array_equal(obs0[:4], p_obs0)

    def ref_step(st, xs):
        k, u = xs
        o, st, d = plane.step(jax.random.split(k)[0], st, u, params.env)
        return st, (o, st.pos, d)

    _, (ref_obs, ref_pos, dists) = jax.jit(lambda st: jax.lax.scan(ref_step, st, (keys, actions)))(st)
    np.testing.assert_allclose(pos[:-1], ref_pos[:-1], rtol=0, atol=1e-6)  # the last step auto-resets
    np.testing.assert_allclose(obs[:-1, :4], ref_obs[:-1], rtol=0, atol=1e-6)
    J = params.env.dt * float(np.sum(dists))
    assert float(jnp.sum(rewards)) == pytest.approx(-J, rel=1e-5)
    assert np.asarray(dones).tolist() == [False] * (T - 1) + [True]


def test_auto_reset_at_T_starts_a_fresh_episode():
    env, params = PlaneGymnax(), PlaneGymnaxParams()
    key = jax.random.PRNGKey(2)
    actions = jnp.zeros((T + 5, 2))
    obs0, state0, keys, (obs, pos, rewards, dones) = jax.jit(_scan_episode, static_argnums=0)(env, params, key, actions)
    assert np.asarray(dones).sum() == 1 and bool(dones[T - 1])
    # after step T the state is gymnax's reset with the reset half of that step's key
    _, k_reset = jax.random.split(keys[T - 1])
    r_obs, r_state = env.reset_env(k_reset, params)
    np.testing.assert_array_equal(obs[T - 1], r_obs)
    np.testing.assert_array_equal(pos[T - 1], r_state.pos)


def test_vmap_over_keys_and_params_including_gamma():
    env = PlaneGymnax()
    base = PlaneGymnaxParams()
    gammas = jnp.array([0.0, 90.0, -90.0])
    params = jax.vmap(lambda g: base.replace(env=base.env.replace(rotation_deg=g)))(gammas)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    obs, states = jax.vmap(env.reset)(keys, params)
    chex.assert_shape(obs, (3, 8))
    # start every env at rest at the origin and push +x: the rotation turns the acceleration
    states = states.replace(pos=jnp.zeros((3, 2)), vel=jnp.zeros((3, 2)), acc=jnp.zeros((3, 2)))
    u = jnp.tile(jnp.array([[1.0, 0.0]]), (3, 1))
    quiet = jax.vmap(lambda p: p.replace(env=p.env.noise_free()))(params)
    _, nxt, reward, done, _ = jax.vmap(env.step)(keys, states, u, quiet)
    kappa = base.env.kappa
    np.testing.assert_allclose(nxt.acc, kappa * np.array([[1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]), atol=1e-5)
    chex.assert_shape((reward, done), ((3,), (3,)))


def test_moving_params_keeps_every_other_field():
    p = PlaneGymnaxParams(env=plane.EnvParams(kappa=3.0))
    m = moving_params(p)
    assert m.env.moving_fraction == 1.0 and m.env.kappa == 3.0


@pytest.mark.parametrize("moving", [False, True])
def test_lqr_from_the_eval_starts_returns_minus_the_evaluation_J(moving):
    """Noise-free, so keys do not matter: the LQR played through gymnax's step from the 8
    evaluation starts has return -J of jaxtp.evaluate for every target."""
    env = PlaneGymnax()
    params = PlaneGymnaxParams(env=plane.EnvParams().noise_free())
    K = LQRController.params()
    obs0, states = eval_starts(jax.random.PRNGKey(0), params, moving)
    chex.assert_shape(obs0, (8, 8))

    def episode(obs, state, key):
        def body(carry, k):
            o, st, ret = carry
            u, _ = LQRController().act(K, (), o[:4], o[4:], k)
            o, st, r, d, _ = env.step(k, st, u, params)
            return (o, st, ret + r), d

        (_, _, ret), dones = jax.lax.scan(body, (obs, state, 0.0), jax.random.split(key, T))
        return ret, dones

    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    returns, dones = jax.jit(jax.vmap(episode))(obs0, states, keys)
    J = ev.evaluate(jax.random.PRNGKey(2), LQRController(), K, params.env, moving).J_per_target
    np.testing.assert_allclose(-returns, J, rtol=1e-5)
    assert np.asarray(dones[:, -1]).all() and not np.asarray(dones[:, :-1]).any()
