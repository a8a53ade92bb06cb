"""What a run carries from one step to the next (``RunState``), when it does what
(``Schedule``) and what its loop works with (``Loop``). The loops (ailgin.run.offpolicy,
ailgin.run.onpolicy) read and advance a ``RunState``; checkpoints hold it as the dict of
``to_dict`` (ailgin.run.checkpoints)."""
import dataclasses
from typing import Any, Optional


@dataclasses.dataclass
class RunState:
  """The learner states and the run's counters and records; everything a resume needs besides
  the replay, the normalization statistics and the numpy generator."""
  rl: Any  # The RL learner's state.
  disc: Any  # The discriminator's state (None without imitation).
  key: Any  # The JAX PRNG key of acting and updating.
  bc_loss: Optional[float] = None  # Final BC loss (C34), None without BC.
  step: int = 0  # Env steps so far.
  episode: int = 0  # Training episodes ended so far.
  credit: float = 0.0  # Minibatches owed by the replay ratio (ailgin.run.offpolicy).
  evals: list = dataclasses.field(default_factory=list)  # One result per evaluation.
  last_return: Optional[float] = None  # Return of the last ended training episode.
  episodes: list = dataclasses.field(default_factory=list)  # (return, length) since the last log.
  since_eval: list = dataclasses.field(default_factory=list)  # Lengths since the last evaluation.
  rl_updates: int = 0  # RL gradient steps so far.
  discriminator_updates: int = 0  # Discriminator gradient steps so far.
  last_info: dict = dataclasses.field(default_factory=dict)  # The last update's logged values.
  envs: Any = None  # PPO's parallel environments, a dict (ailgin.run.onpolicy).

  def end_episode(self, episode_return: float, length: int) -> None:
    """Records an ended training episode (logged with the next train row)."""
    self.last_return = float(episode_return)
    self.episodes.append((float(episode_return), int(length)))
    self.since_eval.append(int(length))
    self.episode += 1

  def to_dict(self) -> dict:
    """The checkpoint form: a dict of the fields (``envs`` only where there are some)."""
    out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
    if out['envs'] is None:
      del out['envs']
    return out

  @classmethod
  def from_dict(cls, data: dict) -> 'RunState':
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
      raise ValueError(f'Checkpoint state has fields this version does not know: {sorted(unknown)}')
    return cls(**data)


@dataclasses.dataclass(frozen=True)
class Schedule:
  """When a run evaluates, logs and checkpoints, and when it stops."""
  num_env_steps: int
  eval_steps: tuple  # Env steps after which an evaluation runs.
  checkpoint_interval: int
  log_interval: int  # Env steps between train rows (off-policy; on-policy logs every iteration).

  @classmethod
  def spread(cls, num_env_steps: int, num_evaluations: int, checkpoint_interval: int,
             log_interval: int) -> 'Schedule':
    """``num_evaluations`` evaluations evenly spread over the run, the last at its end."""
    steps = tuple(int(round(k * num_env_steps / num_evaluations))
                  for k in range(1, num_evaluations + 1))
    return cls(num_env_steps, steps, checkpoint_interval, log_interval)


@dataclasses.dataclass(frozen=True)
class Loop:
  """The parts a training loop works with, built by ailgin.run.experiment.Experiment."""
  config: Any  # The run's ailgin.run.configs.Config.
  seed: int  # Training episode i resets with a seed of (seed, TRAIN_STREAM, i).
  envs: tuple  # The training environments: one off-policy, C7 for PPO.
  agent: Any  # The ailgin.agent.Agent.
  replay: Any  # Its FifoReplay (PPO: the discriminator's replay of policy transitions, C43).
  sampler: Any  # The ailgin.run.offpolicy.BatchSampler of the updates' minibatches.
  normalizer: Any  # C55's ailgin.normalization.Normalizer.
  evaluator: Any  # The ailgin.run.evaluation.Evaluator.
  recorder: Any  # The ailgin.run.metrics.Recorder.
  checkpoint: Any  # checkpoint(state) saves the run.
  schedule: Schedule
