"""PPO (C7, C9-C15) with the paper's tanh-Gaussian policy, as pure functions.

Each policy update gathers C7 fragments of C9 transitions, then makes C10 passes over them,
each split into C11 minibatches: clipped surrogate with epsilon C12, entropy cost C13, Adam
with learning rate C14, GAE with lambda C15 and discount C6.
"""
import dataclasses
from typing import Any, NamedTuple, Tuple

import flax
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin import gradient
from ailgin.rl import networks
from ailgin.types import Array, Info, Params


@gin.configurable
@dataclasses.dataclass(frozen=True)
class PPO:
  unroll_length: int  # C9
  num_epochs: int  # C10
  num_minibatches: int  # C11
  clipping_epsilon: float  # C12
  entropy_cost: float  # C13
  learning_rate: float  # C14
  gae_lambda: float  # C15


class Batch(NamedTuple):
  """PPO's update input, flat [N, ...]: the fragments' observations (normalized), their
  sampled pre-tanh actions and log probabilities, advantages and returns (GAE)."""
  advantage: Array
  logp: Array
  obs: Array
  pre_tanh: Array
  returns: Array


@flax.struct.dataclass
class PPOState:
  policy_params: Params
  value_params: Params
  opt_state: optax.OptState


def gae(rewards: Array, values: Array, next_values: Array, terminals: Array, ends: Array,
        discount: float, lam: float) -> Tuple[Array, Array]:
  """Generalized advantage estimation over the time axis (axis 0) of [T, ...] arrays.

  delta_t = r_t + discount * (1 - terminal_t) * V(s_{t+1}) - V(s_t);
  A_t = delta_t + discount * lam * (1 - end_t) * A_{t+1}, where ``end_t`` marks the last step
  of an episode (terminated or truncated), so advantages never run into the next episode.
  Returns (advantages, returns = advantages + values).
  """
  deltas = rewards + discount * (1.0 - terminals) * next_values - values
  factors = discount * lam * (1.0 - ends)

  def step(next_adv, x):
    delta, factor = x
    adv = delta + factor * next_adv
    return adv, adv

  _, adv = jax.lax.scan(step, jnp.zeros_like(deltas[0]), (deltas, factors), reverse=True)
  return adv, adv + values


def clipped_surrogate(ratio: Array, advantages: Array, epsilon: float) -> Array:
  """-mean(min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A))."""
  return -jnp.mean(jnp.minimum(ratio * advantages,
                               jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon) * advantages))


class PPOLearner(networks.TanhGaussianPolicy):

  def __init__(self, config: PPO, spec: networks.NetworkSpec, obs_dim: int, action_dim: int,
               discount: float):
    self.config, self.discount = config, discount
    self.obs_dim, self.action_dim = obs_dim, action_dim
    self.window = None
    self.policy: Any = networks.Policy(action_dim, spec)
    self.value: Any = spec.critic_mlp(1)
    self.optimizer = optax.adam(config.learning_rate)

  def init(self, key: Array) -> PPOState:
    k1, k2 = jax.random.split(key)
    obs = jnp.zeros((1, self.obs_dim))
    params = (self.policy.init(k1, obs), self.value.init(k2, obs))
    return PPOState(params[0], params[1], self.optimizer.init(params))

  def values(self, value_params: Params, obs: Array) -> Array:
    return self.value.apply(value_params, obs)[..., 0]

  def sample(self, policy_params: Params, obs: Array, key: Array) -> Tuple[Array, Array, Array]:
    """(action, pre-tanh sample, log prob) of training actions."""
    dist = self.dist(policy_params, obs)
    u = dist.sample_pre_tanh(key)
    return jnp.tanh(u), u, dist.log_prob_pre_tanh(u)

  def loss(self, params: Tuple[Params, Params], batch: Batch) -> Tuple[Array, Info]:
    policy_params, value_params = params
    dist = self.dist(policy_params, batch.obs)
    logp = dist.log_prob_pre_tanh(batch.pre_tanh)
    adv = batch.advantage
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    policy_loss = clipped_surrogate(jnp.exp(logp - batch.logp), adv,
                                    self.config.clipping_epsilon)
    value_loss = 0.5 * jnp.mean((self.values(value_params, batch.obs) - batch.returns) ** 2)
    # Entropy of the Gaussian before the tanh (the squashed one has no closed form).
    entropy = jnp.mean(jnp.sum(0.5 * jnp.log(2 * jnp.pi * jnp.e * dist.std ** 2), axis=-1))
    loss = policy_loss + value_loss - self.config.entropy_cost * entropy
    return loss, {'policy_loss': policy_loss, 'value_loss': value_loss, 'entropy': entropy}

  def update(self, state: PPOState, batch: Batch, key: Array) -> Tuple[PPOState, Info]:
    """C10 epochs of C11 minibatches over ``batch`` (flat [N, ...] transitions)."""
    n = batch.obs.shape[0]
    m = self.config.num_minibatches
    size = n // m

    def epoch(carry, key):
      perm = jax.random.permutation(key, n)[:size * m].reshape(m, size)

      def minibatch(carry, idx):
        params, opt_state = carry
        mb = jax.tree.map(lambda x: x[idx], batch)
        params, opt_state, info = gradient.step(self.loss, params, opt_state, self.optimizer, mb,
                                                has_aux=True)
        return (params, opt_state), info

      return jax.lax.scan(minibatch, carry, perm)

    carry = ((state.policy_params, state.value_params), state.opt_state)
    (params, opt_state), infos = jax.lax.scan(
        epoch, carry, jax.random.split(key, self.config.num_epochs))
    return PPOState(params[0], params[1], opt_state), jax.tree.map(jnp.mean, infos)
