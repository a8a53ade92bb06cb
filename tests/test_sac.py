import jax
import jax.numpy as jnp
import numpy as np

from ailgin.rl import networks, sac
from helpers import network_spec, sac_config, transition


def test_tanh_gaussian_std_is_softplus_plus_0_001():
  dist = networks.TanhGaussian(jnp.zeros(2), jnp.array([0.0, -30.0]))
  np.testing.assert_allclose(dist.std, [np.log(2.0) + 0.001, 0.001], rtol=1e-6)


def test_tanh_gaussian_log_prob_by_hand():
  mu, rho = jnp.array([0.3]), jnp.array([0.5])
  dist = networks.TanhGaussian(mu, rho)
  a = jnp.array([0.2])
  u = np.arctanh(0.2)
  std = np.log1p(np.exp(0.5)) + 0.001
  normal = -0.5 * ((u - 0.3) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
  expected = normal - np.log(1 - 0.2 ** 2)
  np.testing.assert_allclose(dist.log_prob(a), expected, rtol=1e-5)
  np.testing.assert_allclose(dist.mode(), np.tanh(0.3), rtol=1e-6)


def test_target_entropy_is_action_dims_times_c16():
  learner = sac.SACLearner(sac_config(target_entropy_per_dimension=-2.0), network_spec(), 4, 3, 0.9)
  assert learner.target_entropy == -6.0


def test_networks_follow_c1_to_c5():
  spec = network_spec(num_policy_layers=3, policy_layer_size=32, num_critic_layers=1,
                      critic_layer_size=16)
  learner = sac.SACLearner(sac_config(), spec, 4, 2, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  policy = state.policy_params['params']['MLP_0']
  assert ([policy[f'Dense_{i}']['kernel'].shape for i in range(4)]
          == [(4, 32), (32, 32), (32, 32), (32, 4)])
  q0 = state.critic_params['params']['q0']
  assert [q0[f'Dense_{i}']['kernel'].shape for i in range(2)] == [(6, 16), (16, 1)]


def test_critic_layer_norm_normalizes_each_critic_hidden_layer_before_its_activation():
  """NetworkSpec.critic_layer_norm (not a paper choice, off by default): relu(LN(x W + b)) in
  every critic hidden layer, with LN's own scale and offset; the policy stays a plain MLP."""
  spec = network_spec(num_critic_layers=1, critic_layer_size=3, critic_layer_norm=True)
  learner = sac.SACLearner(sac_config(), spec, 2, 1, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  assert 'LayerNorm_0' not in state.policy_params['params']['MLP_0']
  params = jax.tree_util.tree_map(np.asarray, state.critic_params)
  q0 = params['params']['q0']
  q0['Dense_0'] = {'kernel': np.array([[1., 0., 2.], [0., 1., 0.], [1., 1., 1.]]),
                   'bias': np.array([0., 0., -1.])}
  q0['LayerNorm_0'] = {'scale': np.array([1., 2., 1.]), 'bias': np.array([0., 0., 0.5])}
  q0['Dense_1'] = {'kernel': np.array([[1.], [1.], [1.]]), 'bias': np.array([0.])}
  obs, action = np.array([[1., 2.]]), np.array([[0.]])
  # h = [1, 2, 1]: mean 4/3, variance 2/9; (h - mean) / sqrt(var + 1e-6) = [-1/sqrt2, sqrt2,
  # -1/sqrt2], scaled [1, 2, 1] and offset [0, 0, 0.5]: [-0.7071, 2.8284, -0.2071]; relu; sum.
  q = learner.critic.apply(params, obs, action)[0, 0]
  np.testing.assert_allclose(q, 2.0 * np.sqrt(2.0), rtol=1e-5)
  plain = networks.MLP([3], 1)
  without = plain.apply({'params': {k: q0[k] for k in ('Dense_0', 'Dense_1')}},
                        np.concatenate([obs, action], -1))[0, 0]
  np.testing.assert_allclose(without, 4.0, rtol=1e-6)  # relu([1, 2, 1]) summed: LN changed it.


def test_target_critic_polyak_with_tau():
  spec = network_spec(policy_layer_size=8, critic_layer_size=8)
  learner = sac.SACLearner(sac_config(tau=0.25), spec, 3, 1, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  state = state.replace(target_critic_params=jax.tree.map(jnp.zeros_like, state.critic_params))
  b = transition(jnp.ones((4, 3)), jnp.zeros((4, 1)), jnp.ones((4, 3)), reward=jnp.ones(4))
  new, info = learner.update(state, b, jax.random.PRNGKey(1))
  expected = jax.tree.map(lambda c: 0.25 * c, new.critic_params)
  jax.tree.map(lambda a, e: np.testing.assert_allclose(a, e, rtol=1e-5, atol=1e-7),
               new.target_critic_params, expected)
  assert np.isfinite(float(info['critic_loss']))


def test_temperature_moves_towards_the_entropy_target():
  learner = sac.SACLearner(sac_config(), network_spec(), 3, 1, 0.9)
  # Entropy above the target: the temperature gradient is positive, so log alpha decreases.
  grad = jax.grad(learner.alpha_loss)(jnp.zeros(()), jnp.asarray(learner.target_entropy + 1.0))
  assert float(grad) > 0


def test_average_behavior_is_the_mean_of_five_samples():
  learner = sac.SACLearner(sac_config(), network_spec(policy_layer_size=8), 3, 2, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  obs = jnp.ones((1, 3))
  key = jax.random.PRNGKey(5)
  dist = learner.dist(state.policy_params, obs)
  samples = [dist.sample_and_log_prob(k)[0] for k in jax.random.split(key, 5)]
  np.testing.assert_allclose(learner.act(state.policy_params, obs, key, 'average'),
                             jnp.mean(jnp.stack(samples), 0), rtol=1e-6)
  np.testing.assert_allclose(learner.act(state.policy_params, obs, key, 'mode'), dist.mode())
