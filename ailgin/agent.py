"""The generic AIL agent: discriminator and RL learner fused into one jitted update (C44, C56).

``Agent.update`` takes N groups of batches (C56) and runs, inside one ``lax.scan``, N times:
C44 discriminator steps (each on C7 expert + C7 policy transitions), then one RL step whose
rewards are recomputed from the current discriminator. Observations are normalized (C55) inside
the update with the statistics passed in, so the same compiled function serves every step.
"""
from typing import TYPE_CHECKING, Any, Callable, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ailgin import absorbing, gradient, normalization, types
from ailgin.types import Array, Info, Params, Stats, Transition

if TYPE_CHECKING:
  from ailgin.discriminator.learner import DiscriminatorLearner, DiscriminatorState

BC_LEARNING_RATE = 1e-4
BC_BATCH_SIZE = 256


def normalize_batch(stats: Stats, batch: Any) -> Any:
  """A batch (a Transition or PPO's Rollout) with its observations and next observations
  normalized (C55)."""
  return batch._replace(obs=normalization.normalize(stats, batch.obs),
                        next_obs=normalization.normalize(stats, batch.next_obs))


def _mean_info(infos):
  return jax.tree.map(jnp.mean, infos)


def discriminator_steps(discriminator: 'DiscriminatorLearner', disc_state: 'DiscriminatorState',
                        expert: Transition, policy: Transition, stats: Stats, key: Array,
                        logp_fn: Optional[Callable] = None) -> Tuple['DiscriminatorState', Info]:
  """The discriminator steps before one RL update (C44, both loops): a scan over [k, B, ...]
  expert and policy batches, normalized with ``stats``; returns the state and mean info."""
  def step(state, x):
    expert, policy, key = x
    return discriminator.update(state, normalize_batch(stats, expert),
                                normalize_batch(stats, policy), key, logp_fn)

  keys = jax.random.split(key, expert.obs.shape[0])
  disc_state, infos = jax.lax.scan(step, disc_state, (expert, policy, keys))
  return disc_state, _mean_info(infos)


class Agent:
  """Holds the learners and the pure, jitted update; no state of its own.

  Args:
    rl: the RL learner (``SACLearner``...), which owns the discount (C6).
    discriminator: a ``DiscriminatorLearner``, or None to train on the environment reward.
    reward_fn: logits -> rewards (C30, C31).
  """

  def __init__(self, rl: Any, discriminator: Optional['DiscriminatorLearner'],
               reward_fn: Optional[Callable]):
    self.rl = rl
    self.discriminator = discriminator
    self.reward_fn = reward_fn  # None without a discriminator.
    self.trace_count = 0  # Incremented when the update is traced; tests check it stays 1.
    self.update = jax.jit(self._update)
    self.act = jax.jit(self._act, static_argnums=(4,))
    self.explore = jax.jit(self._explore)

  def _act(self, policy_params, stats, obs, key, behavior):
    """Actions for raw observations (with the absorbing flag); ``behavior`` is C29's value."""
    return self.rl.act(policy_params, normalization.normalize(stats, obs), key, behavior)

  def _explore(self, policy_params, stats, obs, key):
    """A training action (sampled) for one raw observation; returns (action, next key)."""
    key, sub = jax.random.split(key)
    obs = jnp.concatenate([obs, jnp.zeros(1, obs.dtype)])[None]  # Ordinary state: flag 0.
    return self._act(policy_params, stats, obs, sub, 'stochastic')[0], key

  def imitation(self) -> Tuple['DiscriminatorLearner', Callable]:
    """The discriminator and the reward function, which an imitation agent has."""
    if self.discriminator is None or self.reward_fn is None:
      raise ValueError('this agent trains on the environment reward: it has no discriminator')
    return self.discriminator, self.reward_fn

  def rewards(self, disc_state: 'DiscriminatorState', batch: Any,
              logp_fn: Optional[Callable] = None) -> Array:
    """The imitation reward of every transition of ``batch`` from the current discriminator.

    D4PG's batches hold n-step windows [B, n, ...]: each step of a window gets its own reward.
    """
    discriminator, reward_fn = self.imitation()
    flat = lambda x: x.reshape(-1, x.shape[-1])
    pairs = batch._replace(obs=flat(batch.obs), action=flat(batch.action),
                           next_obs=flat(batch.next_obs))
    logits = discriminator.logits(disc_state, pairs, logp_fn)
    return reward_fn(logits).reshape(batch.reward.shape)

  def absorbing_reward(self, disc_state: 'DiscriminatorState', stats: Stats,
                       logp_fn: Optional[Callable] = None) -> Array:
    """r(absorbing, 0, absorbing) under ``disc_state``, its input normalized with ``stats``."""
    discriminator, _ = self.imitation()
    flag_dim = discriminator.obs_dim
    state = normalization.normalize(stats, jnp.asarray(absorbing.absorbing_obs(flag_dim - 1))[None])
    zero = jnp.zeros(1)
    loop = types.Transition(action=jnp.zeros((1, discriminator.action_dim)), end=zero,
                            mask=None, next_obs=state, obs=state, reward=zero, terminal=zero)
    return self.rewards(disc_state, loop, logp_fn)[0]

  def reward_info(self, disc_state: 'DiscriminatorState', batch: Any, stats: Stats,
                  logp_fn: Optional[Callable] = None) -> Info:
    """What shows an absorbing-state failure coming: mean reward of the ordinary transitions
    of ``batch`` (normalized, rewards filled in) beside that of the absorbing self-loop."""
    weights = 1.0 - batch.obs[..., -1]
    mask = getattr(batch, 'mask', None)  # PPO's Rollout has none.
    if mask is not None:  # n-step windows: padded steps are not transitions.
      weights = weights * mask
    return {'reward_ordinary': jnp.sum(weights * batch.reward) / jnp.maximum(weights.sum(), 1.0),
            'reward_absorbing': self.absorbing_reward(disc_state, stats, logp_fn)}

  def _update(self, rl_state, disc_state, batches, stats, keys):
    """N fused updates; ``keys`` [N] are the per-update PRNG keys.

    batches: UpdateBatches, ``rl`` [N, B, ...] and, with a discriminator, ``expert`` and
    ``policy`` [N, k, B, ...].
    """
    self.trace_count += 1

    def step(carry, xs):
      rl_state, disc_state = carry
      batches, key = xs
      k_disc, k_rl = jax.random.split(key)
      rl_batch = normalize_batch(stats, batches.rl)
      info = {}
      if self.discriminator is not None:
        logp_fn = lambda o, a: self.rl.log_prob(rl_state.policy_params, o, a)
        disc_state, disc_info = discriminator_steps(self.discriminator, disc_state,
                                                    batches.expert, batches.policy, stats,
                                                    k_disc, logp_fn)
        info.update(disc_info)
        rl_batch = rl_batch._replace(reward=self.rewards(disc_state, rl_batch, logp_fn))
        info.update(self.reward_info(disc_state, rl_batch, stats, logp_fn))
      rl_state, rl_info = self.rl.update(rl_state, rl_batch, k_rl)
      info.update(rl_info)
      info['reward_mean'] = rl_batch.reward.mean()
      return (rl_state, disc_state), info

    (rl_state, disc_state), infos = jax.lax.scan(step, (rl_state, disc_state), (batches, keys))
    return rl_state, disc_state, _mean_info(infos)


def with_policy(rl_state: Any, policy_params: Params) -> Any:
  """``rl_state`` with its policy, and the target copy of the policy where it has one (TD3,
  D4PG), set to ``policy_params``: after BC every target starts from the pretrained policy."""
  if hasattr(rl_state, 'target_policy_params'):
    rl_state = rl_state.replace(target_policy_params=policy_params)
  return rl_state.replace(policy_params=policy_params)


def bc_loss(rl: Any, policy_params: Params, obs: Array, actions: Array) -> Array:
  """MSE between the policy's mode and the demonstrated action."""
  pred = rl.mode(policy_params, obs)
  return jnp.mean(jnp.sum((pred - actions) ** 2, axis=-1))


def pretrain_bc(rl: Any, policy_params: Params, expert: Transition, stats: Stats,
                rng: np.random.Generator, num_steps: int, chunk: int = 1000,
                on_chunk: Optional[Callable[[int], None]] = None) -> Tuple[Params, float]:
  """Behavior cloning (C34): ``num_steps`` Adam steps, lr 1e-4, batch 256, MSE loss;
  ``on_chunk(steps done)`` after each jitted chunk of ``chunk`` steps (a progress display).

  ``expert`` holds the demonstration transitions (absorbing ones excluded by the caller);
  minibatches are drawn uniformly with the numpy generator ``rng``. Returns params, final loss.
  """
  optimizer = optax.adam(BC_LEARNING_RATE)
  obs = normalization.normalize(stats, jnp.asarray(expert.obs))
  actions = jnp.asarray(expert.action)

  @jax.jit
  def run(params, opt_state, idx):
    def step(carry, i):
      params, opt_state = carry
      params, opt_state, loss = gradient.step(lambda p: bc_loss(rl, p, obs[i], actions[i]),
                                              params, opt_state, optimizer)
      return (params, opt_state), loss
    (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), idx)
    return params, opt_state, losses[-1]

  opt_state = optimizer.init(policy_params)
  loss = jnp.nan
  done = 0
  while done < num_steps:
    n = min(chunk, num_steps - done)
    idx = rng.integers(0, len(actions), size=(n, BC_BATCH_SIZE))
    policy_params, opt_state, loss = run(policy_params, opt_state, idx)
    done += n
    if on_chunk is not None:
      loss.block_until_ready()  # Shown once computed, not once queued.
      on_chunk(done)
  return policy_params, float(loss)
