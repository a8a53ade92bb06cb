import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ailgin.discriminator import learner as discriminator, losses, net as discriminator_net
from ailgin.discriminator import regularizers
from helpers import disc_config, transition

OBS, ACT = 3, 2


def batch(n=4, scale=1.0, seed=0):
  k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
  return transition(scale * jax.random.normal(k1, (n, OBS)),
                    scale * jax.random.normal(k2, (n, ACT)),
                    scale * jax.random.normal(k3, (n, OBS)))


@pytest.mark.parametrize('sigma_scale', [0.5, 3.0])
def test_spectral_norm_divides_by_the_top_singular_value(sigma_scale):
  """W / sigma(W): the normalized kernel has spectral norm 1 whether sigma is below or above 1
  (W / max(1, sigma) would leave 0.5 at 0.5)."""
  layer = discriminator_net.SpectralDense(4, spectral_norm=True)
  x = jnp.ones((1, 5))
  variables = layer.init(jax.random.PRNGKey(0), x)
  w = np.array(jax.random.normal(jax.random.PRNGKey(1), (5, 4)))
  w = w * sigma_scale / np.linalg.svd(w, compute_uv=False)[0]
  params = {'kernel': jnp.asarray(w), 'bias': jnp.zeros(4)}
  spectral = variables['spectral']
  for _ in range(50):  # Power iteration state persists across calls.
    _, new = layer.apply({'params': params, 'spectral': spectral}, x, update_stats=True,
                         mutable=['spectral'])
    spectral = new['spectral']
  eye = jnp.eye(5)
  normalized = layer.apply({'params': {**params, 'bias': jnp.zeros(4)}, 'spectral': spectral}, eye)
  np.testing.assert_allclose(np.linalg.svd(np.asarray(normalized), compute_uv=False)[0], 1.0,
                             rtol=1e-4)


def test_spectral_state_is_updated_by_training_only():
  learner = discriminator.DiscriminatorLearner(disc_config(regularizer='spectral_norm'), OBS, ACT,
                                               0.9)
  state = learner.init(jax.random.PRNGKey(0))
  new_state, _ = learner.update(state, batch(), batch(seed=1), jax.random.PRNGKey(2))
  hidden = lambda s: s['g']['SpectralDense_0']['u']  # (The output layer's u is a 1-vector.)
  assert not np.allclose(hidden(state.spectral), hidden(new_state.spectral))
  # Evaluation-mode logits are deterministic and leave the state alone.
  np.testing.assert_array_equal(learner.logits(new_state, batch()),
                                learner.logits(new_state, batch()))


def test_dropout_is_active_in_training_only():
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer='dropout', dropout_input_rate=0.5, dropout_hidden_rate=0.5), OBS,
      ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  b = batch(32)
  train1, _ = learner._apply(state.params, state.spectral, b, True, jax.random.PRNGKey(1))
  train2, _ = learner._apply(state.params, state.spectral, b, True, jax.random.PRNGKey(2))
  assert not np.allclose(train1, train2)
  eval_logits = learner.logits(state, b)
  plain = discriminator.DiscriminatorLearner(disc_config(regularizer='none'), OBS, ACT, 0.9)
  np.testing.assert_allclose(eval_logits, plain.logits(state, b), rtol=1e-6)


def test_dropout_rates_only_apply_with_the_dropout_regularizer():
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer='gp', dropout_input_rate=0.5, dropout_hidden_rate=0.5), OBS, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  a, _ = learner._apply(state.params, state.spectral, batch(), True, jax.random.PRNGKey(1))
  b, _ = learner._apply(state.params, state.spectral, batch(), True, jax.random.PRNGKey(2))
  np.testing.assert_allclose(a, b)


def test_airl_shaping_is_g_plus_discount_h_next_minus_h():
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer='none', airl_shaping=True, input='sa'), OBS, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  b = batch()
  mlp = discriminator_net.DiscriminatorMLP(**learner.net.mlp_kwargs)
  g = mlp.apply({'params': state.params['g']}, jnp.concatenate([b.obs, b.action], -1))
  h = lambda s: mlp.apply({'params': state.params['h']}, s)
  np.testing.assert_allclose(learner.logits(state, b), g + 0.9 * h(b.next_obs) - h(b.obs),
                             rtol=1e-5, atol=1e-6)


def test_subtract_logp_shifts_the_logit():
  with_shift = discriminator.DiscriminatorLearner(
      disc_config(regularizer='none', subtract_logp=True), OBS, ACT, 0.9)
  without = discriminator.DiscriminatorLearner(disc_config(regularizer='none'), OBS, ACT, 0.9)
  state = with_shift.init(jax.random.PRNGKey(0))
  logp_fn = lambda o, a: jnp.sum(a, axis=-1)
  b = batch()
  # Last coordinate = the absorbing indicator: three ordinary states, then the absorbing one,
  # where the policy does not act and the logit is not shifted.
  flag = jnp.array([0.0, 0.0, 0.0, 1.0])
  b = b._replace(obs=b.obs.at[:, -1].set(flag))
  np.testing.assert_allclose(with_shift.logits(state, b, logp_fn),
                             without.logits(state, b) - jnp.sum(b.action, -1) * (1 - flag),
                             rtol=1e-6)


@pytest.mark.parametrize('kind,width', [('s', OBS), ('sa', OBS + ACT), ('ss', 2 * OBS),
                                        ('sas', 2 * OBS + ACT)])
def test_input_selection(kind, width):
  learner = discriminator.DiscriminatorLearner(disc_config(regularizer='none', input=kind), OBS,
                                               ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  assert state.params['g']['SpectralDense_0']['kernel'].shape[0] == width


def test_last_layer_init_is_scaled():
  make = lambda scale: discriminator.DiscriminatorLearner(
      disc_config(regularizer='none', last_layer_init_scale=scale), OBS, ACT, 0.9)
  big, small = make(1.0), make(0.001)
  k = jax.random.PRNGKey(0)
  last = lambda learner: learner.init(k).params['g']['SpectralDense_1']['kernel']
  np.testing.assert_allclose(last(small), 0.001 * last(big), rtol=1e-5)
  first = lambda learner: learner.init(k).params['g']['SpectralDense_0']['kernel']
  np.testing.assert_allclose(first(small), first(big))
  # lecun_uniform: |w| <= sqrt(3 / fan_in).
  assert float(jnp.max(jnp.abs(last(big)))) <= np.sqrt(3 / 64) + 1e-6


def test_default_learning_rate_per_regularizer():
  for reg in ('none', 'pugail', 'entropy'):
    assert disc_config(regularizer=reg).resolved_learning_rate() == 1e-6
  for reg in ('gp', 'spectral_norm', 'mixup', 'dropout', 'weight_decay'):
    assert disc_config(regularizer=reg).resolved_learning_rate() == 3e-5
  assert disc_config(regularizer='none', learning_rate=1e-4).resolved_learning_rate() == 1e-4


def test_weight_decay_uses_adamw():
  """With zero gradients Adam leaves params unchanged; AdamW shrinks them by lr * wd."""
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer='weight_decay', weight_decay=10.0, learning_rate=1e-3), OBS, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  zeros = jax.tree.map(jnp.zeros_like, state.params)
  updates, _ = learner.optimizer.update(zeros, state.opt_state, state.params)
  np.testing.assert_allclose(updates['g']['SpectralDense_0']['kernel'],
                             -1e-3 * 10.0 * state.params['g']['SpectralDense_0']['kernel'],
                             rtol=1e-5)


def test_every_regularizer_trains():
  for reg in regularizers.REGULARIZERS:
    learner = discriminator.DiscriminatorLearner(disc_config(regularizer=reg, learning_rate=1e-2),
                                                 OBS, ACT, 0.9)
    state = learner.init(jax.random.PRNGKey(0))
    expert, policy = batch(64, seed=1), batch(64, scale=3.0, seed=2)
    losses = []
    for i in range(30):
      state, info = learner.update(state, expert, policy, jax.random.PRNGKey(i))
      losses.append(float(info['disc_loss']))
    assert np.isfinite(losses).all(), reg
    assert losses[-1] < losses[0], reg


def test_gradient_penalty_includes_the_subtract_logp_shift():
  """With C40 the penalized gradient is that of f - log pi(a|s), the discriminator's logit."""
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer='gp', subtract_logp=True, gp_coef=2.0, gp_target=0.0), OBS, ACT,
      0.9)
  state = learner.init(jax.random.PRNGKey(0))
  logp_fn = lambda o, a: 3.0 * jnp.sum(a ** 2, axis=-1)  # Depends on the action.
  expert, policy = batch(seed=1), batch(seed=2)
  expert, policy = (b._replace(obs=b.obs.at[:, -1].set(0.0))  # Ordinary states.
                    for b in (expert, policy))
  key = jax.random.PRNGKey(5)
  loss, _ = learner.loss(state.params, state.spectral, expert, policy, key, logp_fn)
  eps = jax.random.uniform(jax.random.split(key)[1], (4,))
  mixed = jax.tree.map(lambda e, p: eps[:, None] * e + (1 - eps[:, None]) * p, expert, policy)

  def penalty(shift):
    def h(x):
      f = learner.net.apply({'params': state.params, 'spectral': state.spectral}, x.obs,
                            x.action, x.next_obs)
      return f - shift * logp_fn(x.obs, x.action)
    g = jax.grad(lambda x: jnp.sum(h(x)))(mixed)
    sq = sum(jnp.sum(v ** 2, axis=-1) for v in jax.tree.leaves(g))
    return 2.0 * jnp.mean(jnp.sqrt(sq + 1e-12) ** 2)

  logits = learner.logits(state, expert, logp_fn), learner.logits(state, policy, logp_fn)
  ce = losses.cross_entropy(*logits)
  np.testing.assert_allclose(loss, ce + penalty(1.0), rtol=1e-5)
  assert abs(float(penalty(1.0) - penalty(0.0))) > 0.1  # The test tells the two apart.
