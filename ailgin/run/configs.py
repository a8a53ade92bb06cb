"""A run's configuration: three frozen, gin-configurable dataclasses (as Acme's AIL config).

``RunConfig`` holds what the run is (task, length, evaluations, RL algorithm, discount,
evaluation policy, observation normalization), ``ReplayConfig`` how it fills and samples its
replay and how often it updates, ``ImitationConfig`` what the imitation adds (demonstrations,
absorbing state, expert replay, BC pretraining, the discriminator's replay and update ratio).
The wiring of ailgin.config binds every field to its choice or run-setting macro, so a run binds
``discount = 0.99`` or ``RunConfig.discount = 0.99``.

Until 9e36739 these fields were parameters of ``Experiment`` (``Experiment.discount``): such a
binding is refused with its new name (``MOVED``), and ``legacy_config_str`` rewrites this run's
gin config as that code wrote it, so that a checkpoint written then resumes (its config hash is
of that text).
"""
import dataclasses
import hashlib
from typing import List, Optional, Tuple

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

# Experiment.<field> (the binding until 9e36739) -> its binding now.
MOVED = {f.name: f'{c.__name__}.{f.name}' for c in CLASSES for f in dataclasses.fields(c)}


def _statements(block: str) -> list:
  """A gin config_str block's binding statements (a statement's continuation lines indented)."""
  out: list = []
  for line in block.split('\n'):
    if line.startswith(' ') and out:
      out[-1] += '\n' + line
    elif line and not line.startswith('#'):
      out.append(line)
  return out


def _rename(statement: str, configurable: str) -> str:
  """A binding statement of config_str under another configurable's name, wrapped as gin wraps
  it (the value on the key's line where key and value fit in 80 characters)."""
  key, value = statement.split(' = ', 1)
  key = configurable + '.' + key.split('.', 1)[1]
  lines = ([line[4:] for line in value.split('\n')[1:]] if value.startswith('\\\n')
           else value.split('\n'))
  if len(lines) == 1 and len(key + lines[0]) <= 80:
    return f'{key} = {lines[0]}'
  return key + ' = \\\n' + '\n'.join('    ' + line for line in lines)


def legacy_config_str(text: str) -> str:
  """``text`` (gin.config_str()) as the code before these classes wrote it: their sections
  merged into one ``Experiment`` section, sorted as gin sorts them."""
  body = text.rstrip('\n')
  blocks = body.split('\n\n')
  names = {c.__name__ for c in CLASSES}
  moved: List[str] = []
  kept: List[Tuple[str, str]] = []  # (section name, or '' for imports and macros; text)
  for block in blocks:
    header = block.split('\n', 1)[0]
    name = header[len('# Parameters for '):-1] if header.startswith('# Parameters for ') else ''
    if name in names:
      moved += [_rename(s, 'Experiment') for s in _statements(block)]
    else:
      kept.append((name, block))
  if moved:
    section = ('# Parameters for Experiment:\n# ' + '=' * 78 + '\n'
               + '\n'.join(sorted(moved, key=lambda s: s.split(' =', 1)[0])))
    sections = [(n, b) for n, b in kept if n] + [('Experiment', section)]
    sections.sort(key=lambda nb: nb[0].lower())
    kept = [(n, b) for n, b in kept if not n] + sections
  return '\n\n'.join(b for _, b in kept) + text[len(body):]


def config_hashes() -> tuple:
  """(hash of this run's gin config, hash of its text as 9e36739 wrote it): a checkpoint of
  either resumes."""
  text = gin.config_str()
  return tuple(hashlib.sha256(t.encode()).hexdigest() for t in (text, legacy_config_str(text)))
