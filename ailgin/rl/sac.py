"""Soft Actor-Critic with an entropy constraint (C16-C18), as a pure update function."""
import dataclasses
from typing import Any, Tuple

import flax
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin import absorbing, gradient
from ailgin.rl import networks
from ailgin.types import Array, Info, Params, Transition


@flax.struct.dataclass
class SACState:
  policy_params: Params
  critic_params: Params
  target_critic_params: Params
  log_alpha: jnp.ndarray
  policy_opt: optax.OptState
  critic_opt: optax.OptState
  alpha_opt: optax.OptState


@gin.configurable
@dataclasses.dataclass(frozen=True)
class SAC:
  """SAC of Haarnoja et al. (2018b) with twin critics and a learned temperature.

  Attributes:
    target_entropy_per_dimension: C16; the policy entropy is kept at least
      action_dim * this value.
    learning_rate: C17, for policy, critics and temperature (Adam).
    tau: C18, polyak coefficient of the target critics, updated after every minibatch.
  """
  target_entropy_per_dimension: float
  learning_rate: float
  tau: float


class SACLearner(networks.TanhGaussianPolicy):
  """Builds the networks of ``spec`` and exposes pure init / update / act functions."""

  def __init__(self, config: SAC, spec: networks.NetworkSpec, obs_dim: int, action_dim: int,
               discount: float):
    self.config = config
    self.discount = discount
    self.window = None  # One-step transitions.
    self.action_dim = action_dim
    self.obs_dim = obs_dim
    self.policy: Any = networks.Policy(action_dim, spec)
    self.critic: Any = networks.TwinCritic(spec)
    self.optimizer = optax.adam(config.learning_rate)
    self.target_entropy = action_dim * config.target_entropy_per_dimension

  def init(self, key: Array) -> SACState:
    k1, k2 = jax.random.split(key)
    obs = jnp.zeros((1, self.obs_dim))
    act = jnp.zeros((1, self.action_dim))
    policy_params = self.policy.init(k1, obs)
    critic_params = self.critic.init(k2, obs, act)
    log_alpha = jnp.zeros(())
    return SACState(policy_params, critic_params, critic_params, log_alpha,
                    self.optimizer.init(policy_params), self.optimizer.init(critic_params),
                    self.optimizer.init(log_alpha))

  def critic_loss(self, critic_params: Params, state: SACState, batch: Transition,
                  key: Array) -> Tuple[Array, Info]:
    alpha = jnp.exp(state.log_alpha)
    next_obs = batch.next_obs
    next_actions, next_logp = self.dist(state.policy_params, next_obs).sample_and_log_prob(key)
    # The absorbing state's one action is zero: no sample, no entropy term (see absorbing).
    next_actions = absorbing.zero_action_at_absorbing(next_actions, next_obs)
    next_logp = next_logp * (1.0 - next_obs[..., -1])
    next_q = self.critic.apply(state.target_critic_params, next_obs, next_actions).min(0)
    discount = self.discount * (1.0 - batch.terminal)
    target = batch.reward + discount * (next_q - alpha * next_logp)
    q = self.critic.apply(critic_params, batch.obs, batch.action)
    loss = jnp.mean((q - jax.lax.stop_gradient(target)[None]) ** 2)
    return loss, {'critic_loss': loss, 'q_mean': q.mean()}

  def policy_loss(self, policy_params: Params, state: SACState, batch: Transition,
                  key: Array) -> Tuple[Array, Info]:
    alpha = jnp.exp(state.log_alpha)
    actions, logp = self.dist(policy_params, batch.obs).sample_and_log_prob(key)
    q = self.critic.apply(state.critic_params, batch.obs, actions).min(0)
    # The policy does not act at the absorbing state: its loss and entropy are over ordinary ones.
    loss = absorbing.ordinary_mean(alpha * logp - q, batch.obs)
    return loss, {'policy_loss': loss, 'entropy': -absorbing.ordinary_mean(logp, batch.obs)}

  def alpha_loss(self, log_alpha: Array, entropy: Array) -> Array:
    return log_alpha * (entropy - self.target_entropy)

  def update(self, state: SACState, batch: Transition, key: Array) -> Tuple[SACState, Info]:
    """One minibatch: critics, then policy, then temperature, then the target critics."""
    k_critic, k_policy = jax.random.split(key)
    critic_params, critic_opt, info = gradient.step(
        self.critic_loss, state.critic_params, state.critic_opt, self.optimizer, state, batch,
        k_critic, has_aux=True)
    state = state.replace(critic_params=critic_params, critic_opt=critic_opt)  # type: ignore[attr-defined]
    policy_params, policy_opt, p_info = gradient.step(
        self.policy_loss, state.policy_params, state.policy_opt, self.optimizer, state, batch,
        k_policy, has_aux=True)
    entropy = jax.lax.stop_gradient(p_info['entropy'])
    log_alpha, alpha_opt, _ = gradient.step(self.alpha_loss, state.log_alpha, state.alpha_opt,
                                            self.optimizer, entropy)

    target = optax.incremental_update(critic_params, state.target_critic_params, self.config.tau)
    state = state.replace(  # type: ignore[attr-defined]
        policy_params=policy_params, policy_opt=policy_opt, log_alpha=log_alpha,
                          alpha_opt=alpha_opt, target_critic_params=target)
    return state, {**info, **p_info, 'alpha': jnp.exp(log_alpha)}
