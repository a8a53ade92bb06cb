"""D4PG (C21, C23-C26): a deterministic actor with a C51-style distributional critic.

As in the paper: a single actor, uniform replay, n-step returns (C25) whose imitation reward
is recomputed for every step of the window, and target networks copied in full every 100
training batches.
"""
import dataclasses
from typing import Any, Tuple
import flax.linen as nn
import gin
import jax
import jax.numpy as jnp
import optax

from ailgin import absorbing, gradient
from ailgin.rl import networks, td3
from ailgin.rl.td3 import DeterministicPolicy, noisy_act
from ailgin.types import Array, Info, Params, Transition


@gin.configurable
@dataclasses.dataclass(frozen=True)
class D4PG:
  """Attributes: learning_rate (C26, actor and critic), sigma (C21, exploration noise std),
  num_atoms (C23), vmax (C24: atoms evenly spaced on [-vmax, vmax]), n_step (C25)."""
  learning_rate: float
  sigma: float
  num_atoms: int
  vmax: float
  n_step: int
  target_period: int = 100  # Not a paper choice: minibatches between target network copies.


class DistributionalCritic(nn.Module):
  """Logits over ``num_atoms`` return atoms for Q(s, a)."""
  spec: networks.NetworkSpec
  num_atoms: int

  @nn.compact
  def __call__(self, obs, actions):
    return self.spec.critic_mlp(self.num_atoms)(jnp.concatenate([obs, actions], axis=-1))


def categorical_projection(target_atoms: Array, probs: Array, support: Array) -> Array:
  """Projects the distribution with mass ``probs`` [B, K] at ``target_atoms`` [B, K] onto the
  evenly spaced ``support`` [K] (C51): each atom's mass is split linearly between its two
  neighbouring support points; atoms beyond the edges give all their mass to the edge."""
  vmin, vmax = support[0], support[-1]
  delta = support[1] - support[0]
  z = jnp.clip(target_atoms, vmin, vmax)
  # Weight of each target atom j on each support point i: max(0, 1 - |z_j - s_i| / delta).
  weights = jnp.clip(1.0 - jnp.abs(z[:, None, :] - support[None, :, None]) / delta, 0.0, 1.0)
  return jnp.sum(weights * probs[:, None, :], axis=-1)


def n_step_return(rewards: Array, terminals: Array, mask: Array,
                  discount: float) -> Tuple[Array, Array]:
  """For windows [B, n]: (sum_k discount^k r_k over the valid steps, bootstrap discount).

  ``mask`` marks the valid steps (a prefix: the window stops at an episode end). The bootstrap
  discount is discount^m for m valid steps, zero if the last valid step terminated.
  """
  n = rewards.shape[1]
  powers = discount ** jnp.arange(n)
  ret = jnp.sum(powers * rewards * mask, axis=1)
  m = jnp.sum(mask, axis=1)
  last_terminal = jnp.take_along_axis(terminals, (m - 1).astype(jnp.int32)[:, None], axis=1)[:, 0]
  return ret, (discount ** m) * (1.0 - last_terminal)


class D4PGLearner:

  def __init__(self, config: D4PG, spec: networks.NetworkSpec, obs_dim: int, action_dim: int,
               discount: float):
    self.config, self.discount = config, discount
    self.obs_dim, self.action_dim = obs_dim, action_dim
    self.window = config.n_step  # The replay serves n-step windows (see FifoReplay).
    self.policy: Any = DeterministicPolicy(action_dim, spec)
    self.critic: Any = DistributionalCritic(spec, config.num_atoms)
    self.support = jnp.linspace(-config.vmax, config.vmax, config.num_atoms)
    self.optimizer = optax.adam(config.learning_rate)

  def init(self, key: Array) -> td3.ActorCriticState:
    policy_params, critic_params = td3.init_actor_critic(self.policy, self.critic, key,
                                                         self.obs_dim, self.action_dim)
    return td3.ActorCriticState(policy_params, policy_params, critic_params, critic_params,
                     self.optimizer.init(policy_params), self.optimizer.init(critic_params),
                     jnp.zeros((), jnp.int32))

  def mode(self, policy_params: Params, obs: Array) -> Array:
    return self.policy.apply(policy_params, obs)

  def critic_loss(self, critic_params: Params, state: td3.ActorCriticState,
                  batch: Transition) -> Tuple[Array, Info]:
    """Cross-entropy to the projected n-step target. ``batch`` fields have a window axis n."""
    ret, boot = n_step_return(batch.reward, batch.terminal, batch.mask, self.discount)
    m = jnp.sum(batch.mask, axis=1).astype(jnp.int32)
    last_next = jnp.take_along_axis(batch.next_obs, (m - 1)[:, None, None], axis=1)[:, 0]
    next_a = absorbing.zero_action_at_absorbing(
        self.policy.apply(state.target_policy_params, last_next), last_next)
    next_probs = jax.nn.softmax(self.critic.apply(state.target_critic_params, last_next, next_a))
    target_atoms = ret[:, None] + boot[:, None] * self.support[None]
    target = jax.lax.stop_gradient(categorical_projection(target_atoms, next_probs, self.support))
    logits = self.critic.apply(critic_params, batch.obs[:, 0], batch.action[:, 0])
    loss = -jnp.mean(jnp.sum(target * jax.nn.log_softmax(logits), axis=-1))
    q = jnp.sum(jax.nn.softmax(logits) * self.support, axis=-1)
    return loss, {'critic_loss': loss, 'q_mean': q.mean()}

  def policy_loss(self, policy_params: Params, critic_params: Params, obs: Array) -> Array:
    action = self.policy.apply(policy_params, obs)
    probs = jax.nn.softmax(self.critic.apply(critic_params, obs, action))
    return -absorbing.ordinary_mean(jnp.sum(probs * self.support, axis=-1), obs)

  def update(self, state: td3.ActorCriticState, batch: Transition,
             key: Array) -> Tuple[td3.ActorCriticState, Info]:
    del key
    critic_params, critic_opt, info = gradient.step(
        self.critic_loss, state.critic_params, state.critic_opt, self.optimizer, state, batch,
        has_aux=True)
    policy_params, policy_opt, loss = gradient.step(
        self.policy_loss, state.policy_params, state.policy_opt, self.optimizer, critic_params,
        batch.obs[:, 0])
    step = state.step + 1
    copy = step % self.config.target_period == 0
    pick = lambda new, old: jax.tree.map(lambda n, o: jnp.where(copy, n, o), new, old)
    state = td3.ActorCriticState(policy_params, pick(policy_params, state.target_policy_params),
                      critic_params, pick(critic_params, state.target_critic_params),
                      policy_opt, critic_opt, step)
    return state, {**info, 'policy_loss': loss}

  def act(self, policy_params: Params, obs: Array, key: Array, behavior: str) -> Array:
    return noisy_act(self.policy.apply(policy_params, obs), key, behavior, self.config.sigma)
