import jax
import jax.numpy as jnp
import numpy as np
import optax

from ailgin.rl import d4pg, td3
from helpers import network_spec, registry_kwargs, transition

SPEC = dict(policy_layer_size=16, critic_layer_size=16)


def _batch(n=8, obs=3, act=2, window=None, seed=0):
  rng = np.random.default_rng(seed)
  shape = (n,) if window is None else (n, window)
  b = transition(rng.normal(size=shape + (obs,)), rng.uniform(-1, 1, shape + (act,)),
                 rng.normal(size=shape + (obs,)), reward=rng.normal(size=shape),
                 mask=np.ones(shape) if window else None)
  return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), b)


def test_td3_target_is_reward_plus_discounted_min_of_twins():
  target = td3.smoothed_target(jnp.array([1.0, 1.0]), jnp.array([0.0, 1.0]), 0.9,
                               jnp.array([5.0, 5.0]), jnp.array([3.0, 7.0]))
  np.testing.assert_allclose(target, [1.0 + 0.9 * 3.0, 1.0])


def test_td3_target_policy_smoothing_noise_is_clipped():
  learner = td3.TD3Learner(td3.TD3(**registry_kwargs('TD3')), network_spec(**SPEC), 3, 2, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  obs = jnp.zeros((1000, 3))
  clean = learner.policy.apply(state.target_policy_params, obs)
  noisy = learner.target_action(state, obs, jax.random.PRNGKey(1))
  diff = np.asarray(noisy - jnp.clip(clean, -1, 1))
  assert np.abs(diff).max() <= 0.5 + 1e-6 and np.abs(diff).max() > 0.4
  np.testing.assert_allclose(diff.std(), 0.2, rtol=0.15)


def test_td3_actor_learns_on_every_other_minibatch_and_targets_follow_with_0_005():
  learner = td3.TD3Learner(td3.TD3(**registry_kwargs('TD3')), network_spec(**SPEC), 3, 2, 0.9)
  s0 = learner.init(jax.random.PRNGKey(0))
  s1, _ = learner.update(s0, _batch(), jax.random.PRNGKey(1))
  jax.tree.map(np.testing.assert_array_equal, s1.policy_params, s0.policy_params)
  expected = jax.tree.map(lambda c, t: 0.005 * c + 0.995 * t, s1.critic_params, s0.critic_params)
  jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
               s1.target_critic_params, expected)
  s2, _ = learner.update(s1, _batch(seed=1), jax.random.PRNGKey(2))
  changed = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), s2.policy_params, s1.policy_params)
  assert all(jax.tree.leaves(changed))


def test_td3_actor_gradients_are_clipped_by_global_norm():
  params = {'w': jnp.zeros(3)}
  clipped = td3.actor_optimizer(1e-3, 40.0)
  plain = optax.adam(1e-3)
  grads = [{'w': jnp.array([300.0, 400.0, 0.0])}, {'w': jnp.array([3.0, -4.0, 1.0])}]
  sc, sp = clipped.init(params), plain.init(params)
  for g in grads:
    norm = float(jnp.linalg.norm(g['w']))
    g_clip = {'w': g['w'] * min(1.0, 40.0 / norm)}
    uc, sc = clipped.update(g, sc)
    up, sp = plain.update(g_clip, sp)
    np.testing.assert_allclose(uc['w'], up['w'], rtol=1e-6)
  assert td3.actor_optimizer(1e-3, float('inf')).update(grads[0], plain.init(params))


def test_categorical_projection_by_hand():
  support = jnp.array([-1.0, 0.0, 1.0])
  atoms = jnp.array([[0.5, 2.0, -3.0]])  # 0.5 splits in half; 2 and -3 fall off the edges.
  probs = jnp.array([[0.2, 0.3, 0.5]])
  np.testing.assert_allclose(d4pg.categorical_projection(atoms, probs, support), [[0.5, 0.1, 0.4]],
                             rtol=1e-6)


def test_categorical_projection_keeps_atoms_on_the_support():
  support = jnp.linspace(-2.0, 2.0, 5)
  probs = jnp.array([[0.1, 0.2, 0.3, 0.25, 0.15]])
  np.testing.assert_allclose(d4pg.categorical_projection(support[None], probs, support), probs,
                             rtol=1e-6)


def test_n_step_return_and_bootstrap():
  rewards = jnp.array([[1.0, 2.0, 4.0], [1.0, 2.0, 4.0]])
  mask = jnp.array([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
  terminals = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
  ret, boot = d4pg.n_step_return(rewards, terminals, mask, 0.5)
  np.testing.assert_allclose(ret, [1.0 + 0.5 * 2.0, 1.0 + 1.0 + 1.0])
  np.testing.assert_allclose(boot, [0.25, 0.0])


def _d4pg(**overrides):
  kw = {**registry_kwargs('D4PG'), 'num_atoms': 11, 'vmax': 10.0, 'n_step': 3, **overrides}
  return d4pg.D4PGLearner(d4pg.D4PG(**kw), network_spec(**SPEC), 3, 2, 0.9)


def test_d4pg_targets_are_copied_every_100_batches():
  learner = _d4pg()
  s0 = learner.init(jax.random.PRNGKey(0))
  update = jax.jit(learner.update)
  s = s0
  for i in range(99):
    s, _ = update(s, _batch(window=3, seed=i), jax.random.PRNGKey(i))
  jax.tree.map(np.testing.assert_array_equal, s.target_critic_params, s0.critic_params)
  s, _ = update(s, _batch(window=3, seed=99), jax.random.PRNGKey(99))
  jax.tree.map(np.testing.assert_array_equal, s.target_critic_params, s.critic_params)
  jax.tree.map(np.testing.assert_array_equal, s.target_policy_params, s.policy_params)


def test_d4pg_critic_target_uses_the_last_valid_step_of_the_window():
  """The n-step target bootstraps from the next observation of the last valid step."""
  learner = _d4pg()
  state = learner.init(jax.random.PRNGKey(0))
  b = _batch(n=2, window=3)
  b = b._replace(mask=jnp.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]]))
  # Changing what lies beyond the mask changes nothing.
  other = b._replace(next_obs=b.next_obs.at[:, 2].set(100.0), reward=b.reward.at[:, 2].set(9.0))
  l1, _ = learner.critic_loss(state.critic_params, state, b)
  l2, _ = learner.critic_loss(state.critic_params, state, other)
  np.testing.assert_allclose(l1, l2)
  changed = b._replace(next_obs=b.next_obs.at[:, 1].set(100.0))
  assert abs(float(learner.critic_loss(state.critic_params, state, changed)[0]) - float(l1)) > 1e-6
