"""Building a run from its gin configuration (App. C), and running it.

``Experiment`` is the builder (as Acme's AIL builder): from the run's configuration
(ailgin.run.configs, bound by gin) one ``make_*`` each makes the demonstrations, the learners
and the agent, the replay, the normalization (C55), the batch sampler, the evaluator and the
checkpointer; it restores or starts the run state (with BC pretraining, C34), and hands the
parts, bundled in one ``Loop``, to the loop of its learner's kind: ailgin.run.offpolicy (SAC,
TD3, D4PG) or ailgin.run.onpolicy (PPO).
"""
import contextlib
import os
import sys
from typing import TYPE_CHECKING, Any, Optional, Tuple

import gymnasium as gym
import jax
import numpy as np

from ailgin import absorbing, agent as agent_lib, config, normalization, rl as rl_lib, types
from ailgin.discriminator import learner as discriminator, rewards
from ailgin.rl import networks
from ailgin.run import (checkpoints, configs, evaluation, expert_policy, metrics, offpolicy,
                        onpolicy, progress, replay as replay_lib, stopping)
from ailgin.run.state import Loop, RunState, Schedule
from ailgin.tasks import demos, envs
from ailgin.types import Stats

if TYPE_CHECKING:
  from ailgin.run import tracking


# A task's first run scores its random policy as ailgin-demos does by default.
SCORE_EPISODES, SCORE_SEED = 50, 12345


FEW_UPDATES = 100  # Fewer RL updates than this draw a warning (check_updates).


def _binds_experiment(path: str) -> bool:
  """Whether the run record ``path`` has the layout of older ailgin: settings as parameters of
  ``Experiment`` (ailgin.run.configs.MOVED)."""
  if not os.path.exists(path):
    return False
  with open(path) as f:
    return any(line.startswith('Experiment.') for line in f)


class Experiment:
  """One run: its configuration (from gin, ailgin.run.configs) and the parts built from it."""

  def __init__(self, workdir: str, seed: int, progress: bool = True,
               trust_unchecked_checkpoint: bool = False):
    self.workdir, self.seed, self.progress = workdir, seed, progress
    self.trust_unchecked_checkpoint = trust_unchecked_checkpoint
    self.config = cfg = configs.Config.from_gin()
    run, imitation = cfg.run, cfg.imitation
    envs.check_task(run.task)  # A missing one is refused by config.check_runnable before this.
    self.score_key = run.score_key or envs.env_id(run.task)
    self.schedule = Schedule.spread(run.num_env_steps, run.num_evaluations,
                                    run.checkpoint_interval, run.log_interval)
    self.env = envs.make_env(run.task, seed=seed)
    self.obs_dim, self.action_dim = envs.dims(self.env)
    self.rng = np.random.default_rng(seed)
    self.expert: Optional[types.Transition] = None
    self.demo_obs: Optional[np.ndarray] = None
    if imitation.imitation:
      self.make_demonstrations()
      self._score_if_unscored(imitation.demonstrations)
    self.rl, self.disc, self.agent = self.make_learners()
    self.on_policy = rl_lib.entry(run.direct_rl_algorithm).on_policy
    self.replay = self.make_replay()
    if not self.on_policy:
      self.check_updates()
    self.normalizer = self.make_normalizer()
    self.sampler = self.make_sampler()
    self.evaluator = self.make_evaluator()
    self.checkpoint = self.make_checkpointer()

  def make_demonstrations(self) -> None:
    """Loads and selects the demonstrations (C32 absorbing processing); sets ``expert`` (their
    transitions), ``demo_obs`` and ``demo_returns``."""
    imitation = self.config.imitation
    if imitation.demonstrations is None:
      raise ValueError('Imitation needs demonstrations: bind demonstrations to a file path.')
    trajectories, _ = demos.load(config.find_data_file(imitation.demonstrations), self.obs_dim,
                                 self.action_dim, (self.env.native_low, self.env.native_high))
    kept = demos.select(trajectories, self.rng)
    for warning in demos.selection_warnings(trajectories, kept,
                                            config.query('select.num_demonstrations'),
                                            config.query('select.subsampling')):
      print(f'ailgin: demonstrations: {warning}', file=sys.stderr)
    processed = absorbing.process(kept['obs'], kept['action'], kept['next_obs'],
                                  kept['terminal'], imitation.explicit_absorbing_state)
    n = len(processed['obs'])
    # Subsampled transitions are not sequences: each ends its own n-step window.
    self.expert = types.transitions(**processed, reward=np.zeros(n, np.float32),
                                    end=np.ones(n, np.float32))
    self.demo_obs = kept['obs']
    # Returns of every trajectory of the file (None where it has no rewards: all are 0).
    has_rewards = any(np.any(t['rewards'] != 0) for t in trajectories)
    self.demo_returns = ([float(t['rewards'].sum()) for t in trajectories] if has_rewards
                         else None)

  def make_learners(self) -> Tuple[Any, Optional[discriminator.DiscriminatorLearner],
                                   agent_lib.Agent]:
    """The RL learner (C8), the discriminator (None without imitation) and the agent."""
    flag_dim = self.obs_dim + 1
    config_cls, learner_cls = rl_lib.get(self.config.run.direct_rl_algorithm)
    rl = learner_cls(config_cls(), networks.NetworkSpec(),  # type: ignore[call-arg]
                     flag_dim, self.action_dim,
                     self.config.run.discount)
    disc = reward_fn = None
    if self.config.imitation.imitation:
      disc = discriminator.DiscriminatorLearner(
          discriminator.Discriminator(), flag_dim,  # type: ignore[call-arg]
                                                self.action_dim, self.config.run.discount)
      reward_fn = rewards.make_reward_fn()
    return rl, disc, agent_lib.Agent(rl, disc, reward_fn)

  def make_replay(self) -> replay_lib.FifoReplay:
    """The FIFO replay of RL transitions (C28) and the discriminator's (C43), one buffer."""
    replay, imitation = self.config.replay, self.config.imitation
    capacity = min(max(replay.max_replay_size,
                       imitation.gail_max_replay_size if imitation.imitation else 0),
                   2 * self.schedule.num_env_steps)
    return replay_lib.FifoReplay(capacity, self.obs_dim + 1, self.action_dim)

  def check_updates(self) -> None:
    """ConfigError where an off-policy run could not learn: a minibatch larger than its replay
    can hold, or a schedule of no RL update; a warning line where it makes fewer than
    FEW_UPDATES."""
    replay, run = self.config.replay, self.config.run
    if replay.batch_size > self.replay.capacity:
      raise config.ConfigError(
          f'C7 batch_size {replay.batch_size} is larger than the replay can ever hold '
          f'({self.replay.capacity} transitions: max_replay_size, gail_max_replay_size and twice '
          'num_env_steps bound it).')
    updates = offpolicy.planned_updates(run.num_env_steps, replay.min_replay_size,
                                        replay.samples_per_insert, replay.batch_size,
                                        replay.grad_updates_per_batch)
    schedule = (f'{run.num_env_steps} env steps, updates from the {replay.min_replay_size}th on '
                f'(min_replay_size), C27 samples_per_insert / C7 batch_size = '
                f'{replay.samples_per_insert} / {replay.batch_size} per step, in groups of C56 '
                f'grad_updates_per_batch = {replay.grad_updates_per_batch}')
    if updates == 0:
      raise config.ConfigError(f'The run would make no RL update: {schedule}.')
    if updates < FEW_UPDATES:
      print(f'ailgin: warning: the run makes only {updates} RL updates ({schedule}); it is '
            'unlikely to learn anything.', file=sys.stderr)

  def make_normalizer(self) -> normalization.Normalizer:
    """C55's normalizer; fixed statistics come from the demonstrations."""
    mode, imitation = self.config.run.obs_normalization, self.config.imitation
    normalizer = normalization.Normalizer(mode, self.obs_dim, self.demo_obs)
    if mode == 'fixed' and self.demo_obs is not None:
      warning = normalization.constant_coordinates_warning(normalizer.stats())
      if warning:
        print(f'ailgin: {warning}', file=sys.stderr)
    if imitation.imitation and imitation.pretrain_with_bc and mode == 'online':
      # BC trains the policy on the demonstrations' observations: they are the first the policy
      # meets, so online statistics start from them, and BC and the first acting steps see the
      # same normalization (not BC on raw inputs, then acting on normalized ones).
      normalizer.running.update(self.demo_obs)
    return normalizer

  def make_sampler(self) -> offpolicy.BatchSampler:
    """The minibatches of the updates (C7, C28, C33 for the off-policy learners, C43)."""
    replay, imitation = self.config.replay, self.config.imitation
    expert_rl = (offpolicy.expert_batch_size(replay.batch_size, imitation.expert_replay)
                 if imitation.imitation and not self.on_policy else 0)
    return offpolicy.BatchSampler(self.replay, self.expert, self.rng, replay.batch_size,
                                  replay.max_replay_size, imitation.gail_max_replay_size,
                                  expert_rl, self.rl.window)

  def make_evaluator(self) -> evaluation.Evaluator:
    """C29's evaluation; expert runs (policy_snapshots) keep the policy of every evaluation."""
    run = self.config.run
    snapshots = (expert_policy.snapshot_writer(self.workdir, run.eval_episodes)
                 if run.policy_snapshots else None)
    return evaluation.Evaluator([envs.make_env(run.task) for _ in range(run.eval_episodes)],
                                self.seed, run.eval_behavior_policy_type, self.score_key,
                                self.agent.act, snapshots)

  def make_checkpointer(self) -> checkpoints.Checkpointer:
    return checkpoints.Checkpointer(self.workdir, self.replay, self.normalizer.running,
                                    self.rng, configs.config_hash(), self.seed)

  def make_train_envs(self) -> Tuple[gym.Env, ...]:
    """The training environments: the run's one, or PPO's C7 parallel ones."""
    if not self.on_policy:
      return (self.env,)
    return tuple(envs.make_env(self.config.run.task, seed=self.seed + 1 + i)
                 for i in range(self.config.replay.batch_size))

  def make_loop(self, recorder: metrics.Recorder) -> Loop:
    """The bundle the loop of this run's learner works with."""
    return Loop(config=self.config, seed=self.seed, envs=self.make_train_envs(), agent=self.agent,
                replay=self.replay, sampler=self.sampler, normalizer=self.normalizer,
                evaluator=self.evaluator, recorder=recorder, checkpoint=self.checkpoint,
                schedule=self.schedule)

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
      rand = evaluation.random_returns(self.config.run.task, SCORE_EPISODES, SCORE_SEED)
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

  def stats(self) -> Stats:
    """The normalization statistics of the raw observations now (C55)."""
    return self.normalizer.stats()

  def fresh_state(self, display: Optional[progress.Progress] = None) -> RunState:
    """The state of a new run: fresh learners, the policy pretrained by BC where C34 says so
    (shown on ``display``)."""
    key = jax.random.PRNGKey(self.seed)
    key, k_rl, k_disc = jax.random.split(key, 3)
    rl_state = self.rl.init(k_rl)
    disc_state = self.disc.init(k_disc) if self.disc else None
    bc_loss = None
    imitation = self.config.imitation
    if imitation.imitation and imitation.pretrain_with_bc:
      assert self.expert is not None  # Imitation loads demonstrations.
      real = self.expert.obs[:, -1] == 0  # Absorbing transitions are not demonstrated.
      expert = types.index(self.expert, real)
      if display is not None:
        display.start('BC pretraining', imitation.bc_steps, unit='steps')
      params, bc_loss = agent_lib.pretrain_bc(
          self.rl, rl_state.policy_params, expert, self.stats(), self.rng, imitation.bc_steps,
          on_chunk=display.advance if display is not None else None)
      rl_state = agent_lib.with_policy(rl_state, params)
    return RunState(rl=rl_state, disc=disc_state, key=key, bc_loss=bc_loss)

  def load_checkpoint(self) -> Optional[dict]:
    """The workdir's checkpoint with its learner states rebuilt (None where there is none)."""
    key = jax.random.PRNGKey(0)
    structures = {'/state/rl': self.rl.init(key)}
    if self.disc:
      structures['/state/disc'] = self.disc.init(key)
    return checkpoints.load_checkpoint(self.workdir, structures, self.trust_unchecked_checkpoint)

  def check_checkpoint(self) -> None:
    """Raises ConfigError where the workdir holds the checkpoint of another run: one of another
    gin config, or of another seed (a checkpoint written before checkpoints kept their seed is
    taken to be this seed's)."""
    fields = checkpoints.checkpoint_fields(self.workdir, ('config_hash', 'seed'),
                                           self.trust_unchecked_checkpoint)
    if fields is None:
      return
    config_hash, seed = fields
    if config_hash != configs.config_hash():
      if _binds_experiment(os.path.join(self.workdir, 'config.gin')):
        raise config.ConfigError(
            f'{self.workdir} holds a checkpoint of an older ailgin, whose config.gin binds '
            'Experiment.<setting>; this version does not resume it: train again in a new '
            '--workdir.')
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
    except (ValueError, TypeError, KeyError, AttributeError) as e:
      path = os.path.join(self.workdir, checkpoints.CHECKPOINT)
      raise checkpoints.CheckpointError(f'{path} does not fit this run: '
                                        f'{type(e).__name__}: {e}') from e
    return state

  def _check_counters(self, state):
    """ValueError where a restored state's key or counters are not those of a run of this
    schedule."""
    want = jax.random.PRNGKey(0)
    if np.shape(state.key) != want.shape or np.asarray(state.key).dtype != want.dtype:
      raise ValueError(f'state/key is {np.asarray(state.key).dtype} of shape '
                       f'{np.shape(state.key)}, not a PRNG key ({want.dtype} of shape '
                       f'{want.shape})')
    num = self.schedule.num_env_steps
    ints = {'step': state.step, 'episode': state.episode, 'rl_updates': state.rl_updates,
            'discriminator_updates': state.discriminator_updates}
    for name, value in ints.items():
      if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f'{name} {value!r} is not a count')
    # PPO steps C7 x C9 env steps at a time, so its last step is the first multiple past num.
    chunk = (self.config.replay.batch_size * self.rl.config.unroll_length if self.on_policy
             else 1)
    last = -(-num // chunk) * chunk
    if state.step > last:
      raise ValueError(f'step {state.step} is past this run\'s last step {last} '
                       f'(num_env_steps {num})')
    due = sum(1 for s in self.schedule.eval_steps if s <= state.step)
    if len(state.evals) != due:
      raise ValueError(f'{len(state.evals)} evaluations at step {state.step}, where this '
                       f'schedule has {due}')

  def refill(self, state: RunState, steps_per_snapshot: int) -> None:
    """Refills the empty replay of a resumed run from its policy snapshots up to its step, then
    checkpoints (a run killed later resumes with this replay)."""
    prefixes = [p for p in expert_policy.snapshots(self.workdir)
                if expert_policy.snapshot_step(p) <= state.step]
    if not prefixes:
      raise checkpoints.CheckpointError(
          f'{self.workdir} has no policy snapshot up to env step {state.step} to refill its '
          f'replay from ({expert_policy.SNAPSHOT_DIR}/, written at the evaluations of a run with '
          'RunConfig.policy_snapshots = True, as ailgin-expert binds it).')
    if self.progress:
      print(f'refilling the replay: {steps_per_snapshot} env steps of each of {len(prefixes)} '
            'policy snapshots', file=sys.stderr)
    offpolicy.refill(self.replay, self.env, self.agent,
                     [expert_policy.read_arrays(p) for p in prefixes], steps_per_snapshot,
                     self.seed, self.config.imitation.explicit_absorbing_state)
    self.checkpoint(state)

  def make_recorder(self, writer: metrics.MetricsWriter,
                    display: Optional[progress.Progress] = None) -> metrics.Recorder:
    imitation = self.config.imitation
    ratio = imitation.discriminator_to_rl_updates_ratio if imitation.imitation else 0
    display = display or progress.Progress(self.progress, self.config.run.task)
    return metrics.Recorder(writer, self.config.run.task, self.schedule.num_env_steps, ratio,
                            display)

  def run(self, refill_per_snapshot: int = 0,
          tracker: Optional['tracking.WandbTracker'] = None) -> dict:
    """Trains to ``num_env_steps`` (resuming from the workdir's checkpoint) and returns scores;
    every logged row also goes to ``tracker`` (run.tracking) where given.

    ``refill_per_snapshot``: where the checkpoint has no replay (a portable copy), first add
    this many env steps of each policy snapshot's exploration policy to it (``refill``).
    """
    if refill_per_snapshot and self.on_policy:
      raise config.ConfigError(
          'refill_per_snapshot applies to the off-policy learners (SAC, TD3, D4PG), which keep a '
          f'replay; {self.config.run.direct_rl_algorithm} has none.')
    writer = metrics.MetricsWriter(self.workdir, tracker=tracker)
    display = progress.Progress(self.progress, self.config.run.task)
    state = self._restore()
    if state is None:
      state = self.fresh_state(display)
      writer.truncate(-1)
    else:
      writer.truncate(state.step)
      if refill_per_snapshot and not len(self.replay):
        self.refill(state, refill_per_snapshot)
    writer.tensorboard(purge_step=state.step + 1)
    loop = onpolicy.train if self.on_policy else offpolicy.train
    try:
      stopping.waiting(True)
      filling = not self.on_policy and len(self.replay) < self.config.replay.min_replay_size
      display.start('filling the replay' if filling else 'training', self.schedule.num_env_steps,
                    state.step)
      loop(state, self.make_loop(self.make_recorder(writer, display)))
    except BaseException:
      display.close()
      with contextlib.suppress(Exception):  # Its own error (a full disk) must not hide the run's.
        writer.close()
      raise
    finally:
      stopping.waiting(False)
    display.close()
    writer.close()
    return evaluation.run_scores(self.config.run.task, self.score_key, state.evals)
