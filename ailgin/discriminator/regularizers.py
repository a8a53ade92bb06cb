"""The discriminator regularizers (C45, App. C.5) as one table of factories.

A regularizer is its training loss, a function ``loss(learner, params, spectral, expert, policy,
key, logp_fn) -> (loss, (spectral, info))`` of one batch of expert and one of policy
transitions, plus what it changes outside the loss: the network (spectral normalization,
dropout) and the optimizer (weight decay); C42's default learning rate under it (App. D) is the
registry's C42 row. Most losses are a classification risk on one pass over both batches, with or
without a penalty term (Acme's ``add_gradient_penalty`` wraps a base loss the same way).
A new regularizer is its loss function, its row in ``REGULARIZERS`` and, in the registry, its
C45 option and C42 default (a test checks that all three name the same regularizers).
"""
import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import optax

from ailgin.discriminator import losses


def _classify(learner, params, spectral, expert, policy, key, logp_fn, risk, penalty=None):
  """``risk(config, expert_logits, policy_logits)`` (+ ``penalty``) on one pass over both."""
  k_drop, k_reg = jax.random.split(key)
  n = expert['obs'].shape[0]
  both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), expert, policy)
  logits, spectral = learner.train_logits(params, spectral, both, k_drop, logp_fn)
  expert_logits, policy_logits = logits[:n], logits[n:]
  loss = risk(learner.config, expert_logits, policy_logits)
  if penalty is not None:
    loss = loss + penalty(learner, params, spectral, expert, policy, logits, k_drop, k_reg,
                          logp_fn)
  acc = 0.5 * (jnp.mean(expert_logits > 0) + jnp.mean(policy_logits < 0))
  return loss, (spectral, {'disc_loss': loss, 'disc_accuracy': acc})


def _cross_entropy(cfg, expert_logits, policy_logits):
  del cfg
  return losses.cross_entropy(expert_logits, policy_logits)


def _pugail_risk(cfg, expert_logits, policy_logits):
  return losses.pugail(expert_logits, policy_logits, cfg.pugail_positive_class_prior,
                       cfg.pugail_beta)


def _gradient_penalty(learner, params, spectral, expert, policy, logits, k_drop, k_reg, logp_fn):
  """C46, C47 on the gradient of the logit, C40's shift -log pi(a|s) included."""
  del logits
  logit_fn = lambda x: learner.eval_logits(params, spectral, x, k_drop, logp_fn)
  cfg = learner.config
  return losses.gradient_penalty(logit_fn, expert, policy, k_reg, cfg.gp_target, cfg.gp_coef)


def _entropy_bonus(learner, params, spectral, expert, policy, logits, k_drop, k_reg, logp_fn):
  """C54: the negative entropy of D over both batches, added to the loss."""
  del params, spectral, expert, policy, k_drop, k_reg, logp_fn
  return losses.entropy_bonus(logits, learner.config.entropy_coef)


def _mixup(learner, params, spectral, expert, policy, key, logp_fn):
  """C48: cross-entropy to soft labels on mixed expert / policy pairs."""
  k_drop, k_reg = jax.random.split(key)
  mixed, labels = losses.mixup(expert, policy, k_reg, learner.config.mixup_alpha)
  logits, spectral = learner.train_logits(params, spectral, mixed, k_drop, logp_fn)
  loss = losses.soft_cross_entropy(logits, labels)
  acc = jnp.mean((logits > 0) == (labels > 0.5))
  return loss, (spectral, {'disc_loss': loss, 'disc_accuracy': acc})


cross_entropy_loss = functools.partial(_classify, risk=_cross_entropy)
pugail_loss = functools.partial(_classify, risk=_pugail_risk)
gradient_penalty_loss = functools.partial(_classify, risk=_cross_entropy,
                                          penalty=_gradient_penalty)
entropy_loss = functools.partial(_classify, risk=_cross_entropy, penalty=_entropy_bonus)


def adam(learning_rate, cfg):
  del cfg
  return optax.adam(learning_rate)


def adamw(learning_rate, cfg):
  """C53: decoupled weight decay."""
  return optax.adamw(learning_rate, weight_decay=cfg.weight_decay)


@dataclasses.dataclass(frozen=True)
class Regularizer:
  loss: Callable = cross_entropy_loss
  optimizer: Callable = adam  # (learning rate, Discriminator config) -> optax transform.
  spectral_norm: bool = False
  dropout: bool = False  # C51, C52 rates apply.


# C45 value -> regularizer.
REGULARIZERS = {
    'none': Regularizer(),
    'gp': Regularizer(loss=gradient_penalty_loss),
    'spectral_norm': Regularizer(spectral_norm=True),
    'mixup': Regularizer(loss=_mixup),
    'pugail': Regularizer(loss=pugail_loss),
    'dropout': Regularizer(dropout=True),
    'weight_decay': Regularizer(optimizer=adamw),
    'entropy': Regularizer(loss=entropy_loss),
}


def get(name):
  if name not in REGULARIZERS:
    raise ValueError(f'Unknown regularizer {name!r}; allowed: {tuple(REGULARIZERS)}')
  return REGULARIZERS[name]
