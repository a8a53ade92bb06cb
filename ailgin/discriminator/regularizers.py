"""The discriminator regularizers (C45, App. C.5) as one table of factories.

A regularizer is its training loss plus what it changes outside the loss: the network (spectral
normalization, dropout) and the optimizer (weight decay); C42's default learning rate under it
(App. D) is the registry's C42 row. A loss never sees the learner (Acme's ``ail/losses.py``
contract): ``loss(config, logits, state, expert, policy, key) -> (loss, (state, metrics))``, of
the Discriminator config, the discriminator's logit functions (``Logits``), its mutable state
(spectral normalization's power iteration, opaque to the loss), one batch of expert and one of
policy transitions, and a key. Most losses are a classification risk on one pass over both
batches, with or without a penalty term that reads the pass (``classification``), as Acme's
``add_gradient_penalty`` wraps a base loss. A new regularizer is its loss function, its row in
``REGULARIZERS`` and, in the registry, its C45 option and C42 default (a test checks that all
three name the same regularizers).
"""
import dataclasses
from typing import Any, Callable, NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp
import optax

from ailgin.discriminator import losses
from ailgin.types import Transition
from ailgin.types import Array


class Logits(NamedTuple):
  """What a loss sees of the discriminator: its logits h, shifted by -log pi(a|s) with C40."""
  train: Callable  # (state, batch, key) -> (logits, state): dropout on, the state updated.
  eval: Callable   # (state, batch) -> logits: dropout off, the state left as it is.


class Pass(NamedTuple):
  """One training pass over both batches, as a penalty term reads it."""
  logits_fn: Logits
  state: Any  # The discriminator state after the pass.
  expert: Transition
  policy: Transition
  logits: jax.Array  # Of the expert batch, then of the policy batch.
  key: jax.Array  # The penalty's own.


def classification(risk: Callable, penalty: Optional[Callable] = None) -> Callable:
  """The loss ``risk(config, expert_logits, policy_logits)`` on one training pass over both
  batches, plus ``penalty(config, pass)`` where given."""
  def loss(cfg, logits_fn, state, expert, policy, key):
    k_drop, k_reg = jax.random.split(key)
    n = expert.obs.shape[0]
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), expert, policy)
    logits, state = logits_fn.train(state, both, k_drop)
    expert_logits, policy_logits = logits[:n], logits[n:]
    value = risk(cfg, expert_logits, policy_logits)
    if penalty is not None:
      value = value + penalty(cfg, Pass(logits_fn, state, expert, policy, logits, k_reg))
    acc = 0.5 * (jnp.mean(expert_logits > 0) + jnp.mean(policy_logits < 0))
    return value, (state, {'disc_loss': value, 'disc_accuracy': acc})
  return loss


def _cross_entropy(cfg, expert_logits, policy_logits):
  del cfg  # The plain risk has no parameters.
  return losses.cross_entropy(expert_logits, policy_logits)


def _pugail_risk(cfg, expert_logits, policy_logits):
  return losses.pugail(expert_logits, policy_logits, cfg.pugail_positive_class_prior,
                       cfg.pugail_beta)


def _gradient_penalty(cfg, p):
  """C46, C47 on the gradient of the logit, C40's shift -log pi(a|s) included."""
  logit_fn = lambda x: p.logits_fn.eval(p.state, x)
  return losses.gradient_penalty(logit_fn, p.expert, p.policy, p.key, cfg.gp_target, cfg.gp_coef)


def _entropy_bonus(cfg, p):
  """C54: the negative entropy of D over both batches, added to the loss."""
  return losses.entropy_bonus(p.logits, cfg.entropy_coef)


def mixup_loss(cfg: Any, logits_fn: Logits, state: Any, expert: Transition, policy: Transition,
               key: Array) -> Tuple[Array, Any]:
  """C48: cross-entropy to soft labels on mixed expert / policy pairs."""
  k_drop, k_reg = jax.random.split(key)
  mixed, labels = losses.mixup(expert, policy, k_reg, cfg.mixup_alpha)
  logits, state = logits_fn.train(state, mixed, k_drop)
  loss = losses.soft_cross_entropy(logits, labels)
  acc = jnp.mean((logits > 0) == (labels > 0.5))
  return loss, (state, {'disc_loss': loss, 'disc_accuracy': acc})


cross_entropy_loss = classification(_cross_entropy)
pugail_loss = classification(_pugail_risk)
gradient_penalty_loss = classification(_cross_entropy, _gradient_penalty)
entropy_loss = classification(_cross_entropy, _entropy_bonus)


def adam(learning_rate: float, cfg: Any) -> optax.GradientTransformation:
  del cfg
  return optax.adam(learning_rate)


def adamw(learning_rate: float, cfg: Any) -> optax.GradientTransformation:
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
    'mixup': Regularizer(loss=mixup_loss),
    'pugail': Regularizer(loss=pugail_loss),
    'dropout': Regularizer(dropout=True),
    'weight_decay': Regularizer(optimizer=adamw),
    'entropy': Regularizer(loss=entropy_loss),
}


def get(name: str) -> Regularizer:
  if name not in REGULARIZERS:
    raise ValueError(f'Unknown regularizer {name!r}; allowed: {tuple(REGULARIZERS)}')
  return REGULARIZERS[name]
