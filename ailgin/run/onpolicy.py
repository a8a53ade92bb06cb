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
import jax
import jax.numpy as jnp
import numpy as np

from ailgin import agent as agent_lib
from ailgin.discriminator import absorbing
from ailgin.rl import ppo
from ailgin.run import evaluation, normalization, runio
from ailgin.tasks import envs


def make_update(exp):
  """The jitted iteration update of ``exp`` (an Experiment whose learner is PPO)."""
  learner, disc, agent = exp.rl, exp.disc, exp.agent
  gamma, lam = exp.discount, learner.config.gae_lambda

  def update(rl_state, disc_state, rollout, disc_batches, stats, key):
    k_disc, k_rl = jax.random.split(key)
    batch = agent_lib.normalize_batch(stats, rollout)
    info = {}
    if disc is not None:
      logp_fn = lambda o, a: learner.log_prob(rl_state.policy_params, o, a)
      disc_state, disc_info = agent_lib.discriminator_steps(
          disc, disc_state, disc_batches['expert'], disc_batches['policy'], stats, k_disc, logp_fn)
      info.update(disc_info)
      rewards = agent.rewards(disc_state, batch, logp_fn)
      info.update(agent.reward_info(disc_state, {**batch, 'reward': rewards}, stats, logp_fn))
      r_abs = info['reward_absorbing']
    else:
      rewards, r_abs = batch['reward'], 0.0
    info['reward_mean'] = rewards.mean()
    values = learner.values(rl_state.value_params, batch['obs'])
    next_values = learner.values(rl_state.value_params, batch['next_obs'])
    into_absorbing = rollout['next_obs'][..., -1] > 0.5
    next_values = jnp.where(into_absorbing, r_abs / (1.0 - gamma), next_values)
    adv, ret = ppo.gae(rewards, values, next_values, batch['terminal'], batch['end'], gamma, lam)
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]),
                        {'obs': batch['obs'], 'pre_tanh': rollout['pre_tanh'],
                         'logp': rollout['logp'], 'advantage': adv, 'return': ret})
    rl_state, rl_info = learner.update(rl_state, flat, k_rl)
    info.update(rl_info)
    return rl_state, disc_state, info

  sample = jax.jit(lambda params, stats, obs, key: learner.sample(
      params, normalization.normalize(stats, obs), key))
  return jax.jit(update), sample


def disc_steps_per_iteration(exp):
  """C44 discriminator steps per RL gradient step; PPO takes C10 x C11 of those."""
  cfg = exp.rl.config
  return exp.discriminator_to_rl_updates_ratio * cfg.num_epochs * cfg.num_minibatches


def fresh_env_state(exp):
  n = exp.batch_size
  obs = np.stack([env.reset(seed=evaluation.episode_seed(exp.seed, 0, i))[0]
                  for i, env in enumerate(exp.ppo_envs)])
  if exp.obs_normalization == 'online':
    exp.running_stats.update(obs)
  return {'obs': obs, 'next_episode': n, 'returns': np.zeros(n), 'lengths': np.zeros(n, int),
          'sims': None}


def collect(exp, state, sample, stats):
  """C9 steps of every environment with the current policy; returns [T, B] arrays.

  Actions are sampled with the normalization ``stats`` the update will use too (online
  statistics keep accumulating meanwhile, for the next iteration).
  """
  envs_, es = exp.ppo_envs, state['envs']
  T = exp.rl.config.unroll_length
  keys = ['obs', 'action', 'pre_tanh', 'logp', 'next_obs', 'terminated', 'truncated', 'reward']
  out = {k: [] for k in keys}
  for _ in range(T):
    state['key'], k = jax.random.split(state['key'])
    a, u, logp = (np.asarray(x) for x in sample(state['rl'].policy_params, stats,
                                                  jnp.asarray(absorbing.add_flag(es['obs'])), k))
    step = [env.step(a[i]) for i, env in enumerate(envs_)]
    nxt = np.stack([s[0] for s in step])
    term = np.array([s[2] for s in step])
    trunc = np.array([s[3] for s in step])
    rew = np.array([s[1] for s in step], np.float32)
    for key_, v in zip(keys, (es['obs'], a, u, logp, nxt, term, trunc, rew)):
      out[key_].append(v)
    if exp.obs_normalization == 'online':
      exp.running_stats.update(nxt)
    es['returns'] += rew
    es['lengths'] += 1
    obs = nxt.copy()
    for i in np.flatnonzero(term | trunc):
      runio.end_episode(state, es['returns'][i], es['lengths'][i])
      es['returns'][i], es['lengths'][i] = 0.0, 0
      obs[i] = envs_[i].reset(seed=evaluation.episode_seed(exp.seed, 0, es['next_episode']))[0]
      es['next_episode'] += 1
      if exp.obs_normalization == 'online':
        exp.running_stats.update(obs[i][None])
    es['obs'] = obs
  state['step'] += T * len(envs_)
  return {k: np.stack(v) for k, v in out.items()}


def to_transitions(exp, roll):
  """[T, B] rollout -> the update's inputs and the discriminator replay's transitions."""
  absorbing_on = exp.explicit_absorbing_state
  obs, nxt = absorbing.add_flag(roll['obs']), absorbing.add_flag(roll['next_obs'])
  term = roll['terminated']
  if absorbing_on:
    nxt = np.where(term[..., None], absorbing.absorbing_obs(exp.obs_dim), nxt)
  rollout = {'obs': obs, 'action': roll['action'], 'next_obs': nxt,
             'pre_tanh': roll['pre_tanh'], 'logp': roll['logp'], 'reward': roll['reward'],
             'terminal': (term & (not absorbing_on)).astype(np.float32),
             'end': (term | roll['truncated']).astype(np.float32)}
  flat = lambda x: x.reshape((-1,) + x.shape[2:])
  replay = absorbing.process(flat(roll['obs']), flat(roll['action']), flat(roll['next_obs']),
                             flat(term), absorbing_on)
  n = len(replay['obs'])
  replay.update(reward=np.zeros(n, np.float32), end=np.zeros(n, np.float32))
  return rollout, replay


def disc_batches(exp):
  """The iteration's discriminator batches: [steps, C7] expert and replayed policy transitions."""
  if not exp.imitation:
    return {}
  k, b = disc_steps_per_iteration(exp), exp.batch_size
  idx = exp.rng.integers(0, len(exp.expert['obs']), size=(k, b))
  return {'expert': {key: v[idx] for key, v in exp.expert.items()},
          'policy': exp.replay.sample(exp.rng, (k, b), exp.gail_max_replay_size)}


def iteration(exp, state, update, sample):
  stats = exp.stats()
  roll = collect(exp, state, sample, stats)
  rollout, transitions = to_transitions(exp, roll)
  exp.replay.add(transitions)
  state['key'], key = jax.random.split(state['key'])
  rl_state, disc_state, info = update(state['rl'], state['disc'], rollout, disc_batches(exp),
                                      stats, key)
  return rl_state, disc_state, {k: float(v) for k, v in info.items()}


def save_envs(exp, state):
  state['envs']['sims'] = [envs.get_state(env) for env in exp.ppo_envs]


def restore_envs(exp, state):
  for env, sim in zip(exp.ppo_envs, state['envs']['sims']):
    env.reset(seed=0)
    envs.set_state(env, sim)
