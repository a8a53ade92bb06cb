"""The discriminator regularizers' losses and optimizers (C45, App. C.5).

A regularizer is its training loss plus what it changes outside the loss: the network (spectral
normalization, dropout) and the optimizer (weight decay); its row of the regularizer table
(ailgin.discriminator.REGULARIZERS) names them, with C42's default learning rate under it. A loss
never sees the learner (Acme's ``ail/losses.py`` contract): a factory of the Discriminator config
returns ``loss(logits_fn, state, expert, policy, key) -> (loss, (state, metrics))``, closed over
the hyperparameters it reads, of the discriminator's logit functions (``Logits``), its mutable
state (spectral normalization's power iteration, opaque to the loss), one batch of expert and one
of policy transitions, and a key. Most losses are a
classification risk on one pass over both batches, with or without a penalty term that reads the
pass (``classification``), as Acme's ``add_gradient_penalty`` wraps a base loss.
"""
from typing import TYPE_CHECKING, Callable, NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp
import optax

from ailgin.discriminator import REGULARIZERS, losses
from ailgin.types import Array, Params, Transition

if TYPE_CHECKING:  # It imports this module.
  from ailgin.discriminator.learner import Discriminator


class Logits(NamedTuple):
  """What a loss sees of the discriminator: its logits h, shifted by -log pi(a|s) with C40."""
  train: Callable  # (state, batch, key) -> (logits, state): dropout on, the state updated.
  eval: Callable   # (state, batch) -> logits: dropout off, the state left as it is.


class Pass(NamedTuple):
  """One training pass over both batches, as a penalty term reads it."""
  logits_fn: Logits
  state: Params  # The discriminator's spectral state after the pass.
  expert: Transition
  policy: Transition
  logits: jax.Array  # Of the expert batch, then of the policy batch.
  key: jax.Array  # The penalty's own.


# (logits_fn, state, expert, policy, key) -> (loss, (state, metrics)).
Loss = Callable[[Logits, Params, Transition, Transition, Array], Tuple[Array, tuple]]


def classification(risk: Callable[[Array, Array], Array],
                   penalty: Optional[Callable[[Pass], Array]] = None) -> Loss:
  """The loss ``risk(expert_logits, policy_logits)`` on one training pass over both batches,
  plus ``penalty(pass)`` where given."""
  def loss(logits_fn, state, expert, policy, key):
    k_drop, k_reg = jax.random.split(key)
    n = expert.obs.shape[0]
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), expert, policy)
    logits, state = logits_fn.train(state, both, k_drop)
    expert_logits, policy_logits = logits[:n], logits[n:]
    value = risk(expert_logits, policy_logits)
    if penalty is not None:
      value = value + penalty(Pass(logits_fn, state, expert, policy, logits, k_reg))
    acc = 0.5 * (jnp.mean(expert_logits > 0) + jnp.mean(policy_logits < 0))
    return value, (state, {'disc_loss': value, 'disc_accuracy': acc})
  return loss


# Each factory below takes the Discriminator config and returns the loss, closed over the
# hyperparameters it reads (as Acme's ``ail/losses.py`` factories).

def cross_entropy_loss(cfg: 'Discriminator') -> Loss:
  """The plain classification risk (no regularizer, and spectral norm, dropout, weight decay,
  which act outside the loss)."""
  del cfg  # It has no hyperparameter.
  return classification(losses.cross_entropy)


def pugail_loss(cfg: 'Discriminator') -> Loss:
  """C49, C50: the positive-unlabeled risk."""
  prior, beta = cfg.pugail_positive_class_prior, cfg.pugail_beta
  return classification(lambda e, p: losses.pugail(e, p, prior, beta))


def gradient_penalty_loss(cfg: 'Discriminator') -> Loss:
  """C46, C47: the penalty on the gradient of the logit, C40's shift -log pi(a|s) included."""
  target, coef = cfg.gp_target, cfg.gp_coef

  def penalty(p: Pass) -> Array:
    logit_fn = lambda x: p.logits_fn.eval(p.state, x)
    return losses.gradient_penalty(logit_fn, p.expert, p.policy, p.key, target, coef)
  return classification(losses.cross_entropy, penalty)


def entropy_loss(cfg: 'Discriminator') -> Loss:
  """C54: the negative entropy of D over both batches, added to the loss."""
  coef = cfg.entropy_coef
  return classification(losses.cross_entropy, lambda p: losses.entropy_bonus(p.logits, coef))


def mixup_loss(cfg: 'Discriminator') -> Loss:
  """C48: cross-entropy to soft labels on mixed expert / policy pairs."""
  alpha = cfg.mixup_alpha

  def loss(logits_fn, state, expert, policy, key):
    k_drop, k_reg = jax.random.split(key)
    mixed, labels = losses.mixup(expert, policy, k_reg, alpha)
    logits, state = logits_fn.train(state, mixed, k_drop)
    value = losses.soft_cross_entropy(logits, labels)
    acc = jnp.mean((logits > 0) == (labels > 0.5))
    return value, (state, {'disc_loss': value, 'disc_accuracy': acc})
  return loss


def adam(learning_rate: float, cfg: 'Discriminator') -> optax.GradientTransformation:
  del cfg
  return optax.adam(learning_rate)


def adamw(learning_rate: float, cfg: 'Discriminator') -> optax.GradientTransformation:
  """C53: decoupled weight decay."""
  return optax.adamw(learning_rate, weight_decay=cfg.weight_decay)


class Built(NamedTuple):
  """A row of the regularizer table (ailgin.discriminator.REGULARIZERS) built for a config."""
  loss: Loss
  optimizer: Callable  # (learning rate, Discriminator config) -> optax transform.
  spectral_norm: bool
  dropout: bool


def get(name: str, cfg: 'Discriminator') -> Built:
  """C45 value ``name`` for the Discriminator config ``cfg``: its row of the table, with its loss
  (built by the factory of this module the row names) and optimizer factory."""
  if name not in REGULARIZERS:
    raise ValueError(f'Unknown regularizer {name!r}; allowed: {tuple(REGULARIZERS)}')
  row = REGULARIZERS[name]
  return Built(globals()[row.loss](cfg), globals()[row.optimizer], row.spectral_norm, row.dropout)
