"""The training loop of one run: collect, update, evaluate, checkpoint, log (App. C)."""
import hashlib
import math
import os
import sys
import time

import gin
import jax
import jax.numpy as jnp
import numpy as np

from ailgin import agent as agent_lib, config, rl as rl_lib
from ailgin.discriminator import absorbing, learner as discriminator, rewards
from ailgin.rl import networks
from ailgin.run import evaluation, expert_policy, normalization, onpolicy, replay as replay_lib
from ailgin.run import runio
from ailgin.tasks import demos, envs

class NonFiniteLossError(RuntimeError):
  """A loss became NaN or infinite; the last good checkpoint is kept."""


def updates_per_env_step(samples_per_insert, batch_size):
  """RL batches per env step by the paper's rule (C27 vs C7): spi / B, fractional when B > spi."""
  return samples_per_insert / batch_size


def update_calls_due(state, grad_updates_per_batch):
  """Update calls (each of C56 = N updates) that the accumulated credit pays for now.

  After every env step past the warm-up the credit grows by C27 / C7 (``updates_per_env_step``);
  each call spends N of it. With C27 / C7 > N that is several calls in one env step (C27 = 1024,
  C7 = 64, N = 1: 16 calls), so after T env steps the agent has made T * C27 / C7 updates rounded
  down to whole groups of N, and C56 leaves the replay ratio as it is (App. C).
  """
  calls = int(state['credit'] // grad_updates_per_batch)
  state['credit'] -= calls * grad_updates_per_batch
  return calls


def expert_batch_size(batch_size, expert_replay):
  """Expert transitions in each RL minibatch of ``batch_size`` for policy:expert ratio C33.

  round(C7 / (C33 + 1)), floored at one so that a finite C33 always replays the demonstrations:
  with C7 < C33 + 1 the ratio is coarser than C33 (C7 = 64, C33 = 256 gives 63:1). The count is
  fixed, so every batch has the same shape and the update compiles once.
  """
  ratio = float(expert_replay)
  if math.isinf(ratio):
    return 0
  return max(1, int(round(batch_size / (ratio + 1.0))))


def one_step_windows(batch, window):
  """Demonstrations are subsampled, not sequences: as n-step windows they have one valid step."""
  def pad(x):
    return np.concatenate([x[:, :, None], np.zeros(x.shape[:2] + (window - 1,) + x.shape[2:],
                                                   x.dtype)], axis=2)
  out = {key: pad(v) for key, v in batch.items()}
  out['mask'] = pad(np.ones(next(iter(batch.values())).shape[:2], np.float32))
  return out


@gin.configurable
class Experiment:
  """One run. The choice arguments come from the registry through gin (see ailgin.config)."""

  def __init__(self, workdir, seed, task, demonstrations, imitation, discount, batch_size,
               direct_rl_algorithm, samples_per_insert, max_replay_size, eval_behavior_policy_type,
               explicit_absorbing_state, expert_replay, pretrain_with_bc, gail_max_replay_size,
               discriminator_to_rl_updates_ratio, obs_normalization, grad_updates_per_batch,
               num_env_steps, num_evaluations, eval_episodes, min_replay_size, bc_steps,
               score_key=None, policy_snapshots=False, checkpoint_interval=25000, log_interval=1000,
               progress=True):
    envs.check_task(task)  # A missing one is refused by config.check_runnable before this.
    if obs_normalization not in normalization.MODES:
      raise ValueError(f'Unknown obs_normalization {obs_normalization!r}; '
                       f'allowed: {normalization.MODES}')
    self.workdir, self.seed, self.task = workdir, seed, task
    self.score_key = score_key or task
    if imitation and evaluation.expert_score(self.score_key) is None and progress:
      print(f'ailgin-train: no expert score for {self.score_key!r} in {evaluation.SCORES_PATH}: '
            'returns will not be normalized (ailgin-demos --dataset=... --update_scores writes '
            'one).', file=sys.stderr)
    self.imitation = imitation
    self.direct_rl_algorithm = direct_rl_algorithm
    self.batch_size = batch_size
    self.discount = discount
    self.samples_per_insert = samples_per_insert
    self.max_replay_size, self.gail_max_replay_size = max_replay_size, gail_max_replay_size
    self.eval_behavior_policy_type = eval_behavior_policy_type
    self.explicit_absorbing_state = explicit_absorbing_state
    self.expert_replay = expert_replay
    self.pretrain_with_bc, self.bc_steps = pretrain_with_bc, bc_steps
    self.discriminator_to_rl_updates_ratio = discriminator_to_rl_updates_ratio
    self.obs_normalization = obs_normalization
    self.grad_updates_per_batch = grad_updates_per_batch
    self.num_env_steps, self.num_evaluations = num_env_steps, num_evaluations
    self.eval_episodes, self.min_replay_size = eval_episodes, min_replay_size
    # Expert runs keep the policy of every evaluation (ailgin.run.expert_policy) to pick from.
    self.policy_snapshots = policy_snapshots
    self.checkpoint_interval, self.log_interval, self.progress = (
        checkpoint_interval, log_interval, progress)

    self.env = envs.make_env(task, seed=seed)
    self.eval_envs = [envs.make_env(task) for _ in range(eval_episodes)]
    self.obs_dim = self.env.observation_space.shape[0]
    self.action_dim = self.env.action_space.shape[0]
    rng = np.random.default_rng(seed)
    self.expert = None
    if imitation:
      if demonstrations is None:
        raise ValueError('Imitation needs demonstrations: bind demonstrations to a file path.')
      trajectories, _ = demos.load(config.find_data_file(demonstrations), self.obs_dim,
                                   self.action_dim)
      kept = demos.select(trajectories, rng)
      self.expert = absorbing.process(kept['obs'], kept['action'], kept['next_obs'],
                                      kept['terminal'], self.explicit_absorbing_state)
      self.expert['reward'] = np.zeros(len(self.expert['obs']), np.float32)
      self.expert['end'] = np.ones(len(self.expert['obs']), np.float32)  # Subsampled: no windows.
      self.demo_obs = kept['obs']
    self.rng = rng
    flag_dim = self.obs_dim + 1
    config_cls, learner_cls = rl_lib.get(direct_rl_algorithm)
    self.rl = learner_cls(config_cls(), networks.NetworkSpec(), flag_dim, self.action_dim, discount)
    self.disc = None
    reward_fn = None
    if imitation:
      self.disc = discriminator.DiscriminatorLearner(
          discriminator.Discriminator(), flag_dim, self.action_dim, discount)
      reward_fn = rewards.make_reward_fn()
    self.agent = agent_lib.Agent(self.rl, self.disc, reward_fn)
    capacity = min(max(max_replay_size, gail_max_replay_size if imitation else 0),
                   2 * num_env_steps)
    self.replay = replay_lib.FifoReplay(capacity, {
        'obs': ((flag_dim,), np.float32), 'action': ((self.action_dim,), np.float32),
        'next_obs': ((flag_dim,), np.float32), 'terminal': ((), np.float32),
        'reward': ((), np.float32), 'end': ((), np.float32)})
    self.running_stats = normalization.RunningStats(self.obs_dim)
    if imitation and pretrain_with_bc and obs_normalization == 'online':
      # BC trains the policy on the demonstrations' observations: they are the first the policy
      # meets, so online statistics start from them, and BC and the first acting steps see the
      # same normalization (not BC on raw inputs, then acting on normalized ones).
      self.running_stats.update(self.demo_obs)
    self.on_policy = learner_cls.on_policy
    # C33 applies to the off-policy algorithms only.
    self.expert_rl = (expert_batch_size(batch_size, expert_replay)
                      if imitation and not self.on_policy else 0)
    if self.on_policy:
      self.ppo_envs = [envs.make_env(task, seed=seed + 1 + i) for i in range(batch_size)]
    self._identity_stats = normalization.identity_stats(self.obs_dim)
    self._fixed_stats = normalization.stats_of(self.demo_obs) if imitation else None
    self.eval_steps = [int(round(k * num_env_steps / num_evaluations))
                       for k in range(1, num_evaluations + 1)]

  # Normalization statistics of the raw observations (C55).
  def stats(self):
    if self.obs_normalization == 'fixed' and self.imitation:
      return self._fixed_stats
    if self.obs_normalization == 'online' and self.running_stats.count > 0:
      return self.running_stats.stats()
    return self._identity_stats

  def config_hash(self):
    return hashlib.sha256(gin.config_str().encode()).hexdigest()

  def _fresh_state(self):
    key = jax.random.PRNGKey(self.seed)
    key, k_rl, k_disc = jax.random.split(key, 3)
    rl_state = self.rl.init(k_rl)
    disc_state = self.disc.init(k_disc) if self.disc else None
    bc_loss = None
    if self.imitation and self.pretrain_with_bc:
      real = self.expert['obs'][:, -1] == 0  # Absorbing transitions are not demonstrated.
      expert = {k: self.expert[k][real] for k in ('obs', 'action')}
      params, bc_loss = agent_lib.pretrain_bc(self.rl, rl_state.policy_params, expert,
                                              self.stats(), self.rng, self.bc_steps)
      rl_state = agent_lib.with_policy(rl_state, params)
    return {'rl': rl_state, 'disc': disc_state, 'key': key, 'step': 0, 'episode': 0,
            'credit': 0.0, 'evals': [], 'bc_loss': bc_loss, 'last_return': None,
            'episodes': [], 'since_eval': [], 'rl_updates': 0, 'discriminator_updates': 0,
            'last_info': {}}

  def _sample_batches(self):
    n, b, k = self.grad_updates_per_batch, self.batch_size, self.discriminator_to_rl_updates_ratio
    window = self.rl.window
    if window:
      rl = self.replay.sample_sequences(self.rng, (n, b - self.expert_rl), self.max_replay_size,
                                        window)
    else:
      rl = self.replay.sample(self.rng, (n, b - self.expert_rl), self.max_replay_size)
    if self.expert_rl:
      idx = self.rng.integers(0, len(self.expert['obs']), size=(n, self.expert_rl))
      expert = {key: v[idx] for key, v in self.expert.items()}
      if window:
        expert = one_step_windows(expert, window)
      rl = {key: np.concatenate([rl[key], expert[key]], axis=1) for key in rl}
    batches = {'rl': rl}
    if self.imitation:
      idx = self.rng.integers(0, len(self.expert['obs']), size=(n, k, b))
      batches['expert'] = {key: v[idx] for key, v in self.expert.items()}
      batches['policy'] = self.replay.sample(self.rng, (n, k, b), self.gail_max_replay_size)
    return batches

  def evaluate(self, state, index):
    key = jax.random.fold_in(jax.random.PRNGKey(self.seed), 1_000_000 + index)
    stats = self.stats()
    counter = [0]

    def policy_fn(obs):
      counter[0] += 1
      k = jax.random.fold_in(key, counter[0])
      return self.agent.act(state['rl'].policy_params, stats, jnp.asarray(absorbing.add_flag(obs)),
                            k, self.eval_behavior_policy_type)

    seeds = [evaluation.episode_seed(self.seed, 1, index, e) for e in range(self.eval_episodes)]
    returns = evaluation.run_episodes(self.eval_envs, policy_fn, seeds)
    raw = float(np.mean(returns))
    lengths, state['since_eval'] = state['since_eval'], []
    if self.policy_snapshots:
      with open(os.path.join(self.workdir, 'command.txt')) as f:
        command = f.read().strip()
      expert_policy.save(expert_policy.snapshot_prefix(self.workdir, state['step']),
                         jax.device_get(state['rl'].policy_params), stats,
                         {'expert_command': command, 'expert_env_steps': state['step'],
                          'eval_return': raw, 'eval_return_std': float(np.std(returns)),
                          'eval_episodes': self.eval_episodes})
    return {'step': state['step'], 'eval_index': index, 'return': raw,
            'return_std': float(np.std(returns)),
            'normalized_return': evaluation.normalize(self.score_key, raw),
            # Mean length of the training episodes ended since the previous evaluation.
            'train_episode_length': float(np.mean(lengths)) if lengths else None}

  def _checkpoint(self, state):
    if self.on_policy:
      onpolicy.save_envs(self, state)
    runio.save_checkpoint(self.workdir, {
        'state': state, 'replay': self.replay.state_dict(),
        'running_stats': self.running_stats.state_dict(),
        'rng': self.rng.bit_generator.state, 'config_hash': self.config_hash()})

  def load_checkpoint(self):
    """The workdir's checkpoint with its learner states rebuilt (None where there is none)."""
    key = jax.random.PRNGKey(0)
    structures = {'/state/rl': self.rl.init(key)}
    if self.disc:
      structures['/state/disc'] = self.disc.init(key)
    return runio.load_checkpoint(self.workdir, structures)

  def _restore(self):
    ckpt = self.load_checkpoint()
    if ckpt is None:
      return None
    if ckpt['config_hash'] != self.config_hash():
      raise config.ConfigError(f'{self.workdir} holds a checkpoint of a run with another gin '
                               'config; use a new --workdir or the original configuration.')
    self.replay.load_state_dict(ckpt['replay'])
    self.running_stats.load_state_dict(ckpt['running_stats'])
    self.rng.bit_generator.state = ckpt['rng']
    return ckpt['state']

  def run(self):
    """Trains to ``num_env_steps`` (resuming from the workdir's checkpoint) and returns scores."""
    writer = runio.MetricsWriter(self.workdir)
    state = self._restore()
    if state is None:
      state = self._fresh_state()
      writer.truncate(-1)
    else:
      writer.truncate(state['step'])
    writer.tensorboard(purge_step=state['step'] + 1)
    if self.on_policy:
      self._run_on_policy(state, writer)
    else:
      self._run_off_policy(state, writer)
    self._checkpoint(state)
    writer.close()
    return self.scores(state['evals'])

  def _run_off_policy(self, state, writer):
    last_ckpt = state['step']
    obs = self._reset(state)
    ep_return, ep_length = 0.0, 0
    last_print, t_log, steps_log = 0.0, time.time(), state['step']
    upe = updates_per_env_step(self.samples_per_insert, self.batch_size)
    while state['step'] < self.num_env_steps:
      action, state['key'] = self.agent.explore(state['rl'].policy_params, self.stats(),
                                                obs.astype(np.float32), state['key'])
      action = np.asarray(action)
      next_obs, reward, terminated, truncated, _ = self.env.step(action)
      t = absorbing.process(obs[None], action[None], next_obs[None], [terminated],
                            self.explicit_absorbing_state)
      t['reward'] = np.full(len(t['obs']), reward, np.float32)
      t['reward'][1:] = 0.0  # The absorbing->absorbing transition has no environment reward.
      t['end'] = np.zeros(len(t['obs']), np.float32)
      t['end'][-1] = float(terminated or truncated)  # Where n-step windows stop.
      self.replay.add(t)
      if self.obs_normalization == 'online':
        self.running_stats.update(next_obs[None])
      obs = next_obs
      ep_return += reward
      ep_length += 1
      state['step'] += 1
      if len(self.replay) >= self.min_replay_size:
        state['credit'] += upe
        for _ in range(update_calls_due(state, self.grad_updates_per_batch)):
          self._record_update(state, self._update(state), self.grad_updates_per_batch)
      if state['step'] in self.eval_steps:
        result = self.evaluate(state, len(state['evals']))
        state['evals'].append(result)
        writer.write('eval', result)
      if state['step'] % self.log_interval == 0:
        sps = (state['step'] - steps_log) / (time.time() - t_log)  # Over the last interval.
        t_log, steps_log = time.time(), state['step']
        last_print = self._log(state, writer, sps, last_print)
      if terminated or truncated:
        runio.end_episode(state, ep_return, ep_length)
        ep_return, ep_length = 0.0, 0
        if state['step'] - last_ckpt >= self.checkpoint_interval:
          self._checkpoint(state)
          last_ckpt = state['step']
        obs = self._reset(state)

  def _run_on_policy(self, state, writer):
    update, sample = onpolicy.make_update(self)
    if 'envs' in state:
      onpolicy.restore_envs(self, state)
    else:
      state['envs'] = onpolicy.fresh_env_state(self)
    last_ckpt = state['step']
    last_print, t_log, steps_log = 0.0, time.time(), state['step']
    while state['step'] < self.num_env_steps:
      rl_state, disc_state, info = onpolicy.iteration(self, state, update, sample)
      self._check_finite(info, state['step'])
      state['rl'], state['disc'] = rl_state, disc_state
      cfg = self.rl.config
      self._record_update(state, info, cfg.num_epochs * cfg.num_minibatches)
      while (len(state['evals']) < len(self.eval_steps)
             and state['step'] >= self.eval_steps[len(state['evals'])]):
        result = self.evaluate(state, len(state['evals']))
        state['evals'].append(result)
        writer.write('eval', result)
      sps = (state['step'] - steps_log) / (time.time() - t_log)
      t_log, steps_log = time.time(), state['step']
      last_print = self._log(state, writer, sps, last_print)
      if state['step'] - last_ckpt >= self.checkpoint_interval:
        self._checkpoint(state)
        last_ckpt = state['step']

  def _record_update(self, state, info, rl_updates):
    """Keeps the update's logged values and counts its RL and discriminator gradient steps."""
    first_update = not state['last_info']
    state['last_info'] = info
    state['rl_updates'] += rl_updates
    if self.imitation:
      state['discriminator_updates'] += rl_updates * self.discriminator_to_rl_updates_ratio
    if first_update:  # Every configurable has been called by now (the per-run record).
      runio.atomic_write(os.path.join(self.workdir, 'operative_config.gin'),
                         gin.operative_config_str())

  def _log(self, state, writer, sps, last_print):
    ended = state['episodes']  # (return, length) of the episodes ended since the last row.
    state['episodes'] = []
    row = {'step': state['step'], 'episode': state['episode'],
           'episode_return': state['last_return'],
           'mean_episode_return': float(np.mean([r for r, _ in ended])) if ended else None,
           'mean_episode_length': float(np.mean([n for _, n in ended])) if ended else None,
           'steps_per_sec': sps, 'rl_updates': state['rl_updates'],
           'discriminator_updates': state['discriminator_updates'], **state['last_info']}
    writer.write('train', row)
    if self.progress and time.time() - last_print > 5:
      self._print_progress(state, row)
      return time.time()
    return last_print

  def _update(self, state):
    state['key'], key = jax.random.split(state['key'])
    rl_state, disc_state, info = self.agent.update(
        state['rl'], state['disc'], self._sample_batches(), self.stats(),
        jax.random.split(key, self.grad_updates_per_batch))
    info = {k: float(v) for k, v in info.items()}
    self._check_finite(info, state['step'])
    state['rl'], state['disc'] = rl_state, disc_state
    return info

  def _check_finite(self, info, step):
    bad = [k for k, v in info.items() if not math.isfinite(v)]
    if bad:
      raise NonFiniteLossError(f'Non-finite {", ".join(bad)} at env step {step}; the '
                               f'last good checkpoint in {self.workdir} is kept.')

  def _reset(self, state):
    obs, _ = self.env.reset(seed=evaluation.episode_seed(self.seed, 0, state['episode']))
    if self.obs_normalization == 'online':
      self.running_stats.update(obs[None])
    return obs

  def _print_progress(self, state, row):
    """One line: progress, speed, the last evaluation, and the signs of an AIL failure (episode
    length, the absorbing self-loop's reward against the ordinary ones', the logits)."""
    last = state['evals'][-1] if state['evals'] else None
    parts = [f'[{self.task}] step {state["step"]}/{self.num_env_steps}',
             f'{row["steps_per_sec"]:.0f} steps/s']
    if last:
      norm = last['normalized_return']
      parts.append(f'last eval {last["return"]:.1f}'
                   + (f' ({norm:.2f} normalized)' if norm is not None else ''))
    else:
      parts.append('no evaluation yet')
    if row['mean_episode_length'] is not None:
      parts.append(f'episode length {row["mean_episode_length"]:.0f}')
    fmt = {'reward_ordinary': 'reward {:.2f}', 'reward_absorbing': 'absorbing {:.2f}',
           'disc_expert_logit': 'logit expert {:.2f}', 'disc_policy_logit': 'policy {:.2f}'}
    parts += [f.format(row[k]) for k, f in fmt.items() if k in row]
    print(' | '.join(parts), file=sys.stderr, flush=True)

  def scores(self, evals):
    """Area under the curve (mean of the evaluations) and final evaluation, raw and normalized."""
    raw = [e['return'] for e in evals]
    norm = [e['normalized_return'] for e in evals]
    has_norm = bool(norm) and all(v is not None for v in norm)
    return {'task': self.task, 'score_key': self.score_key, 'evals': raw,
            'normalized_evals': norm if has_norm else None,
            'avg': float(np.mean(raw)) if raw else None, 'final': raw[-1] if raw else None,
            'normalized_avg': float(np.mean(norm)) if has_norm else None,
            'normalized_final': norm[-1] if has_norm else None,
            'train_episode_lengths': [e.get('train_episode_length') for e in evals]}
