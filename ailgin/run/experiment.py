"""Building a run from its gin configuration (App. C), and running it.

``Experiment`` is the gin-configurable builder: from the choices it makes the environments,
the demonstrations, the learners and the agent, the replay, the normalization (C55), the
evaluator, the recorder and the checkpointer, restores or starts the run state (with BC
pretraining, C34), and hands them to the loop of its learner's kind: ailgin.run.offpolicy
(SAC, TD3, D4PG) or ailgin.run.onpolicy (PPO). The loops take what they use as arguments.
"""
import contextlib
import hashlib
import sys

import gin
import jax
import numpy as np

from ailgin import absorbing, agent as agent_lib, config, normalization, rl as rl_lib
from ailgin.discriminator import learner as discriminator, rewards
from ailgin.rl import networks
from ailgin.run import (checkpoints, evaluation, expert_policy, metrics, offpolicy, onpolicy,
                        replay as replay_lib)
from ailgin.run.state import RunState, Schedule
from ailgin.tasks import demos, envs


# A task's first run scores its random policy as ailgin-demos does by default.
SCORE_EPISODES, SCORE_SEED = 50, 12345


def scores(task, score_key, evals):
  """Area under the curve (mean of the evaluations) and final evaluation, raw and normalized."""
  raw = [e['return'] for e in evals]
  norm = [e['normalized_return'] for e in evals]
  has_norm = bool(norm) and all(v is not None for v in norm)
  return {'task': task, 'score_key': score_key, 'evals': raw,
          'eval_steps': [e['step'] for e in evals],
          'normalized_evals': norm if has_norm else None,
          'avg': float(np.mean(raw)) if raw else None, 'final': raw[-1] if raw else None,
          'normalized_avg': float(np.mean(norm)) if has_norm else None,
          'normalized_final': norm[-1] if has_norm else None,
          'train_episode_lengths': [e.get('train_episode_length') for e in evals]}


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
    self.workdir, self.seed, self.task = workdir, seed, task
    self.score_key = score_key or envs.env_id(task)
    # The choices as passed (the parts built below hold them too).
    self.imitation, self.progress = imitation, progress
    self.direct_rl_algorithm, self.obs_normalization = direct_rl_algorithm, obs_normalization
    self.samples_per_insert, self.expert_replay = samples_per_insert, expert_replay
    self.max_replay_size, self.gail_max_replay_size = max_replay_size, gail_max_replay_size
    self.eval_behavior_policy_type = eval_behavior_policy_type
    self.pretrain_with_bc, self.bc_steps = pretrain_with_bc, bc_steps
    self.explicit_absorbing_state = explicit_absorbing_state
    self.discount, self.batch_size = discount, batch_size
    self.discriminator_to_rl_updates_ratio = discriminator_to_rl_updates_ratio
    self.grad_updates_per_batch, self.min_replay_size = grad_updates_per_batch, min_replay_size
    self.updates_per_step = offpolicy.updates_per_env_step(samples_per_insert, batch_size)
    self.schedule = Schedule.spread(num_env_steps, num_evaluations, checkpoint_interval,
                                    log_interval)

    self.env = envs.make_env(task, seed=seed)
    self.obs_dim = self.env.observation_space.shape[0]
    self.action_dim = self.env.action_space.shape[0]
    self.rng = np.random.default_rng(seed)
    self.expert = self.demo_obs = None
    if imitation:
      self._load_demonstrations(demonstrations)
      self._score_if_unscored(demonstrations)
    flag_dim = self.obs_dim + 1
    config_cls, self.learner_cls = rl_lib.get(direct_rl_algorithm)
    self.rl = self.learner_cls(config_cls(), networks.NetworkSpec(), flag_dim, self.action_dim,
                               discount)
    self.disc = reward_fn = None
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
    self.normalizer = normalization.Normalizer(obs_normalization, self.obs_dim, self.demo_obs)
    if obs_normalization == 'fixed' and self.demo_obs is not None:
      warning = normalization.constant_coordinates_warning(self.normalizer.stats())
      if warning:
        print(f'ailgin-train: {warning}', file=sys.stderr)
    if imitation and pretrain_with_bc and obs_normalization == 'online':
      # BC trains the policy on the demonstrations' observations: they are the first the policy
      # meets, so online statistics start from them, and BC and the first acting steps see the
      # same normalization (not BC on raw inputs, then acting on normalized ones).
      self.normalizer.running.update(self.demo_obs)
    self.on_policy = self.learner_cls.on_policy
    # C33 applies to the off-policy algorithms only.
    expert_rl = (offpolicy.expert_batch_size(batch_size, expert_replay)
                 if imitation and not self.on_policy else 0)
    self.sampler = offpolicy.BatchSampler(self.replay, self.expert, self.rng, batch_size,
                                          max_replay_size, gail_max_replay_size, expert_rl,
                                          self.rl.window)
    # Expert runs (policy_snapshots) keep the policy of every evaluation to pick from.
    self.evaluator = evaluation.Evaluator(
        [envs.make_env(task) for _ in range(eval_episodes)], seed, eval_behavior_policy_type,
        self.score_key, self.agent.act,
        expert_policy.snapshot_writer(workdir, eval_episodes) if policy_snapshots else None)
    self.checkpoint = checkpoints.Checkpointer(workdir, self.replay, self.normalizer.running,
                                               self.rng, self.config_hash(), seed)

  def _load_demonstrations(self, demonstrations):
    if demonstrations is None:
      raise ValueError('Imitation needs demonstrations: bind demonstrations to a file path.')
    trajectories, _ = demos.load(config.find_data_file(demonstrations), self.obs_dim,
                                 self.action_dim, (self.env.native_low, self.env.native_high))
    kept = demos.select(trajectories, self.rng)
    for warning in demos.selection_warnings(trajectories, kept,
                                            config.query('select.num_demonstrations'),
                                            config.query('select.subsampling')):
      print(f'ailgin: demonstrations: {warning}', file=sys.stderr)
    self.expert = absorbing.process(kept['obs'], kept['action'], kept['next_obs'],
                                    kept['terminal'], self.explicit_absorbing_state)
    self.expert['reward'] = np.zeros(len(self.expert['obs']), np.float32)
    self.expert['end'] = np.ones(len(self.expert['obs']), np.float32)  # Subsampled: no windows.
    self.demo_obs = kept['obs']
    # Returns of every trajectory of the file (None where it has no rewards: all are 0).
    has_rewards = any(np.any(t['rewards'] != 0) for t in trajectories)
    self.demo_returns = ([float(t['rewards'].sum()) for t in trajectories] if has_rewards
                         else None)

  def _score_if_unscored(self, demonstrations):
    """Scores a task the score tables have no row for (a user's) on its first run, into the
    user's table (evaluation.user_scores_path): the random score over SCORE_EPISODES episodes of
    a uniform random policy, as ailgin-demos measures it, and the expert score as the mean
    return of the demonstration file's trajectories, where they have rewards (how App. E scores
    the Adroit datasets). Without an expert score, returns are not normalized: analyse the
    runs with ailgin-analyze --score=raw_avg."""
    row = evaluation.load_scores().get(self.score_key) or {}
    entry, how = {}, []
    if row.get('random') is None:
      rand = evaluation.random_returns(self.task, SCORE_EPISODES, SCORE_SEED)
      entry.update(random=float(rand.mean()), random_std=float(rand.std()),
                   episodes=SCORE_EPISODES)
      how.append(f'random: uniform actions in [-1, 1] over {SCORE_EPISODES} episodes (reset seeds '
                 f'of {SCORE_SEED}, as ailgin-demos)')
    if row.get('expert') is None and self.demo_returns is not None:
      entry.update(expert=float(np.mean(self.demo_returns)),
                   expert_std=float(np.std(self.demo_returns)),
                   expert_trajectories=len(self.demo_returns))
      how.append(f'expert: mean return of the {len(self.demo_returns)} trajectories of '
                 f'{demonstrations}')
    if not entry:
      return
    entry['how'] = 'measured by the first run of the task; ' + '; '.join(how)
    path = evaluation.update_scores(self.score_key, entry)
    print(f'ailgin: scored {self.score_key!r} (no row in the score tables yet): '
          + ', '.join(f'{k} {entry[k]:.6g}' for k in ('random', 'expert') if k in entry)
          + f' -> {path}', file=sys.stderr)
    if evaluation.expert_score(self.score_key) is None:
      print(f'ailgin: {self.score_key!r} has no expert score (its demonstrations have no '
            'rewards): returns are not normalized; ailgin-analyze --score=raw_avg reads them.',
            file=sys.stderr)

  def stats(self):
    """The normalization statistics of the raw observations now (C55)."""
    return self.normalizer.stats()

  def config_hash(self):
    return hashlib.sha256(gin.config_str().encode()).hexdigest()

  def fresh_state(self):
    """The state of a new run: fresh learners, the policy pretrained by BC where C34 says so."""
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
    return RunState(rl=rl_state, disc=disc_state, key=key, bc_loss=bc_loss)

  def load_checkpoint(self):
    """The workdir's checkpoint with its learner states rebuilt (None where there is none)."""
    key = jax.random.PRNGKey(0)
    structures = {'/state/rl': self.rl.init(key)}
    if self.disc:
      structures['/state/disc'] = self.disc.init(key)
    return checkpoints.load_checkpoint(self.workdir, structures)

  def check_checkpoint(self):
    """Raises ConfigError where the workdir holds the checkpoint of another run: one of another
    gin config, or of another seed (a checkpoint written before checkpoints kept their seed is
    taken to be this seed's)."""
    fields = checkpoints.checkpoint_fields(self.workdir, ('config_hash', 'seed'))
    if fields is None:
      return
    config_hash, seed = fields
    if config_hash != self.config_hash():
      raise config.ConfigError(f'{self.workdir} holds a checkpoint of a run with another gin '
                               'config; use a new --workdir or the original configuration.')
    if seed is not None and seed != self.seed:
      raise config.ConfigError(f'{self.workdir} holds a checkpoint of seed {seed}, not of seed '
                               f'{self.seed}; use a new --workdir or --seed={seed}.')

  def _restore(self):
    self.check_checkpoint()
    ckpt = self.load_checkpoint()
    if ckpt is None:
      return None
    try:
      self.replay.load_state_dict(ckpt['replay'])
      self.normalizer.running.load_state_dict(ckpt['running_stats'])
      self.rng.bit_generator.state = ckpt['rng']
      state = RunState.from_dict(ckpt['state'])
      self._check_counters(state)
    except (ValueError, TypeError, KeyError) as e:
      raise checkpoints.CheckpointError(f'{self.workdir}: the checkpoint does not fit this run: '
                                  f'{type(e).__name__}: {e}') from e
    return state

  def _check_counters(self, state):
    """ValueError where a restored state's counters are not those of a run of this schedule."""
    num = self.schedule.num_env_steps
    ints = {'step': state.step, 'episode': state.episode, 'rl_updates': state.rl_updates,
            'discriminator_updates': state.discriminator_updates}
    for name, value in ints.items():
      if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f'{name} {value!r} is not a count')
    if state.step > num:
      raise ValueError(f'step {state.step} is past this run\'s num_env_steps {num}')
    due = sum(1 for s in self.schedule.eval_steps if s <= state.step)
    if len(state.evals) != due:
      raise ValueError(f'{len(state.evals)} evaluations at step {state.step}, where this '
                       f'schedule has {due}')

  def refill(self, state, steps_per_snapshot):
    """Refills the empty replay of a resumed run from its policy snapshots up to its step, then
    checkpoints (a run killed later resumes with this replay)."""
    prefixes = [p for p in expert_policy.snapshots(self.workdir)
                if expert_policy.snapshot_step(p) <= state.step]
    if not prefixes:
      raise checkpoints.CheckpointError(
          f'{self.workdir} has no policy snapshot up to env step {state.step} to refill its '
          f'replay from ({expert_policy.SNAPSHOT_DIR}/, written at the evaluations of a run with '
          'Experiment.policy_snapshots = True, as ailgin-expert binds it).')
    if self.progress:
      print(f'refilling the replay: {steps_per_snapshot} env steps of each of {len(prefixes)} '
            'policy snapshots', file=sys.stderr)
    offpolicy.refill(self.replay, self.env, self.agent,
                     [expert_policy.read_arrays(p) for p in prefixes], steps_per_snapshot,
                     self.seed, self.explicit_absorbing_state)
    self.checkpoint(state)

  def loop_arguments(self, recorder):
    """The keyword arguments of the loop of this run's learner (offpolicy / onpolicy.train)."""
    common = dict(seed=self.seed, agent=self.agent, replay=self.replay, sampler=self.sampler,
                  normalizer=self.normalizer, evaluator=self.evaluator, recorder=recorder,
                  checkpoint=self.checkpoint, schedule=self.schedule,
                  explicit_absorbing_state=self.explicit_absorbing_state,
                  discriminator_steps=self.discriminator_to_rl_updates_ratio)
    if self.on_policy:
      return dict(common, envs=[envs.make_env(self.task, seed=self.seed + 1 + i)
                                for i in range(self.batch_size)], discount=self.discount)
    return dict(common, env=self.env, min_replay_size=self.min_replay_size,
                updates_per_step=self.updates_per_step,
                grad_updates_per_batch=self.grad_updates_per_batch)

  def recorder(self, writer):
    ratio = self.discriminator_to_rl_updates_ratio if self.imitation else 0
    return metrics.Recorder(writer, self.task, self.schedule.num_env_steps, ratio, self.progress)

  def run(self, refill_per_snapshot=0):
    """Trains to ``num_env_steps`` (resuming from the workdir's checkpoint) and returns scores.

    ``refill_per_snapshot``: where the checkpoint has no replay (a portable copy), first add
    this many env steps of each policy snapshot's exploration policy to it (``refill``).
    """
    if refill_per_snapshot and self.on_policy:
      raise config.ConfigError('refill_per_snapshot applies to the off-policy learners (SAC, TD3, '
                               f'D4PG), which keep a replay; {self.direct_rl_algorithm} has none.')
    writer = metrics.MetricsWriter(self.workdir)
    state = self._restore()
    if state is None:
      state = self.fresh_state()
      writer.truncate(-1)
    else:
      writer.truncate(state.step)
      if refill_per_snapshot and not len(self.replay):
        self.refill(state, refill_per_snapshot)
    writer.tensorboard(purge_step=state.step + 1)
    loop = onpolicy.train if self.on_policy else offpolicy.train
    try:
      loop(state, **self.loop_arguments(self.recorder(writer)))
    except BaseException:
      with contextlib.suppress(Exception):  # Its own error (a full disk) must not hide the run's.
        writer.close()
      raise
    writer.close()
    return scores(self.task, self.score_key, state.evals)
