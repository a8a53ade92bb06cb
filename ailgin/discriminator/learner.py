"""The discriminator: parameterization and training (C35-C42, C45-C54); its regularizers are
the table of ailgin.discriminator.regularizers."""
import dataclasses
from typing import Any, Callable, Optional, Tuple

import flax
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin import gradient, registry
from ailgin.discriminator import net as discriminator_net, regularizers
from ailgin.rl import networks
from ailgin.types import Array, Info, Params, Transition


@flax.struct.dataclass
class DiscriminatorState:
  params: Params
  spectral: Params  # Power-iteration vectors of spectral normalization ({} when off).
  opt_state: optax.OptState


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

  def resolved_learning_rate(self) -> float:
    if self.learning_rate is None:  # App. D's per-regularizer value.
      c42 = registry.BY_NAME['gail_discriminator_learning_rate']
      return c42.conditional_default({'regularizer': self.regularizer})
    return float(self.learning_rate)


class DiscriminatorLearner:
  """Pure init / logits / update functions of the discriminator ``config``."""

  def __init__(self, config: Discriminator, obs_dim: int, action_dim: int, discount: float):
    if config.input not in discriminator_net.INPUTS:
      raise ValueError(f'Unknown gail_input {config.input!r}; allowed: {discriminator_net.INPUTS}')
    self.regularizer = reg = regularizers.get(config.regularizer, config)
    self.config = config
    self.obs_dim, self.action_dim = obs_dim, action_dim
    dropout = reg.dropout
    mlp_kwargs = dict(
        num_layers=config.num_layers, width=config.width,
        activation=networks.activation_fn(config.activation),
        last_layer_init_scale=config.last_layer_init_scale,
        spectral_norm=reg.spectral_norm,
        dropout_input_rate=config.dropout_input_rate if dropout else 0.0,
        dropout_hidden_rate=config.dropout_hidden_rate if dropout else 0.0)
    self.net = discriminator_net.DiscriminatorNet(config.input, mlp_kwargs, config.airl_shaping,
                                                  discount)
    self.optimizer = reg.optimizer(config.resolved_learning_rate(), config)

  def init(self, key: Array) -> DiscriminatorState:
    obs = jnp.zeros((1, self.obs_dim))
    variables = self.net.init(key, obs, jnp.zeros((1, self.action_dim)), obs)
    params = variables['params']
    return DiscriminatorState(params, variables.get('spectral', {}), self.optimizer.init(params))

  def _apply(self, params, spectral, batch, train, key):
    variables = {'params': params, 'spectral': spectral}
    out, new_vars = self.net.apply(variables, batch.obs, batch.action, batch.next_obs,
                                   train=train, rngs={'dropout': key}, mutable=['spectral'])
    return out, new_vars.get('spectral', {})

  def logits(self, state: DiscriminatorState, batch: Any,
             logp_fn: Optional[Callable] = None) -> Array:
    """Evaluation-mode logits h (no dropout, no state update), shifted by -log pi with C40."""
    return self.eval_logits(state.params, state.spectral, batch, logp_fn)

  def _shift(self, f, batch, logp_fn):
    """C40's shift -log pi(a|s), at ordinary states only: the policy does not act at the
    absorbing state, whose one action is zero (ailgin.absorbing)."""
    if self.config.subtract_logp:
      ordinary = 1.0 - jax.lax.stop_gradient(batch.obs[..., -1])  # A mask, not an input.
      return f - logp_fn(batch.obs, batch.action) * ordinary
    return f

  def train_logits(self, params: Params, spectral: Params, batch: Any, key: Array,
                   logp_fn: Optional[Callable] = None) -> Tuple[Array, Params]:
    """Training-mode logits (dropout with ``key``) and the updated spectral-norm state."""
    f, spectral = self._apply(params, spectral, batch, True, key)
    return self._shift(f, batch, logp_fn), spectral

  def eval_logits(self, params: Params, spectral: Params, batch: Any,
                  logp_fn: Optional[Callable] = None) -> Array:
    """Evaluation-mode logits of ``params`` (no dropout, spectral state left as it is)."""
    unused = jax.random.PRNGKey(0)  # No dropout in evaluation mode.
    return self._shift(self._apply(params, spectral, batch, False, unused)[0], batch, logp_fn)

  def loss(self, params: Params, spectral: Params, expert: Transition, policy: Transition,
           key: Array, logp_fn: Optional[Callable] = None) -> Tuple[Array, tuple]:
    """The regularized training loss (C45) for one batch of expert and one of policy ones."""
    logits_fn = regularizers.Logits(
        train=lambda state, batch, k: self.train_logits(params, state, batch, k, logp_fn),
        eval=lambda state, batch: self.eval_logits(params, state, batch, logp_fn))
    return self.regularizer.loss(logits_fn, spectral, expert, policy, key)

  def update(self, state: DiscriminatorState, expert: Transition, policy: Transition, key: Array,
             logp_fn: Optional[Callable] = None) -> Tuple[DiscriminatorState, Info]:
    params, opt_state, (spectral, info) = gradient.step(
        self.loss, state.params, state.opt_state, self.optimizer, state.spectral, expert, policy,
        key, logp_fn, has_aux=True)
    state = DiscriminatorState(params, spectral, opt_state)
    info['disc_expert_logit'] = self.logits(state, expert, logp_fn).mean()
    info['disc_policy_logit'] = self.logits(state, policy, logp_fn).mean()
    return state, info
