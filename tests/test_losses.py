import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ailgin.discriminator import losses, regularizers
from helpers import transition


def test_cross_entropy_by_hand():
  # -ln sigmoid(2) = 0.12692801, -ln(1 - sigmoid(-1)) = 0.31326169, both -ln 0.5 = 0.69314718.
  value = losses.cross_entropy(jnp.array([2.0, 0.0]), jnp.array([-1.0, 0.0]))
  np.testing.assert_allclose(value, (0.12692801 + 0.69314718 + 0.31326169 + 0.69314718) / 4,
                             rtol=1e-6)


EXPERT = jnp.array([2.0, 0.0])


def test_pugail_without_clip():
  # eta*mean(-ln D(e)) = 0.7*0.41003760; negative risk = mean(-ln(1-D(p))) - 0.7*1.41003760.
  value = losses.pugail(EXPERT, jnp.array([-1.0, 3.0]), 0.7, float('inf'))
  np.testing.assert_allclose(value, 0.28702632 + (1.68092452 - 0.98702632), rtol=1e-6)


def test_pugail_clips_the_batch_negative_risk_not_each_sample():
  policy = jnp.array([-3.0, -3.0])
  # Batch-level negative risk: 0.04858735 - 0.98702632 = -0.93843897, clipped at -0.7.
  np.testing.assert_allclose(losses.pugail(EXPERT, policy, 0.7, 0.7), 0.28702632 - 0.7, rtol=1e-5)
  np.testing.assert_allclose(losses.pugail(EXPERT, policy, 0.7, float('inf')),
                             0.28702632 - 0.93843897, rtol=1e-5)
  # A per-sample clip would give 0.28702632 + mean(-0.7, -0.43661567) = -0.28128151.
  assert abs(float(losses.pugail(EXPERT, policy, 0.7, 0.7)) - (-0.28128151)) > 0.1


def test_entropy_bonus_is_negative_entropy_times_coef():
  # D ln D + (1-D) ln(1-D): -0.69314718 at h=0, -0.36533414 at h=2.
  value = losses.entropy_bonus(jnp.array([0.0, 2.0]), 0.03)
  np.testing.assert_allclose(value, 0.03 * (-0.69314718 - 0.36533414) / 2, rtol=1e-5)


def test_gradient_penalty_uses_the_logit_gradient():
  w = jnp.array([3.0, 4.0])
  logit_fn = lambda x: x['x'] @ w  # |grad h| = 5 everywhere; |grad sigmoid(h)| < 5.
  e = {'x': jnp.array([[1.0, 2.0], [0.5, -1.0]])}
  p = {'x': jnp.array([[-1.0, 0.0], [2.0, 2.0]])}
  value = losses.gradient_penalty(logit_fn, e, p, jax.random.PRNGKey(0), target=1.0, coef=10.0)
  np.testing.assert_allclose(value, 10.0 * (5.0 - 1.0) ** 2, rtol=1e-5)


def test_gradient_penalty_interpolates_each_pair_with_its_own_epsilon():
  key = jax.random.PRNGKey(3)
  logit_fn = lambda x: 0.5 * jnp.sum(x['x'] ** 2, axis=-1)  # grad = x_hat.
  e = {'x': jnp.array([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0]])}
  p = {'x': jnp.zeros((3, 2))}
  eps = jax.random.uniform(key, (3,))
  assert float(jnp.std(eps)) > 0.05
  norms = eps * jnp.array([1.0, 2.0, 3.0])  # |x_hat_i| = eps_i |x_E,i|.
  value = losses.gradient_penalty(logit_fn, e, p, key, target=0.0, coef=2.0)
  np.testing.assert_allclose(value, 2.0 * jnp.mean(norms ** 2), rtol=1e-4)


def test_mixup_pairs_each_expert_sample_with_a_policy_sample():
  e = {'x': jnp.array([[0.0], [100.0], [200.0]])}
  p = {'x': jnp.array([[1.0], [101.0], [201.0]])}
  mixed, labels = losses.mixup(e, p, jax.random.PRNGKey(1), alpha=0.4)
  lam = jax.random.beta(jax.random.PRNGKey(1), 0.4, 0.4, (3,))
  np.testing.assert_allclose(labels, lam, rtol=1e-6)
  np.testing.assert_allclose(mixed['x'][:, 0], lam * e['x'][:, 0] + (1 - lam) * p['x'][:, 0],
                             rtol=1e-6)
  # Each mixed sample stays between its own expert and policy sample.
  assert np.all((mixed['x'][:, 0] >= e['x'][:, 0]) & (mixed['x'][:, 0] <= p['x'][:, 0]))


def test_soft_cross_entropy_matches_the_paper_mixup_loss():
  # -eps ln D - (1 - eps) ln(1 - D) at h = 2, eps = 0.25.
  value = losses.soft_cross_entropy(jnp.array([2.0]), jnp.array([0.25]))
  np.testing.assert_allclose(value, 0.25 * 0.12692801 + 0.75 * 2.12692801, rtol=1e-6)


def test_a_loss_sees_logit_functions_and_batches_never_the_learner():
  """The C45 loss contract: a loss, built from the config, gets the logit functions, an opaque
  state, the batches and a key. Here the "discriminator" is h(x) = sum(obs), its state a step
  count."""
  h = lambda batch: batch.obs.sum(-1)
  logits_fn = regularizers.Logits(train=lambda state, batch, key: (h(batch), state + 1),
                                  eval=lambda state, batch: h(batch))
  expert = transition(jnp.array([[1.0], [2.0]]), jnp.zeros((2, 1)))
  policy = transition(jnp.array([[-1.0], [0.0]]), jnp.zeros((2, 1)))
  cfg = types.SimpleNamespace(entropy_coef=0.5)  # The one field this loss reads.
  loss, (state, metrics) = regularizers.entropy_loss(cfg)(logits_fn, 0, expert, policy,
                                                       jax.random.PRNGKey(0))
  d = 1 / (1 + np.exp(-np.array([1.0, 2.0, -1.0, 0.0])))  # D on expert then policy inputs.
  cross_entropy = np.mean(np.concatenate([-np.log(d[:2]), -np.log(1 - d[2:])]))
  neg_entropy = np.mean(d * np.log(d) + (1 - d) * np.log(1 - d))
  assert loss == pytest.approx(cross_entropy + 0.5 * neg_entropy, rel=1e-6)
  assert state == 1 and metrics['disc_accuracy'] == pytest.approx(0.75)  # h = 0 is not policy.
