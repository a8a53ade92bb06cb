"""The discriminator: parameterization, training loss and regularizer (C35-C42, C45-C54)."""
import dataclasses
from typing import Any, Optional

import flax
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin.discriminator import net as discriminator_net, losses
from ailgin.rl import networks

REGULARIZERS = ('none', 'gp', 'spectral_norm', 'mixup', 'pugail', 'dropout', 'weight_decay',
                'entropy')
# The paper's best learning rate per regularizer (App. D): 1e-6 with PUGAIL, entropy or no
# regularizer, 3e-5 otherwise.
LOW_LR_REGULARIZERS = ('none', 'pugail', 'entropy')


def default_learning_rate(regularizer):
  return 1e-6 if regularizer in LOW_LR_REGULARIZERS else 3e-5


@flax.struct.dataclass
class DiscriminatorState:
  params: Any
  spectral: Any  # Power-iteration vectors of spectral normalization ({} when off).
  opt_state: Any


@gin.configurable
@dataclasses.dataclass(frozen=True)
class Discriminator:
  """All discriminator choices (defaults: the registry, through gin).

  A ``None`` learning rate means the paper's per-regularizer default.
  """
  input: str  # C35
  num_layers: int  # C36
  width: int  # C37
  activation: str  # C38
  airl_shaping: bool  # C39
  subtract_logp: bool  # C40
  last_layer_init_scale: float  # C41
  learning_rate: Optional[float]  # C42
  regularizer: str  # C45
  gp_target: float  # C46
  gp_coef: float  # C47
  mixup_alpha: float  # C48
  pugail_positive_class_prior: float  # C49
  pugail_beta: float  # C50
  dropout_hidden_rate: float  # C51
  dropout_input_rate: float  # C52
  weight_decay: float  # C53
  entropy_coef: float  # C54

  def resolved_learning_rate(self):
    if self.learning_rate is None:
      return default_learning_rate(self.regularizer)
    return float(self.learning_rate)


class DiscriminatorLearner:
  """Pure init / logits / update functions of the discriminator ``config``."""

  def __init__(self, config: Discriminator, obs_dim, action_dim, discount):
    if config.input not in discriminator_net.INPUTS:
      raise ValueError(f'Unknown gail_input {config.input!r}; allowed: {discriminator_net.INPUTS}')
    if config.regularizer not in REGULARIZERS:
      raise ValueError(f'Unknown regularizer {config.regularizer!r}; allowed: {REGULARIZERS}')
    self.config = config
    self.obs_dim, self.action_dim = obs_dim, action_dim
    reg = config.regularizer
    dropout = reg == 'dropout'
    mlp_kwargs = dict(
        num_layers=config.num_layers, width=config.width,
        activation=networks.activation_fn(config.activation),
        last_layer_init_scale=config.last_layer_init_scale,
        spectral_norm=reg == 'spectral_norm',
        dropout_input_rate=config.dropout_input_rate if dropout else 0.0,
        dropout_hidden_rate=config.dropout_hidden_rate if dropout else 0.0)
    self.net = discriminator_net.DiscriminatorNet(config.input, mlp_kwargs, config.airl_shaping,
                                                  discount)
    lr = config.resolved_learning_rate()
    if reg == 'weight_decay':
      self.optimizer = optax.adamw(lr, weight_decay=config.weight_decay)
    else:
      self.optimizer = optax.adam(lr)

  def init(self, key):
    obs = jnp.zeros((1, self.obs_dim))
    variables = self.net.init(key, obs, jnp.zeros((1, self.action_dim)), obs)
    params = variables['params']
    return DiscriminatorState(params, variables.get('spectral', {}), self.optimizer.init(params))

  def _apply(self, params, spectral, batch, train, key):
    variables = {'params': params, 'spectral': spectral}
    out, new_vars = self.net.apply(variables, batch['obs'], batch['action'], batch['next_obs'],
                                   train=train, rngs={'dropout': key}, mutable=['spectral'])
    return out, new_vars.get('spectral', {})

  def logits(self, state, batch, logp_fn=None):
    """Evaluation-mode logits h (no dropout, no state update), shifted by -log pi with C40."""
    f, _ = self._apply(state.params, state.spectral, batch, False, jax.random.PRNGKey(0))
    return self._shift(f, batch, logp_fn)

  def _shift(self, f, batch, logp_fn):
    """C40's shift -log pi(a|s), at ordinary states only: the policy does not act at the
    absorbing state, whose one action is zero (ailgin.discriminator.absorbing)."""
    if self.config.subtract_logp:
      ordinary = 1.0 - jax.lax.stop_gradient(batch['obs'][..., -1])  # A mask, not an input.
      return f - logp_fn(batch['obs'], batch['action']) * ordinary
    return f

  def loss(self, params, spectral, expert, policy, key, logp_fn=None):
    """The regularized training loss for one batch of expert and one of policy transitions."""
    cfg, reg = self.config, self.config.regularizer
    k_drop, k_reg = jax.random.split(key)
    n = expert['obs'].shape[0]
    if reg == 'mixup':
      mixed, labels = losses.mixup(expert, policy, k_reg, cfg.mixup_alpha)
      f, spectral = self._apply(params, spectral, mixed, True, k_drop)
      logits = self._shift(f, mixed, logp_fn)
      loss = losses.soft_cross_entropy(logits, labels)
      acc = jnp.mean((logits > 0) == (labels > 0.5))
      return loss, (spectral, {'disc_loss': loss, 'disc_accuracy': acc})
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), expert, policy)
    f, spectral = self._apply(params, spectral, both, True, k_drop)
    logits = self._shift(f, both, logp_fn)
    expert_logits, policy_logits = logits[:n], logits[n:]
    if reg == 'pugail':
      loss = losses.pugail(expert_logits, policy_logits, cfg.pugail_positive_class_prior,
                           cfg.pugail_beta)
    else:
      loss = losses.cross_entropy(expert_logits, policy_logits)
    if reg == 'gp':
      # The penalty is on the gradient of the logit, C40's shift -log pi(a|s) included.
      logit_fn = lambda x: self._shift(self._apply(params, spectral, x, False, k_drop)[0], x,
                                       logp_fn)
      loss = loss + losses.gradient_penalty(logit_fn, expert, policy, k_reg, cfg.gp_target,
                                            cfg.gp_coef)
    elif reg == 'entropy':
      loss = loss + losses.entropy_bonus(logits, cfg.entropy_coef)
    acc = 0.5 * (jnp.mean(expert_logits > 0) + jnp.mean(policy_logits < 0))
    return loss, (spectral, {'disc_loss': loss, 'disc_accuracy': acc})

  def update(self, state, expert, policy, key, logp_fn=None):
    grads, (spectral, info) = jax.grad(self.loss, has_aux=True)(
        state.params, state.spectral, expert, policy, key, logp_fn)
    updates, opt_state = self.optimizer.update(grads, state.opt_state, state.params)
    state = DiscriminatorState(optax.apply_updates(state.params, updates), spectral, opt_state)
    info['disc_expert_logit'] = self.logits(state, expert, logp_fn).mean()
    info['disc_policy_logit'] = self.logits(state, policy, logp_fn).mean()
    return state, info
