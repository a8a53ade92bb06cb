"""A user's own task for ailgin: a 2-D point mass that must reach a goal, and a scripted expert.

Importing this module registers ``pointmass/PointMass-v0``; ailgin imports it itself where the
task is named ``pointmass:pointmass/PointMass-v0`` (gymnasium's ``module:EnvId`` form).

Observation: position and goal, (x, y, goal_x, goal_y), each in [-1, 1]. Action: a velocity in
[-2, 2]^2, moved for 0.05 s a step. Reward: minus the distance to the goal. An episode
terminates at the goal (within 0.05) and is truncated after 100 steps. The env keeps its state
in private fields (no ``state`` array), as most users' envs do: ailgin checkpoints it anyway.
"""
import gymnasium as gym
import numpy as np

MAX_SPEED, DT, GOAL_RADIUS = 2.0, 0.05, 0.05


class PointMass(gym.Env):

  def __init__(self):
    self.observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    self.action_space = gym.spaces.Box(-MAX_SPEED, MAX_SPEED, (2,), np.float32)
    self._pos = self._goal = None

  def _obs(self):
    return np.concatenate([self._pos, self._goal]).astype(np.float32)

  def reset(self, *, seed=None, options=None):
    super().reset(seed=seed)
    self._pos = self.np_random.uniform(-1.0, 1.0, 2)
    self._goal = self.np_random.uniform(-1.0, 1.0, 2)
    return self._obs(), {}

  def step(self, action):
    velocity = np.clip(np.asarray(action, np.float64), -MAX_SPEED, MAX_SPEED)
    self._pos = np.clip(self._pos + DT * velocity, -1.0, 1.0)
    distance = float(np.linalg.norm(self._pos - self._goal))
    return self._obs(), -distance, distance < GOAL_RADIUS, False, {}


def expert(obs):
  """The scripted expert: head for the goal at up to full speed (an action in the env's own
  bounds, as ``ailgin-demos --policy=pointmass:expert`` expects)."""
  obs = np.asarray(obs, np.float64)
  return np.clip((obs[2:] - obs[:2]) / DT, -MAX_SPEED, MAX_SPEED)


gym.register('pointmass/PointMass-v0', entry_point='pointmass:PointMass', max_episode_steps=100)
