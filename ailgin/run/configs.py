"""A run's configuration: three frozen, gin-configurable dataclasses (as Acme's AIL config).

``RunConfig`` holds what the run is (task, length, evaluations, RL algorithm, discount,
evaluation policy, observation normalization), ``ReplayConfig`` how it fills and samples its
replay and how often it updates, ``ImitationConfig`` what the imitation adds (demonstrations,
absorbing state, expert replay, BC pretraining, the discriminator's replay and update ratio).
The wiring of ailgin.config binds every field to its choice or run-setting macro, so a run binds
``discount = 0.99`` or ``RunConfig.discount = 0.99``.

A binding of such a field as a parameter of ``Experiment`` (``Experiment.discount``, the layout
of older run folders) is refused with its name here (``MOVED``); a run folder of that layout does
not resume (ailgin.run.experiment names it).
"""
import dataclasses
import hashlib
from typing import Optional

import gin


@gin.configurable
@dataclasses.dataclass(frozen=True)
class RunConfig:
  """What the run is: its task and schedule, and the choices not about replay or imitation."""
  task: str
  num_env_steps: int
  num_evaluations: int
  eval_episodes: int
  direct_rl_algorithm: str  # C8.
  discount: float  # C6.
  eval_behavior_policy_type: str  # C29.
  obs_normalization: str  # C55.
  score_key: Optional[str] = None  # Row of the score tables; the env id by default.
  policy_snapshots: bool = False  # Keep the policy of every evaluation (experts).
  checkpoint_interval: int = 25000  # Env steps between checkpoints (at episode ends).
  log_interval: int = 1000  # Env steps between train rows (off-policy).


@gin.configurable
@dataclasses.dataclass(frozen=True)
class ReplayConfig:
  """How the replay fills and is sampled, and how many updates an env step pays for."""
  batch_size: int  # C7 (PPO: the number of parallel environments).
  samples_per_insert: int  # C27.
  max_replay_size: int  # C28.
  min_replay_size: int  # Transitions before the first update.
  grad_updates_per_batch: int  # C56.


@gin.configurable
@dataclasses.dataclass(frozen=True)
class ImitationConfig:
  """What imitation adds; ``imitation = False`` trains on the env reward (experts)."""
  imitation: bool
  demonstrations: Optional[str]
  explicit_absorbing_state: bool  # C32.
  expert_replay: float  # C33.
  pretrain_with_bc: bool  # C34.
  bc_steps: int
  gail_max_replay_size: int  # C43.
  discriminator_to_rl_updates_ratio: int  # C44.


@dataclasses.dataclass(frozen=True)
class Config:
  run: RunConfig
  replay: ReplayConfig
  imitation: ImitationConfig

  @classmethod
  def from_gin(cls) -> 'Config':
    """The configuration gin binds now (ailgin.config.parse first)."""
    return cls(RunConfig(), ReplayConfig(), ImitationConfig())  # type: ignore[call-arg]


CLASSES = (RunConfig, ReplayConfig, ImitationConfig)

# Experiment.<field> (the binding of older run folders) -> its binding now.
MOVED = {f.name: f'{c.__name__}.{f.name}' for c in CLASSES for f in dataclasses.fields(c)}


def config_hash() -> str:
  """The hash of this run's gin config, which its checkpoints record."""
  return hashlib.sha256(gin.config_str().encode()).hexdigest()
