"""TD3 (C19-C22): twin critics, target policy smoothing, delayed actor updates."""
import dataclasses
from typing import Any, Tuple

import flax
import flax.linen as nn
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin import absorbing, gradient
from ailgin.rl import networks
from ailgin.types import Array, Info, Params, Transition



@flax.struct.dataclass
class ActorCriticState:
  """State of a deterministic actor and its critic with target copies (TD3, D4PG)."""
  policy_params: Params
  target_policy_params: Params
  critic_params: Params
  target_critic_params: Params
  policy_opt: optax.OptState
  critic_opt: optax.OptState
  step: jnp.ndarray  # Minibatches seen (TD3's actor learns on every other one).


@gin.configurable
@dataclasses.dataclass(frozen=True)
class TD3:
  """Attributes: policy_learning_rate (C19), critic_learning_rate (C20), sigma (C21, std of the
  Gaussian exploration noise), gradient_clipping (C22, global-norm clip of the actor gradients;
  inf: none)."""
  policy_learning_rate: float
  critic_learning_rate: float
  sigma: float
  gradient_clipping: float
  # Not paper choices (Fujimoto et al., 2018), bound as ``TD3.policy_delay = 3`` etc.:
  target_noise: float = 0.2  # Target policy smoothing noise N(0, 0.2)...
  target_noise_clip: float = 0.5  # ...clipped to +-0.5.
  tau: float = 0.005  # Polyak coefficient of every target network, after each minibatch.
  policy_delay: int = 2  # The actor learns on every policy_delay-th minibatch.


class DeterministicPolicy(nn.Module):
  """a = tanh(MLP(s)), in [-1, 1]."""
  action_dim: int
  spec: networks.NetworkSpec

  @nn.compact
  def __call__(self, obs):
    hidden = [self.spec.policy_layer_size] * self.spec.num_policy_layers
    return jnp.tanh(networks.MLP(hidden, self.action_dim,
                                 networks.activation_fn(self.spec.activation))(obs))


def init_actor_critic(policy: nn.Module, critic: nn.Module, key: Array, obs_dim: int,
                      action_dim: int) -> Tuple[Params, Params]:
  """Initial (policy params, critic params) of a deterministic actor and its critic."""
  k1, k2 = jax.random.split(key)
  obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, action_dim))
  return policy.init(k1, obs), critic.init(k2, obs, act)


def actor_optimizer(learning_rate: float, gradient_clipping: float) -> optax.GradientTransformation:
  clip = float(gradient_clipping)
  adam = optax.adam(learning_rate)
  return adam if clip == float('inf') else optax.chain(optax.clip_by_global_norm(clip), adam)


def smoothed_target(reward: Array, terminal: Array, discount: float, next_q1: Array,
                    next_q2: Array) -> Array:
  """r + discount * (1 - terminal) * min(Q1', Q2') at the smoothed target action."""
  return reward + discount * (1.0 - terminal) * jnp.minimum(next_q1, next_q2)


class TD3Learner:

  def __init__(self, config: TD3, spec: networks.NetworkSpec, obs_dim: int, action_dim: int,
               discount: float):
    self.config, self.discount = config, discount
    self.window = None  # One-step transitions.
    self.obs_dim, self.action_dim = obs_dim, action_dim
    self.policy: Any = DeterministicPolicy(action_dim, spec)
    self.critic: Any = networks.TwinCritic(spec)
    self.policy_optimizer = actor_optimizer(config.policy_learning_rate, config.gradient_clipping)
    self.critic_optimizer = optax.adam(config.critic_learning_rate)

  def init(self, key: Array) -> ActorCriticState:
    policy_params, critic_params = init_actor_critic(self.policy, self.critic, key, self.obs_dim,
                                                     self.action_dim)
    return ActorCriticState(policy_params, policy_params, critic_params, critic_params,
                    self.policy_optimizer.init(policy_params),
                    self.critic_optimizer.init(critic_params), jnp.zeros((), jnp.int32))

  def mode(self, policy_params: Params, obs: Array) -> Array:
    return self.policy.apply(policy_params, obs)

  def target_action(self, state: ActorCriticState, next_obs: Array, key: Array) -> Array:
    cfg = self.config
    shape = (next_obs.shape[0], self.action_dim)
    noise = jnp.clip(cfg.target_noise * jax.random.normal(key, shape),
                     -cfg.target_noise_clip, cfg.target_noise_clip)
    action = jnp.clip(self.policy.apply(state.target_policy_params, next_obs) + noise, -1.0, 1.0)
    return absorbing.zero_action_at_absorbing(action, next_obs)

  def critic_loss(self, critic_params: Params, state: ActorCriticState, batch: Transition,
                  key: Array) -> Tuple[Array, Info]:
    next_a = self.target_action(state, batch.next_obs, key)
    q1n, q2n = self.critic.apply(state.target_critic_params, batch.next_obs, next_a)
    target = jax.lax.stop_gradient(
        smoothed_target(batch.reward, batch.terminal, self.discount, q1n, q2n))
    q = self.critic.apply(critic_params, batch.obs, batch.action)
    loss = jnp.mean((q - target[None]) ** 2)
    return loss, {'critic_loss': loss, 'q_mean': q.mean()}

  def policy_loss(self, policy_params: Params, critic_params: Params, obs: Array) -> Array:
    q1 = self.critic.apply(critic_params, obs, self.policy.apply(policy_params, obs))[0]
    return -absorbing.ordinary_mean(q1, obs)  # No actor update at absorbing states.

  def update(self, state: ActorCriticState, batch: Transition,
             key: Array) -> Tuple[ActorCriticState, Info]:
    critic_params, critic_opt, info = gradient.step(
        self.critic_loss, state.critic_params, state.critic_opt, self.critic_optimizer, state,
        batch, key, has_aux=True)

    def actor_step(_):
      return gradient.step(self.policy_loss, state.policy_params, state.policy_opt,
                           self.policy_optimizer, critic_params, batch.obs)

    def skip(_):  # The loss is still reported, so logged means cover every minibatch.
      return (state.policy_params, state.policy_opt,
              self.policy_loss(state.policy_params, critic_params, batch.obs))

    delay, tau = self.config.policy_delay, self.config.tau
    update_actor = state.step % delay == delay - 1
    policy_params, policy_opt, policy_loss = jax.lax.cond(update_actor, actor_step, skip, None)
    state = ActorCriticState(
        policy_params,
        optax.incremental_update(policy_params, state.target_policy_params, tau),
        critic_params,
        optax.incremental_update(critic_params, state.target_critic_params, tau),
        policy_opt, critic_opt, state.step + 1)
    return state, {**info, 'policy_loss': policy_loss}

  def act(self, policy_params: Params, obs: Array, key: Array, behavior: str) -> Array:
    return noisy_act(self.policy.apply(policy_params, obs), key, behavior, self.config.sigma)


def noisy_act(action: Array, key: Array, behavior: str, sigma: float) -> Array:
  """Behaviour of a deterministic policy (TD3, D4PG): ``stochastic`` adds N(0, sigma) noise
  (clipped to [-1, 1]); ``mode`` and ``average`` are the noise-free action, since the mode and
  the mean of a deterministic policy are its action."""
  if behavior == 'stochastic':
    return jnp.clip(action + sigma * jax.random.normal(key, action.shape), -1.0, 1.0)
  if behavior in ('mode', 'average'):
    return action
  raise ValueError(f'Unknown eval_behavior_policy_type {behavior!r}; '
                   "allowed: 'stochastic', 'mode', 'average'")
