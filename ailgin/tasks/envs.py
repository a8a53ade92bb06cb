"""Task factory: the paper's tasks as gymnasium environments with actions in [-1, 1]."""
import difflib

import gin
import gymnasium as gym
import numpy as np

from ailgin import config

# Task name -> gymnasium id. The Adroit tasks come from gymnasium-robotics.
TASKS = {
    'HalfCheetah-v5': 'HalfCheetah-v5',
    'Hopper-v5': 'Hopper-v5',
    'Walker2d-v5': 'Walker2d-v5',
    'Ant-v5': 'Ant-v5',
    'Humanoid-v5': 'Humanoid-v5',
    'AdroitHandPen-v1': 'AdroitHandPen-v1',
    'AdroitHandDoor-v1': 'AdroitHandDoor-v1',
    'AdroitHandHammer-v1': 'AdroitHandHammer-v1',
    'InvertedPendulum-v5': 'InvertedPendulum-v5',
    'Pendulum-v1': 'Pendulum-v1',
}


class RescaleAction(gym.ActionWrapper):
  """Maps actions in [-1, 1] linearly onto the task's bounds (clipping out-of-range ones)."""

  def __init__(self, env):
    super().__init__(env)
    self._low = env.action_space.low.astype(np.float64)
    self._high = env.action_space.high.astype(np.float64)
    self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

  def action(self, action):
    action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
    return (self._low + (action + 1.0) * 0.5 * (self._high - self._low)).astype(np.float32)


def check_task(task):
  if task not in TASKS:
    close = difflib.get_close_matches(task, TASKS, n=1)
    hint = f' Did you mean {close[0]!r}?' if close else ''
    raise config.ConfigError(f'Unknown task {task!r}.{hint} Known tasks: {", ".join(TASKS)}')


@gin.configurable
def make_env(task=gin.REQUIRED, seed=None):
  """Builds ``task`` with actions scaled to [-1, 1]; ``seed`` seeds the action space too.

  Episodes end with gymnasium's (terminated, truncated): termination is a true end of the
  task, truncation a time limit, which the absorbing state treats differently.
  """
  check_task(task)
  if task.startswith('Adroit'):
    import gymnasium_robotics  # pylint: disable=import-outside-toplevel
    gym.register_envs(gymnasium_robotics)
  env = RescaleAction(gym.make(TASKS[task]))
  if seed is not None:
    env.action_space.seed(seed)
  return env


def get_state(env):
  """What a checkpoint needs to continue ``env`` mid-episode: the simulator state and the
  time-limit counter (MuJoCo tasks: positions, velocities, actuator state, time and the model
  fields their resets randomize; others: the unwrapped ``state``)."""
  u = env.unwrapped
  state = {'elapsed': env.get_wrapper_attr('_elapsed_steps')}
  if hasattr(u, 'data') and hasattr(u, 'model'):
    state['mujoco'] = {'qpos': u.data.qpos.copy(), 'qvel': u.data.qvel.copy(),
                       'act': u.data.act.copy(), 'time': float(u.data.time)}
    state['model'] = {k: getattr(u.model, k).copy()
                      for k in ('body_pos', 'body_quat', 'site_pos', 'site_quat')}
  else:
    state['state'] = np.array(u.state, copy=True)
  return state


def set_state(env, state):
  u = env.unwrapped
  env.set_wrapper_attr('_elapsed_steps', state['elapsed'])
  if 'mujoco' in state:
    for k, v in state['model'].items():
      getattr(u.model, k)[:] = v
    u.set_state(state['mujoco']['qpos'], state['mujoco']['qvel'])
    u.data.act[:] = state['mujoco']['act']
    u.data.time = state['mujoco']['time']
  else:
    u.state = np.array(state['state'], copy=True)
