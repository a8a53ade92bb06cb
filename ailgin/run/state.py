"""What a run carries from one step to the next (``RunState``), when it does what
(``Schedule``) and what its loop works with (``Loop``). The loops (ailgin.run.offpolicy,
ailgin.run.onpolicy) read and advance a ``RunState``; checkpoints hold it as the dict of
``to_dict`` (ailgin.run.checkpoints)."""
import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Dict, List, Optional, Tuple, TypedDict

import numpy as np

if TYPE_CHECKING:  # The parts a Loop bundles; they import this module.
  import gymnasium as gym
  import jax
  from ailgin import agent, normalization
  from ailgin.run import configs, evaluation, metrics, offpolicy, replay


class ParallelEnvs(TypedDict):
  """PPO's C7 training environments between iterations, as checkpoints hold them."""
  obs: np.ndarray  # [C7, obs_dim]: each env's current observation.
  next_episode: int  # The index of the next training episode to start (its reset seed).
  returns: np.ndarray  # [C7]: each env's running episode return.
  lengths: np.ndarray  # [C7]: each env's running episode length.
  sims: Optional[List[Any]]  # Each env's simulator state (ailgin.tasks.envs.get_state) at a save.


@dataclasses.dataclass
class RunState:
  """The learner states and the run's counters and records; everything a resume needs besides
  the replay, the normalization statistics and the numpy generator."""
  rl: Any  # The RL learner's state: its own pytree (SACState, ...; the learner's init).
  disc: Any  # The discriminator's DiscriminatorState (None without imitation).
  key: 'jax.Array'  # The JAX PRNG key of acting and updating.
  bc_loss: Optional[float] = None  # Final BC loss (C34), None without BC.
  step: int = 0  # Env steps so far.
  episode: int = 0  # Training episodes ended so far.
  credit: float = 0.0  # Minibatches owed by the replay ratio (ailgin.run.offpolicy).
  evals: List[dict] = dataclasses.field(default_factory=list)  # One result per evaluation.
  last_return: Optional[float] = None  # Return of the last ended training episode.
  # (return, length) of the episodes ended since the last train row.
  episodes: List[Tuple[float, int]] = dataclasses.field(default_factory=list)
  since_eval: List[int] = dataclasses.field(default_factory=list)  # Lengths since the last eval.
  rl_updates: int = 0  # RL gradient steps so far.
  discriminator_updates: int = 0  # Discriminator gradient steps so far.
  last_info: Dict[str, float] = dataclasses.field(default_factory=dict)  # The last update's.
  envs: Optional[ParallelEnvs] = None  # PPO's parallel environments (ailgin.run.onpolicy).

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
  config: 'configs.Config'  # The run's configuration.
  seed: int  # Training episode i resets with a seed of (seed, TRAIN_STREAM, i).
  envs: Tuple['gym.Env', ...]  # The training environments: one off-policy, C7 for PPO.
  agent: 'agent.Agent'
  replay: 'replay.FifoReplay'  # PPO: the discriminator's replay of policy transitions (C43).
  sampler: 'offpolicy.BatchSampler'  # The updates' minibatches.
  normalizer: 'normalization.Normalizer'  # C55.
  evaluator: 'evaluation.Evaluator'
  recorder: 'metrics.Recorder'
  checkpoint: Callable[[RunState], None]  # Saves the run.
  schedule: Schedule
