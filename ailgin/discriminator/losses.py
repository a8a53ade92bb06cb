"""Discriminator losses and regularizers as pure JAX functions (App. C.4, C.5).

Labels: expert = 1, policy = 0; ``D = sigmoid(logit)`` is the probability of *expert*.
"""
from typing import Any, Callable, Tuple

import jax
import jax.numpy as jnp
from jax.nn import softplus

from ailgin.types import Array


def _neg_log_d(logits):  # -ln D
  return softplus(-logits)


def _neg_log_one_minus_d(logits):  # -ln(1 - D)
  return softplus(logits)


def cross_entropy(expert_logits: Array, policy_logits: Array) -> Array:
  """Standard discriminator loss: mean of -ln D(expert) and -ln(1 - D(policy)) over both batches."""
  losses = jnp.concatenate([_neg_log_d(expert_logits), _neg_log_one_minus_d(policy_logits)])
  return jnp.mean(losses)


def soft_cross_entropy(logits: Array, labels: Array) -> Array:
  """Mean of -y ln D - (1 - y) ln(1 - D) for soft labels ``y`` (used by mixup)."""
  return jnp.mean(labels * _neg_log_d(logits) + (1.0 - labels) * _neg_log_one_minus_d(logits))


def pugail(expert_logits: Array, policy_logits: Array, positive_class_prior: float,
           beta: float) -> Array:
  """Positive-unlabeled loss (PUGAIL, C49, C50).

  eta * mean(-ln D(expert)) + max(-beta, mean(-ln(1 - D(policy))) - eta * mean(-ln(1 - D(expert)))).
  The clip acts on the batch-level negative risk, not per sample; beta = inf disables it.
  """
  eta = positive_class_prior
  positive_risk = eta * jnp.mean(_neg_log_d(expert_logits))
  negative_risk = (jnp.mean(_neg_log_one_minus_d(policy_logits))
                   - eta * jnp.mean(_neg_log_one_minus_d(expert_logits)))
  beta = float(beta)
  if beta != float('inf'):
    negative_risk = jnp.maximum(-beta, negative_risk)
  return positive_risk + negative_risk


def entropy_bonus(logits: Array, coef: float) -> Array:
  """coef * mean(D ln D + (1 - D) ln(1 - D)): the negative Bernoulli entropy, added to the loss."""
  log_d = -softplus(-logits)
  log_one_minus_d = -softplus(logits)
  d = jax.nn.sigmoid(logits)
  return coef * jnp.mean(d * log_d + (1.0 - d) * log_one_minus_d)


def _mix(eps, expert_inputs, policy_inputs):
  def mix_leaf(x_e, x_p):
    e = eps.reshape((-1,) + (1,) * (x_e.ndim - 1))
    return e * x_e + (1.0 - e) * x_p
  return jax.tree.map(mix_leaf, expert_inputs, policy_inputs)


def gradient_penalty(logit_fn: Callable, expert_inputs: Any, policy_inputs: Any, key: Array,
                     target: float, coef: float) -> Array:
  """Gradient penalty (C46, C47): coef * mean((||grad_x h(x_hat)||_2 - target)^2).

  x_hat = eps * x_E + (1 - eps) * x_pi with eps ~ U[0, 1] drawn once per (expert, policy) pair;
  the gradient is that of the *logit* ``h = logit_fn(x)`` (a per-sample function of a batch).
  ``expert_inputs`` and ``policy_inputs`` are pytrees of arrays with a leading batch axis; the
  norm is taken over all leaves of one sample together.
  """
  batch_size = jax.tree.leaves(expert_inputs)[0].shape[0]
  eps = jax.random.uniform(key, (batch_size,))
  mixed = _mix(eps, expert_inputs, policy_inputs)
  grads = jax.grad(lambda x: jnp.sum(logit_fn(x)))(mixed)
  sq_norm = sum(jnp.sum(jnp.reshape(g, (batch_size, -1)) ** 2, axis=1)
                for g in jax.tree.leaves(grads))
  norm = jnp.sqrt(sq_norm + 1e-12)
  return coef * jnp.mean((norm - target) ** 2)


def mixup(expert_inputs: Any, policy_inputs: Any, key: Array, alpha: float) -> Tuple[Any, Array]:
  """Mixup (C48): each expert sample mixed with the policy sample of the same index.

  Returns ``(mixed_inputs, labels)`` with lambda ~ Beta(alpha, alpha) per pair, mixed inputs
  lambda * x_E + (1 - lambda) * x_pi and soft labels lambda (probability of expert).
  """
  batch_size = jax.tree.leaves(expert_inputs)[0].shape[0]
  lam = jax.random.beta(key, alpha, alpha, (batch_size,))
  return _mix(lam, expert_inputs, policy_inputs), lam
