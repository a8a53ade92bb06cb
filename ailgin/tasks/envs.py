"""Task factory: any gymnasium environment with Box observations and actions, its actions scaled
to [-1, 1].

A task is a gymnasium id: a registered one (the paper's ten tasks, bound by the ``gin/env/``
fragments, are ids of gymnasium and gymnasium-robotics), or gymnasium's ``module:EnvId`` form,
which imports ``module`` (found on ``sys.path``, which ailgin's commands extend with the working
directory, as ``python -m`` does) so that it registers ``EnvId``. Every task goes through the
same code: nothing here or in the agent branches on a task's name.
"""
import difflib
import importlib
import json
import os
import sys
from typing import Any, Optional, Sequence, Tuple

import gin
import gymnasium as gym
import numpy as np

from ailgin import config

# The paper's tasks (App. E) and the two small ones of the quickstart and tests.
PAPER_TASKS = ('HalfCheetah-v5', 'Hopper-v5', 'Walker2d-v5', 'Ant-v5', 'Humanoid-v5',
               'AdroitHandPen-v1', 'AdroitHandDoor-v1', 'AdroitHandHammer-v1')
SMALL_TASKS = ('InvertedPendulum-v5', 'Pendulum-v1')
# Packages that register environments when imported, tried for an id gymnasium does not know.
PROVIDERS = ('gymnasium_robotics',)


class RescaleAction(gym.ActionWrapper):
  """Maps actions in [-1, 1] linearly onto the task's bounds (clipping out-of-range ones)."""

  def __init__(self, env: Any):
    super().__init__(env)
    self.native_low = env.action_space.low.astype(np.float64)  # The task's own bounds.
    self.native_high = env.action_space.high.astype(np.float64)
    self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

  def action(self, action: np.ndarray) -> np.ndarray:
    action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
    return (self.native_low + (action + 1.0) * 0.5 * (self.native_high - self.native_low)
            ).astype(np.float32)

  def to_unit(self, native_action: np.ndarray) -> np.ndarray:
    """The inverse map: an action within the task's bounds -> [-1, 1] (clipped first)."""
    a = np.clip(np.asarray(native_action, np.float64), self.native_low, self.native_high)
    return (2.0 * (a - self.native_low) / (self.native_high - self.native_low) - 1.0
            ).astype(np.float32)


class NonFiniteError(RuntimeError):
  """An env returned a NaN or infinite observation or reward, or was given such an action."""


class CheckFinite(gym.Wrapper):
  """Stops a run where a non-finite value would enter it: an observation (of a reset or a step)
  or a reward the env returns, or an action it is given; the error names the env step and the
  coordinate. Nothing of that step reaches the replay, the statistics or a checkpoint."""

  def __init__(self, env: Any, task: str):
    super().__init__(env)
    self.task, self.steps, self.episode_steps = task, 0, 0

  def _check(self, what, value):
    value = np.asarray(value, np.float64)
    if not np.all(np.isfinite(value)):
      i = int(np.flatnonzero(~np.isfinite(value.reshape(-1)))[0])
      coordinate = f'{what}[{i}]' if value.ndim else what
      raise NonFiniteError(
          f'Task {self.task!r}: {coordinate} = {value.reshape(-1)[i]} at env step {self.steps} of '
          f'this env (step {self.episode_steps} of its episode); the run stops before it enters '
          'the replay, and its last checkpoint is good.')

  def reset(self, **kwargs: Any) -> tuple:
    obs, info = self.env.reset(**kwargs)
    self.episode_steps = 0
    self._check('the observation of a reset: observation', obs)
    return obs, info

  def step(self, action: np.ndarray) -> tuple:
    self._check('action', action)
    obs, reward, terminated, truncated, info = self.env.step(action)
    self.steps += 1
    self.episode_steps += 1
    self._check('observation', obs)
    self._check('reward', reward)
    return obs, reward, terminated, truncated, info


def import_module(name: str, what: str) -> Any:
  """Imports the user module ``name``; ConfigError in one line where it cannot be."""
  try:
    return importlib.import_module(name)
  except ImportError as e:
    raise config.ConfigError(
        f'{what}: cannot import module {name!r} ({e}); run from the directory that holds it, '
        'put that directory on PYTHONPATH, or pip install the package.') from e
  except Exception as e:  # The module's own code failed: say where, in one line.
    raise config.ConfigError(f'{what}: importing module {name!r} failed: '
                             f'{type(e).__name__}: {e}') from e


IMPORTS = 'imports.json'  # In a run directory: the user modules the run imported.


def import_record(task: str, gin_imports: Sequence[str] = ()) -> dict:
  """What a run records of the modules its configuration imported (IMPORTS): the module of a
  ``module:EnvId`` task and those of gin ``import`` statements, each with its file, and the
  directories they were imported from, which a resume puts on sys.path (``add_recorded_paths``).
  Installed packages and the standard library are left out."""
  site = tuple(p for p in sys.path if p.endswith(('site-packages', 'dist-packages')))
  names = [task.rpartition(':')[0]] + list(gin_imports)
  modules = {}
  for top in sorted({n.split('.')[0] for n in names if n}):
    path = getattr(sys.modules.get(top), '__file__', None)
    if path and not path.startswith(site + (sys.base_prefix, sys.prefix)):
      modules[top] = os.path.abspath(path)
  roots = {os.path.dirname(os.path.dirname(path)) if os.path.basename(path) == '__init__.py'
           else os.path.dirname(path) for path in modules.values()}
  return {'cwd': os.getcwd(), 'modules': modules, 'paths': sorted(roots)}


def add_recorded_paths(workdir: str) -> None:
  """Puts the import directories a run in ``workdir`` recorded on sys.path (after the others),
  so that resuming it or rolling it out works from any directory."""
  try:
    with open(os.path.join(workdir, IMPORTS)) as f:
      paths = json.load(f).get('paths', [])
  except (OSError, ValueError, AttributeError):
    return
  for path in paths:
    if isinstance(path, str) and path not in sys.path:
      sys.path.append(path)


def env_id(task: str) -> str:
  """The gymnasium id of ``task`` without its module part: the score table's key for it."""
  return task.rpartition(':')[2]


def check_task(task: str) -> str:
  """The gymnasium id of ``task`` (its module imported where it names one); ConfigError for an
  id nobody registered."""
  if not isinstance(task, str) or not task:
    raise config.ConfigError(f'task must be a gymnasium id (a string), got {task!r}.')
  module, _, env_id = task.rpartition(':')
  if module:
    import_module(module, f'task {task!r}')
  if env_id not in gym.registry:
    for provider in PROVIDERS:
      try:
        importlib.import_module(provider)
      except ImportError:
        pass
  if env_id in gym.registry:
    return env_id
  close = difflib.get_close_matches(env_id, list(gym.registry), n=1)
  hint = f' Did you mean {close[0]!r}?' if close else ''
  where = f' (module {module!r} did not register it)' if module else ''
  raise config.ConfigError(
      f'Unknown task {task!r}{where}.{hint} A task is a registered gymnasium id (the paper\'s: '
      f'{", ".join(PAPER_TASKS)}) or "module:EnvId", whose module registers EnvId.')


def check_spaces(task: str, env: Any) -> None:
  """Refuses what the agent cannot act in: it needs flat Box observations and actions with
  finite bounds."""
  obs, act = env.observation_space, env.action_space
  for what, space in (('observation', obs), ('action', act)):
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
      raise config.ConfigError(f'Task {task!r}: its {what} space is {space}; ailgin needs a 1-D '
                               f'gymnasium.spaces.Box (flatten it with a wrapper in your module).')
  if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))
          and np.all(act.high > act.low)):
    raise config.ConfigError(f'Task {task!r}: its action space {act} needs finite bounds with '
                             'high > low (actions are scaled to [-1, 1]).')


def dims(env: Any) -> Tuple[int, int]:
  """(observation size, action size) of an env of 1-D Box spaces (check_spaces)."""
  return env.observation_space.shape[0], env.action_space.shape[0]


_MUJOCO_WARNED: set = set()


def _mujoco_warning(message: str) -> None:
  if message not in _MUJOCO_WARNED:
    _MUJOCO_WARNED.add(message)
    print(f'MuJoCo warning: {message}', file=sys.stderr, flush=True)


def route_mujoco_warnings() -> None:
  """MuJoCo's warnings to stderr (a run's log), each once: its own handler prints every one and
  appends it to MUJOCO_LOG.TXT in the working directory (HalfCheetah's model warns three times
  per env of a deprecated attribute)."""
  try:
    import mujoco  # pylint: disable=import-outside-toplevel
  except ImportError:
    return
  if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_mujoco_warning)


@gin.configurable
def make_env(task: str = gin.REQUIRED, seed: Optional[int] = None, **make_kwargs: Any) -> Any:
  """Builds ``task`` with actions scaled to [-1, 1]; ``seed`` seeds the action space too;
  ``make_kwargs`` go to gymnasium.make (ailgin.video's render_mode, width and height).

  Episodes end with gymnasium's (terminated, truncated): termination is a true end of the
  task, truncation a time limit, which the absorbing state treats differently.
  """
  route_mujoco_warnings()
  env = gym.make(check_task(task), **make_kwargs)
  check_spaces(task, env)
  env = RescaleAction(CheckFinite(env, task))
  if seed is not None:
    env.action_space.seed(seed)
  return env


def get_state(env: Any) -> Optional[dict]:
  """What a checkpoint needs to continue ``env`` mid-episode, or None where its simulator
  state cannot be read: the time-limit counter and the simulator state (MuJoCo tasks: positions,
  velocities, actuator state, time and the model fields their resets randomize; classic-control
  tasks: the unwrapped ``state`` array)."""
  u = env.unwrapped
  try:
    elapsed = env.get_wrapper_attr('_elapsed_steps')
  except AttributeError:
    elapsed = None
  state = {'elapsed': elapsed}
  if hasattr(u, 'data') and hasattr(u, 'model') and hasattr(u, 'set_state'):
    state['mujoco'] = {'qpos': u.data.qpos.copy(), 'qvel': u.data.qvel.copy(),
                       'act': u.data.act.copy(), 'time': float(u.data.time)}
    state['model'] = {k: getattr(u.model, k).copy()
                      for k in ('body_pos', 'body_quat', 'site_pos', 'site_quat')}
  elif isinstance(getattr(u, 'state', None), np.ndarray):
    state['state'] = np.array(u.state, copy=True)
  else:
    return None
  return state


def set_state(env: Any, state: dict) -> None:
  u = env.unwrapped
  if state['elapsed'] is not None:
    env.set_wrapper_attr('_elapsed_steps', state['elapsed'])
  if 'mujoco' in state:
    for k, v in state['model'].items():
      getattr(u.model, k)[:] = v
    u.set_state(state['mujoco']['qpos'], state['mujoco']['qvel'])
    u.data.act[:] = state['mujoco']['act']
    u.data.time = state['mujoco']['time']
  else:
    u.state = np.array(state['state'], copy=True)
