"""The off-policy loop (SAC, TD3, D4PG): one env step at a time, fused updates (App. C).

After every env step past the warm-up (``min_replay_size``), the replay ratio (C27 / C7) adds
to a credit of minibatches; each update call spends C56 of it on N fused updates, each of C44
discriminator steps then one RL step (ailgin.agent). ``train`` takes everything it uses as
its parts (a ``Loop``) from ailgin.run.experiment.
"""
import math
import time
from typing import Dict, Optional, Sequence, Tuple

import gymnasium as gym
import jax
import numpy as np

from ailgin import absorbing, types
from ailgin.agent import Agent
from ailgin.normalization import Normalizer
from ailgin.run import evaluation, metrics, stopping
from ailgin.types import Params, Stats, Transition, UpdateBatches
from ailgin.run.state import Loop, RunState
from ailgin.run.replay import FifoReplay


def updates_per_env_step(samples_per_insert: int, batch_size: int) -> float:
  """RL batches per env step by the paper's rule (C27 vs C7): spi / B, fractional when B > spi."""
  return samples_per_insert / batch_size


def planned_updates(num_env_steps: int, min_replay_size: int, samples_per_insert: int,
                    batch_size: int, grad_updates_per_batch: int) -> int:
  """The RL gradient steps a run of this schedule makes (``train``'s credit rule from the first
  step at which the replay holds ``min_replay_size`` transitions; absorbing transitions, which
  reach it a little sooner, left out)."""
  steps = num_env_steps - max(min_replay_size, 1) + 1
  per_step = updates_per_env_step(samples_per_insert, batch_size)
  return max(0, int(steps * per_step // grad_updates_per_batch) * grad_updates_per_batch)


def spend_credit(state: RunState, grad_updates_per_batch: int) -> int:
  """Spends the accumulated credit on whole update calls (each of C56 = N updates) and returns
  how many it paid for; the rest stays in ``state.credit``.

  After every env step past the warm-up the credit grows by C27 / C7 (``updates_per_env_step``);
  each call spends N of it. With C27 / C7 > N that is several calls in one env step (C27 = 1024,
  C7 = 64, N = 1: 16 calls), so after T env steps the agent has made T * C27 / C7 updates rounded
  down to whole groups of N, and C56 leaves the replay ratio as it is (App. C).
  """
  calls = int(state.credit // grad_updates_per_batch)
  state.credit -= calls * grad_updates_per_batch
  return calls


def expert_batch_size(batch_size: int, expert_replay: float) -> int:
  """Expert transitions in each RL minibatch of ``batch_size`` for policy:expert ratio C33.

  round(C7 / (C33 + 1)), floored at one so that a finite C33 always replays the demonstrations:
  with C7 < C33 + 1 the ratio is coarser than C33 (C7 = 64, C33 = 256 gives 63:1). The count is
  fixed, so every batch has the same shape and the update compiles once.
  """
  ratio = float(expert_replay)
  if math.isinf(ratio):
    return 0
  return max(1, int(round(batch_size / (ratio + 1.0))))


def one_step_windows(batch: Transition, window: int) -> Transition:
  """Demonstrations are subsampled, not sequences: as n-step windows they have one valid step."""
  def pad(x):
    return np.concatenate([x[:, :, None], np.zeros(x.shape[:2] + (window - 1,) + x.shape[2:],
                                                   x.dtype)], axis=2)
  return jax.tree.map(pad, batch._replace(mask=np.ones(batch.obs.shape[:2], np.float32)))


class BatchSampler:
  """The minibatches of the updates, drawn with the numpy generator ``rng``.

  ``rl(n)``: n RL minibatches of C7 transitions, C7 - ``expert_rl`` from the newest C28 of the
  replay (n-step windows for a learner with a ``window``) and ``expert_rl`` demonstrated ones
  (C33). ``discriminator(shape)``: C7 expert and C7 policy transitions (the newest C43) per
  discriminator step, ``shape`` (steps...) in front. Without demonstrations, no discriminator
  batches.
  """

  def __init__(self, replay: FifoReplay, expert: Optional[Transition], rng: np.random.Generator,
               batch_size: int, max_replay_size: int, gail_max_replay_size: int, expert_rl: int = 0,
               window: Optional[int] = None):
    self.replay, self.expert, self.rng = replay, expert, rng
    self.batch_size, self.expert_rl, self.window = batch_size, expert_rl, window
    self.max_replay_size, self.gail_max_replay_size = max_replay_size, gail_max_replay_size

  def _expert(self, shape):
    return types.index(self.expert, self.rng.integers(0, len(self.expert.obs), size=shape))

  def rl(self, n: int) -> Transition:
    b = self.batch_size - self.expert_rl
    if self.window:
      rl = self.replay.sample_sequences(self.rng, (n, b), self.max_replay_size, self.window)
    else:
      rl = self.replay.sample(self.rng, (n, b), self.max_replay_size)
    if self.expert_rl:
      expert = self._expert((n, self.expert_rl))
      if self.window:
        expert = one_step_windows(expert, self.window)
      rl = types.concatenate(rl, expert, axis=1)
    return rl

  def discriminator(self,
                    shape: Sequence[int]) -> Tuple[Optional[Transition], Optional[Transition]]:
    """(expert, policy) transitions of ``shape`` + (C7,), or (None, None) without
    demonstrations."""
    if self.expert is None:
      return None, None
    shape = tuple(shape) + (self.batch_size,)
    return (self._expert(shape),
            self.replay.sample(self.rng, shape, self.gail_max_replay_size))

  def update_batches(self, n: int, discriminator_steps: int) -> UpdateBatches:
    """The batches of one update call: N RL minibatches, N x C44 discriminator ones."""
    rl = self.rl(n)
    expert, policy = self.discriminator((n, discriminator_steps))
    return types.UpdateBatches(expert=expert, policy=policy, rl=rl)


def update(state: RunState, agent: Agent, batches: UpdateBatches, stats: Stats, num_updates: int,
           workdir: str) -> Dict[str, float]:
  """One update call (``num_updates`` fused updates); returns its logged values as floats."""
  state.key, key = jax.random.split(state.key)
  state.rl, state.disc, info = agent.update(state.rl, state.disc, batches, stats,
                                            jax.random.split(key, num_updates))
  info = {k: float(v) for k, v in info.items()}
  metrics.check_finite(info, state.step, workdir)
  return info


def add_step(replay: FifoReplay, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray,
             reward: float, terminated: bool, truncated: bool,
             explicit_absorbing_state: bool) -> None:
  """Adds one env step to the replay (two transitions where C32 adds the absorbing one)."""
  t = absorbing.process(obs[None], action[None], next_obs[None], [terminated],
                        explicit_absorbing_state)
  n = len(t['obs'])
  rewards = np.full(n, reward, np.float32)
  rewards[1:] = 0.0  # The absorbing->absorbing transition has no environment reward.
  end = np.zeros(n, np.float32)
  end[-1] = float(terminated or truncated)  # Where n-step windows stop.
  replay.add(types.transitions(**t, reward=rewards, end=end))


def refill(replay: FifoReplay, env: gym.Env, agent: Agent, policies: Sequence[Tuple[Params, Stats]],
           steps_per_policy: int, seed: int, explicit_absorbing_state: bool) -> None:
  """Adds ``steps_per_policy`` env steps of each policy's exploration behaviour to the replay.

  ``policies`` is a list of (params, normalization stats), e.g. an expert run's snapshots: a
  portable copy (no replay) of a long run resumes on a mixture of the policies it trained on
  rather than on its last one's transitions alone (docs/runs.md). Episode j of
  policy i resets with the seed (``seed``, evaluation.REFILL_STREAM, i, j); the normalization
  statistics are not touched.
  """
  key = jax.random.fold_in(jax.random.PRNGKey(seed), evaluation.REFILL_STREAM)
  for i, (params, stats) in enumerate(policies):
    episode = 0
    obs, _ = env.reset(seed=evaluation.episode_seed(seed, evaluation.REFILL_STREAM, i, episode))
    for _ in range(steps_per_policy):
      action, key = agent.explore(params, stats, obs.astype(np.float32), key)
      action = np.asarray(action)
      next_obs, reward, terminated, truncated, _ = env.step(action)
      add_step(replay, obs, action, next_obs, float(reward), terminated, truncated,
               explicit_absorbing_state)
      obs = next_obs
      if terminated or truncated:
        episode += 1
        obs, _ = env.reset(seed=evaluation.episode_seed(seed, evaluation.REFILL_STREAM, i, episode))


def reset(env: gym.Env, seed: int, state: RunState, normalizer: Normalizer) -> np.ndarray:
  """Starts the next training episode; its first observation joins online statistics."""
  obs, _ = env.reset(seed=evaluation.episode_seed(seed, evaluation.TRAIN_STREAM, state.episode))
  normalizer.observe(obs[None])
  return obs


def train(state: RunState, loop: Loop) -> None:
  """Trains from ``state`` (a RunState, fresh or restored; advanced in place) to the schedule's
  ``num_env_steps`` with the parts of ``loop`` (a Loop of one env), then checkpoints.

  Training episode i resets with a seed of (``loop.seed``, TRAIN_STREAM, i); updates start once
  the replay holds ``min_replay_size`` transitions and follow C27 / C7, C56 and C44.
  """
  replay_cfg, imitation = loop.config.replay, loop.config.imitation
  env, seed, agent, replay = loop.envs[0], loop.seed, loop.agent, loop.replay
  normalizer, recorder, schedule = loop.normalizer, loop.recorder, loop.schedule
  updates_per_step = updates_per_env_step(replay_cfg.samples_per_insert, replay_cfg.batch_size)
  grad_updates_per_batch = replay_cfg.grad_updates_per_batch
  workdir = recorder.writer.workdir
  last_ckpt = state.step
  obs = reset(env, seed, state, normalizer)
  ep_return, ep_length = 0.0, 0
  t_log, steps_log = time.time(), state.step
  eval_steps = set(schedule.eval_steps)
  while state.step < schedule.num_env_steps:
    stats = normalizer.stats()
    action, state.key = agent.explore(state.rl.policy_params, stats, obs.astype(np.float32),
                                      state.key)
    action = np.asarray(action)
    next_obs, raw_reward, terminated, truncated, _ = env.step(action)
    reward = float(raw_reward)
    add_step(replay, obs, action, next_obs, reward, terminated, truncated,
             imitation.explicit_absorbing_state)
    normalizer.observe(next_obs[None])
    obs = next_obs
    ep_return += reward
    ep_length += 1
    state.step += 1
    if len(replay) >= replay_cfg.min_replay_size:
      state.credit += updates_per_step
      for _ in range(spend_credit(state, grad_updates_per_batch)):
        batches = loop.sampler.update_batches(grad_updates_per_batch,
                                              imitation.discriminator_to_rl_updates_ratio)
        info = update(state, agent, batches, normalizer.stats(), grad_updates_per_batch, workdir)
        recorder.update(state, info, grad_updates_per_batch)
    recorder.env_steps(state.step, training=len(replay) >= replay_cfg.min_replay_size)
    if state.step in eval_steps:
      recorder.evaluation_starts()
      recorder.evaluation(loop.evaluator.evaluate(state, normalizer.stats()))
    if state.step % schedule.log_interval == 0:
      sps = (state.step - steps_log) / (time.time() - t_log)  # Over the last interval.
      t_log, steps_log = time.time(), state.step
      recorder.train_row(state, sps)
    if terminated or truncated:
      state.end_episode(ep_return, ep_length)
      ep_return, ep_length = 0.0, 0
      if state.step - last_ckpt >= schedule.checkpoint_interval:
        loop.checkpoint(state)
        last_ckpt = state.step
      stopping.check(state, loop.checkpoint)  # A signal's stop: here, where a resume starts.
      obs = reset(env, seed, state, normalizer)
  if state.step % schedule.log_interval:  # A last, shorter interval: every run has its log.
    recorder.train_row(state, (state.step - steps_log) / (time.time() - t_log))
  loop.checkpoint(state)
