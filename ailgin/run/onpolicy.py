"""The on-policy loop of PPO (C8 = 'ppo'): fragments from C7 parallel environments.

Each iteration steps C7 environments for C9 steps, adds the transitions to the
discriminator's replay of policy transitions (C43), trains the discriminator for C44 steps per
RL gradient step of the iteration (C44 x C10 x C11 steps, each on C7 expert + C7 policy
transitions, all before the RL update as in App. C), recomputes every reward from it, and runs
PPO's C10 epochs of C11 minibatches on the fragments.

Absorbing state (C32) under PPO: a terminal step leads into the absorbing state, whose value is
that of staying there forever, r_abs / (1 - discount), with r_abs the reward of the
absorbing -> absorbing transition under the current discriminator.
"""
import sys
import time
from typing import Callable, Dict, NamedTuple, Sequence, Tuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from ailgin import absorbing, agent as agent_lib, normalization, types
from ailgin.rl import ppo
from ailgin.run import evaluation, metrics, stopping
from ailgin.tasks import envs as envs_lib
from ailgin.run.state import Loop, ParallelEnvs, RunState


class Steps(NamedTuple):
  """C9 steps of the C7 environments, [T, B, ...], raw observations."""
  obs: types.Array
  action: types.Array
  pre_tanh: types.Array  # The sampled action before its tanh.
  logp: types.Array  # Its log probability.
  next_obs: types.Array
  terminated: types.Array
  truncated: types.Array
  reward: types.Array


class Rollout(NamedTuple):
  """The update's input: Steps with the absorbing indicator and C32 applied (the fields of a
  Transition, in the same order, and PPO's ``logp`` and ``pre_tanh``)."""
  action: types.Array
  end: types.Array
  logp: types.Array
  next_obs: types.Array
  obs: types.Array
  pre_tanh: types.Array
  reward: types.Array
  terminal: types.Array


def make_update(agent: agent_lib.Agent, discount: float) -> Tuple[Callable, Callable]:
  """The jitted iteration update of ``agent`` (whose learner is PPO) and its jitted sampler."""
  learner, disc = agent.rl, agent.discriminator
  gamma, lam = discount, learner.config.gae_lambda

  def update(rl_state, disc_state, rollout, disc_batches, stats, key):
    k_disc, k_rl = jax.random.split(key)
    batch = agent_lib.normalize_batch(stats, rollout)
    info = {}
    if disc is not None:
      logp_fn = lambda o, a: learner.log_prob(rl_state.policy_params, o, a)
      expert, policy = disc_batches
      disc_state, disc_info = agent_lib.discriminator_steps(disc, disc_state, expert, policy,
                                                            stats, k_disc, logp_fn)
      info.update(disc_info)
      rewards = agent.rewards(disc_state, batch, logp_fn)
      info.update(agent.reward_info(disc_state, batch._replace(reward=rewards), stats, logp_fn))
      r_abs = info['reward_absorbing']
    else:
      rewards, r_abs = batch.reward, 0.0
    info['reward_mean'] = rewards.mean()
    values = learner.values(rl_state.value_params, batch.obs)
    next_values = learner.values(rl_state.value_params, batch.next_obs)
    into_absorbing = rollout.next_obs[..., -1] > 0.5
    next_values = jnp.where(into_absorbing, r_abs / (1.0 - gamma), next_values)
    adv, ret = ppo.gae(rewards, values, next_values, batch.terminal, batch.end, gamma, lam)
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]),
                        ppo.Batch(advantage=adv, logp=rollout.logp, obs=batch.obs,
                                  pre_tanh=rollout.pre_tanh, returns=ret))
    rl_state, rl_info = learner.update(rl_state, flat, k_rl)
    info.update(rl_info)
    return rl_state, disc_state, info

  sample = jax.jit(lambda params, stats, obs, key: learner.sample(
      params, normalization.normalize(stats, obs), key))
  return jax.jit(update), sample


def disc_steps_per_iteration(discriminator_steps: int, ppo_config: ppo.PPO) -> int:
  """C44 discriminator steps per RL gradient step; PPO takes C10 x C11 of those."""
  return discriminator_steps * ppo_config.num_epochs * ppo_config.num_minibatches


def fresh_env_state(envs: Sequence[gym.Env], seed: int,
                    normalizer: normalization.Normalizer) -> ParallelEnvs:
  """The parallel environments' first observations and episode counters."""
  n = len(envs)
  obs = np.stack([env.reset(seed=evaluation.episode_seed(seed, evaluation.TRAIN_STREAM, i))[0]
                  for i, env in enumerate(envs)])
  normalizer.observe(obs)
  return ParallelEnvs(obs=obs, next_episode=n, returns=np.zeros(n), lengths=np.zeros(n, int),
                      sims=None)


def parallel_envs(state: RunState) -> ParallelEnvs:
  """``state.envs``, which ``train`` sets before any iteration."""
  if state.envs is None:
    raise RuntimeError('the on-policy state has no parallel environments (train sets them)')
  return state.envs


def collect(envs: Sequence[gym.Env], state: RunState, sample: Callable, stats: types.Stats,
            unroll_length: int, seed: int, normalizer: normalization.Normalizer) -> Steps:
  """C9 steps of every environment with the current policy; returns [T, B] arrays.

  Actions are sampled with the normalization ``stats`` the update will use too (online
  statistics keep accumulating meanwhile, for the next iteration).
  """
  es = parallel_envs(state)
  out = []
  for _ in range(unroll_length):
    state.key, k = jax.random.split(state.key)
    a, u, logp = (np.asarray(x) for x in sample(state.rl.policy_params, stats,
                                                  jnp.asarray(absorbing.add_flag(es['obs'])), k))
    step = [env.step(a[i]) for i, env in enumerate(envs)]
    nxt = np.stack([s[0] for s in step])
    term = np.array([s[2] for s in step])
    trunc = np.array([s[3] for s in step])
    rew = np.array([s[1] for s in step], np.float32)
    out.append(Steps(es['obs'], a, u, logp, nxt, term, trunc, rew))
    normalizer.observe(nxt)
    es['returns'] += rew
    es['lengths'] += 1
    obs = nxt.copy()
    for i in np.flatnonzero(term | trunc):
      state.end_episode(es['returns'][i], es['lengths'][i])
      es['returns'][i], es['lengths'][i] = 0.0, 0
      obs[i] = envs[int(i)].reset(
          seed=evaluation.episode_seed(seed, evaluation.TRAIN_STREAM, es['next_episode']))[0]
      es['next_episode'] += 1
      normalizer.observe(obs[i][None])
    es['obs'] = obs
  state.step += unroll_length * len(envs)
  return Steps(*(np.stack(field) for field in zip(*out)))


def to_transitions(roll: Steps, explicit_absorbing_state: bool) -> Tuple[Rollout, types.Transition]:
  """[T, B] rollout -> the update's inputs and the discriminator replay's transitions."""
  obs, nxt = absorbing.add_flag(roll.obs), absorbing.add_flag(roll.next_obs)
  term = roll.terminated
  if explicit_absorbing_state:
    nxt = np.where(term[..., None], absorbing.absorbing_obs(roll.obs.shape[-1]), nxt)
  rollout = Rollout(action=roll.action, end=(term | roll.truncated).astype(np.float32),
                    logp=roll.logp, next_obs=nxt, obs=obs, pre_tanh=roll.pre_tanh,
                    reward=roll.reward,
                    terminal=(term & (not explicit_absorbing_state)).astype(np.float32))
  flat = lambda x: x.reshape((-1,) + x.shape[2:])
  processed = absorbing.process(flat(roll.obs), flat(roll.action), flat(roll.next_obs),
                                flat(term), explicit_absorbing_state)
  n = len(processed['obs'])
  replay = types.transitions(**processed, reward=np.zeros(n, np.float32),
                             end=np.zeros(n, np.float32))
  return rollout, replay


def iteration(state: RunState, loop: Loop, update: Callable, sample: Callable,
              disc_steps: int) -> Dict[str, float]:
  """One iteration: collect C7 x C9 steps, add them to the discriminator's replay, then the
  fused update (``disc_steps`` discriminator steps, then PPO); returns the logged values."""
  stats = loop.normalizer.stats()
  roll = collect(loop.envs, state, sample, stats, loop.agent.rl.config.unroll_length, loop.seed,
                 loop.normalizer)
  rollout, transitions = to_transitions(roll, loop.config.imitation.explicit_absorbing_state)
  loop.replay.add(transitions)
  state.key, key = jax.random.split(state.key)
  state.rl, state.disc, info = update(state.rl, state.disc, rollout,
                                      loop.sampler.discriminator((disc_steps,)), stats, key)
  return {k: float(v) for k, v in info.items()}


def save_envs(envs: Sequence[gym.Env], state: RunState) -> None:
  parallel_envs(state)['sims'] = [envs_lib.get_state(env) for env in envs]


def restore_envs(envs: Sequence[gym.Env], state: RunState, seed: int,
                 normalizer: normalization.Normalizer) -> None:
  """Continues each env's episode where it was saved; an env whose simulator state could not be
  read (envs.get_state: None) starts a new episode instead, its interrupted one dropped."""
  es = parallel_envs(state)
  for i, (env, sim) in enumerate(zip(envs, es['sims'] or [None] * len(envs))):
    if sim is not None:
      env.reset(seed=0)
      envs_lib.set_state(env, sim)
      continue
    print(f'resuming: env {i} has no simulator state to restore (ailgin.tasks.envs.get_state): its '
          f'interrupted episode (step {int(es["lengths"][i])}) is dropped and a new one starts',
          file=sys.stderr)
    es['obs'][i] = env.reset(seed=evaluation.episode_seed(seed, evaluation.TRAIN_STREAM,
                                                          es['next_episode']))[0]
    es['next_episode'] += 1
    es['returns'][i], es['lengths'][i] = 0.0, 0
    normalizer.observe(es['obs'][i][None])


def train(state: RunState, loop: Loop) -> None:
  """Trains from ``state`` (a RunState, fresh or restored, its ``envs`` set where it was saved;
  advanced in place) to the schedule's ``num_env_steps`` with the parts of ``loop`` (a Loop of
  C7 environments, whose episodes reset with seeds of (``loop.seed``, TRAIN_STREAM, i)), then
  checkpoints.
  """
  envs, seed, normalizer, recorder = loop.envs, loop.seed, loop.normalizer, loop.recorder
  imitation, schedule = loop.config.imitation, loop.schedule
  update, sample = make_update(loop.agent, loop.config.run.discount)
  cfg = loop.agent.rl.config
  if state.envs is not None:
    restore_envs(envs, state, seed, normalizer)
  else:
    state.envs = fresh_env_state(envs, seed, normalizer)
  last_ckpt = state.step
  t_log, steps_log = time.time(), state.step
  disc_steps = disc_steps_per_iteration(imitation.discriminator_to_rl_updates_ratio, cfg)

  def save(state):
    save_envs(envs, state)
    loop.checkpoint(state)

  while state.step < schedule.num_env_steps:
    info = iteration(state, loop, update, sample, disc_steps)
    metrics.check_finite(info, state.step, recorder.writer.workdir)
    recorder.update(state, info, cfg.num_epochs * cfg.num_minibatches)
    recorder.env_steps(state.step, training=True)
    while (len(state.evals) < len(schedule.eval_steps)
           and state.step >= schedule.eval_steps[len(state.evals)]):
      recorder.evaluation_starts()
      recorder.evaluation(loop.evaluator.evaluate(state, normalizer.stats()))
    sps = (state.step - steps_log) / (time.time() - t_log)
    t_log, steps_log = time.time(), state.step
    recorder.train_row(state, sps)
    if state.step - last_ckpt >= schedule.checkpoint_interval:
      save(state)
      last_ckpt = state.step
    stopping.check(state, save)
  save(state)
