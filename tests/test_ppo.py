"""PPO's pure pieces: the GAE advantages, the clipped surrogate and the update (its on-policy
loop runs in tests/test_train.py)."""
import jax
import jax.numpy as jnp
import numpy as np

from ailgin.rl import ppo
from helpers import network_spec, registry_kwargs


def _gae_loop(rewards, values, next_values, terminals, ends, discount, lam):
  T = len(rewards)
  adv = np.zeros_like(rewards)
  running = np.zeros_like(rewards[0])
  for t in reversed(range(T)):
    delta = rewards[t] + discount * (1 - terminals[t]) * next_values[t] - values[t]
    running = delta + discount * lam * (1 - ends[t]) * running
    adv[t] = running
  return adv


def test_gae_matches_a_plain_python_loop():
  rng = np.random.default_rng(0)
  T, B = 7, 3
  r, v, nv = (rng.normal(size=(T, B)) for _ in range(3))
  terminals = np.zeros((T, B))
  terminals[2, 0] = 1
  ends = terminals.copy()
  ends[4, 1] = 1  # A truncation: bootstraps, but stops the recursion.
  adv, ret = ppo.gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(nv), jnp.asarray(terminals),
                     jnp.asarray(ends), 0.9, 0.95)
  expected = _gae_loop(r, v, nv, terminals, ends, 0.9, 0.95)
  np.testing.assert_allclose(adv, expected, rtol=1e-5)
  np.testing.assert_allclose(ret, expected + v, rtol=1e-5)


def test_clipped_surrogate_by_hand():
  ratio = jnp.array([1.5, 0.5, 1.1])
  adv = jnp.array([1.0, 1.0, -2.0])
  # min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-2.2, -2.2) = -2.2.
  np.testing.assert_allclose(ppo.clipped_surrogate(ratio, adv, 0.2), -(1.2 + 0.5 - 2.2) / 3,
                             rtol=1e-6)


def test_ppo_update_improves_the_surrogate_on_its_batch():
  config = ppo.PPO(**{**registry_kwargs('PPO'), 'num_minibatches': 4, 'num_epochs': 5})
  spec = network_spec(policy_layer_size=16, critic_layer_size=16)
  learner = ppo.PPOLearner(config, spec, 3, 1, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  obs = jax.random.normal(jax.random.PRNGKey(1), (64, 3))
  action, u, logp = learner.sample(state.policy_params, obs, jax.random.PRNGKey(2))
  batch = ppo.Batch(advantage=action[:, 0] * 3.0, logp=logp, obs=obs, pre_tanh=u,
                    returns=jnp.ones(64))
  before, _ = learner.loss((state.policy_params, state.value_params), batch)
  state, info = learner.update(state, batch, jax.random.PRNGKey(3))
  after, _ = learner.loss((state.policy_params, state.value_params), batch)
  assert float(after) < float(before) and np.isfinite(float(info['value_loss']))
