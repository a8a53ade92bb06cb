"""Videos of a policy or of a demonstration file, drawn by MuJoCo's own renderer off screen.

On a machine without a display, MuJoCo renders through EGL (``MUJOCO_GL=egl``, set here where
it is unset: Debian/Ubuntu's libegl1 and libgl1-mesa-dri) or OSMesa (``MUJOCO_GL=osmesa``:
libosmesa6). A video is an MP4 (imageio-ffmpeg, the ``video`` extra) or a GIF (Pillow), by
the output's suffix, written atomically, in real time (MAX_FPS).
"""
import math
import os
import warnings
from typing import Any, Callable, Iterator, List, Optional, Tuple

import gymnasium as gym
import numpy as np

from ailgin.run import evaluation, runio
from ailgin.tasks import demos, envs

# The highest frame rate a video is written at (a GIF's frame times are whole centiseconds,
# and browsers slow down frames shorter than 2); a faster task keeps every k-th step's frame.
MAX_FPS = {'.mp4': 60.0, '.gif': 25.0}
TRACKING_CAMERA = 'track'
# Of the shadow map: MuJoCo's default, 4096, made a 480x480 Hopper frame take 1.5x as long with
# Mesa's software renderer (0.30 s against 0.19 s on a shared core).
SHADOW_SIZE = 1024
Size = Optional[Tuple[int, int]]


class VideoError(ValueError):
  """A video that cannot be drawn or written, in one line."""


def _cameras(env: Any) -> List[str]:
  """The named cameras of a MuJoCo env's model (none for another env)."""
  model = getattr(env.unwrapped, 'model', None)
  if model is None:
    return []
  import mujoco  # pylint: disable=import-outside-toplevel
  names = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))
  return [n for n in names if n]


def _render_env(task: str, size: Size, camera: Optional[str] = None) -> Any:
  """``task`` built to render RGB frames off screen (``size`` (width, height), or the env's own
  default) from the model's camera ``camera``; by default its ``track`` camera (the Gym MuJoCo
  tasks' camera that follows the body), else the env's own view."""
  if 'MUJOCO_GL' not in os.environ and not os.environ.get('DISPLAY'):
    os.environ['MUJOCO_GL'] = 'egl'
  kwargs: dict = {} if size is None else {'width': size[0], 'height': size[1]}
  env = envs.make_env(task, render_mode='rgb_array', **kwargs)
  cameras = _cameras(env)
  if camera is None and TRACKING_CAMERA in cameras:
    camera = TRACKING_CAMERA
  if camera is not None:
    if camera not in cameras:
      raise VideoError(f'camera {camera!r}: {task} has '
                       + (f'the cameras {", ".join(cameras)}.' if cameras else 'no named camera.'))
    env.close()
    env = envs.make_env(task, render_mode='rgb_array', camera_name=camera, **kwargs)
  model = getattr(env.unwrapped, 'model', None)
  if model is not None:  # A software renderer draws the shadow map at every frame.
    model.vis.quality.shadowsize = min(int(model.vis.quality.shadowsize), SHADOW_SIZE)
  return env


def _frame(env: Any) -> np.ndarray:
  try:
    frame = env.render()
  except gym.error.Error:  # The env's own complaint (a render before its reset): a bug here.
    raise
  except Exception as e:  # pylint: disable=broad-except
    raise VideoError(f'MuJoCo could not render off screen with MUJOCO_GL='
                     f'{os.environ.get("MUJOCO_GL")!r} ({type(e).__name__}: '
                     f'{str(e).splitlines()[0] if str(e) else ""}): install libegl1 and '
                     'libgl1-mesa-dri for egl, or libosmesa6 and set MUJOCO_GL=osmesa.') from e
  if frame is None:
    raise VideoError('The env returned no frame for render_mode="rgb_array".')
  return np.asarray(frame)


def env_fps(env: Any) -> float:
  """The env's real-time frame rate: its render_fps, else one frame per control step."""
  rate = env.metadata.get('render_fps')
  if rate:
    return float(rate)
  dt = getattr(env.unwrapped, 'dt', None)
  return 1.0 / dt if dt else 30.0


class _Film:
  """Keeps every ``step``-th control step's frame, so that the video plays in real time at no
  more than MAX_FPS of its format, up to ``max_frames``."""

  def __init__(self, env: Any, path: str, max_frames: Optional[int]):
    self.env, self.max_frames = env, max_frames
    self.step = max(1, math.ceil(env_fps(env) / MAX_FPS[_suffix(path)]))
    self.fps = env_fps(env) / self.step
    self.seen = self.kept = 0

  def full(self) -> bool:
    return self.max_frames is not None and self.kept >= self.max_frames

  def __call__(self) -> Iterator[np.ndarray]:
    """The frame of the env's state now, where it is one to keep."""
    self.seen += 1
    if (self.seen - 1) % self.step == 0 and not self.full():
      self.kept += 1
      yield _frame(self.env)


def policy_video(path: str, policy: Callable[[np.ndarray], np.ndarray], task: str,
                 episodes: int = 1, seed: int = 0, size: Size = None,
                 max_frames: Optional[int] = None,
                 camera: Optional[str] = None) -> Tuple[int, List[dict]]:
  """Films ``episodes`` episodes of ``policy`` (one observation -> one action) on ``task``,
  episode i reset as ailgin.rollout resets it, into ``path``; returns (frames written, one
  {episode, return, length} per episode filmed whole)."""
  env = _render_env(task, size, camera)
  film = _Film(env, path, max_frames)
  stats: List[dict] = []

  def frames():
    for _ in evaluation.play(env, policy, episodes, seed, stats):
      if film.full():
        return
      yield from film()
  return write(path, frames(), film.fps), stats


def state_layout(env: Any) -> int:
  """How many leading joint positions (the root's x, or x and y) ``env``'s observation leaves
  out before it lists the other positions and then the velocities: the Gym MuJoCo layout, checked
  on a reset. A VideoError where the observation does not start that way."""
  u = env.unwrapped
  if not (hasattr(u, 'data') and hasattr(u, 'set_state')):
    raise VideoError(f'{envs.env_id(env.spec.id)} is not a MuJoCo task: only a MuJoCo task\'s '
                     'demonstrations can be drawn (render a policy instead).')
  obs, _ = env.reset(seed=0)
  qpos, qvel = u.data.qpos, u.data.qvel
  for skip in (0, 1, 2):
    n = len(qpos) - skip
    if (len(obs) >= n + len(qvel) and np.allclose(obs[:n], qpos[skip:], atol=1e-5)
        and np.allclose(obs[n:n + len(qvel)], qvel, atol=1e-5)):
      return skip
  raise VideoError(f'{env.spec.id}\'s observation does not start with its joint positions and '
                   'velocities, so a demonstration of it cannot be drawn from its observations '
                   '(render the policy that made it instead).')


def demonstration_video(path: str, demonstrations: str, task: str, trajectory: int = 0,
                        size: Size = None, max_frames: Optional[int] = None,
                        camera: Optional[str] = None) -> int:
  """Films trajectory ``trajectory`` of the demonstration file ``demonstrations``, recorded on
  ``task``, into ``path``; returns the frames written. Each frame puts the simulator in the state
  the observation gives (positions, then velocities: state_layout); the positions the observation
  leaves out (the root's x, or x and y) are integrated from their velocities, so the body
  travels over the floor as it did. Velocities the task clips in its observation (Hopper's and
  Walker2d's at 10) are drawn clipped."""
  env = _render_env(task, size, camera)
  skip = state_layout(env)
  obs_dim, act_dim = envs.dims(env)
  trajectories, _ = demos.load(demonstrations, obs_dim, act_dim,
                               (env.native_low, env.native_high))
  if not 0 <= trajectory < len(trajectories):
    raise VideoError(f'trajectory {trajectory}: {demonstrations} holds trajectories 0-'
                     f'{len(trajectories) - 1}.')
  u = env.unwrapped
  nq, nv = len(u.data.qpos), len(u.data.qvel)
  t = trajectories[trajectory]
  observations = np.concatenate([t['observations'], t['next_observations'][-1:]])
  film = _Film(env, path, max_frames)

  def frames():
    root = np.zeros(skip)
    for obs in observations:
      qvel = obs[nq - skip:nq - skip + nv]
      u.set_state(np.concatenate([root, obs[:nq - skip]]), qvel)
      yield from film()
      root = root + u.dt * qvel[:skip]
  return write(path, frames(), film.fps)


def _suffix(path: str) -> str:
  suffix = os.path.splitext(path)[1].lower()
  if suffix not in MAX_FPS:
    raise VideoError(f'{path!r}: a video is one of {", ".join(MAX_FPS)}.')
  return suffix


def write(path: str, frames: Iterator[np.ndarray], rate: float) -> int:
  """Writes ``frames`` at ``rate`` frames per second to ``path`` (.mp4 or .gif), atomically;
  returns the number of frames."""
  suffix = _suffix(path)
  import imageio.v2 as imageio  # pylint: disable=import-outside-toplevel
  count = 0
  with runio.atomic_path(path, suffix) as tmp:
    if suffix == '.gif':
      stills = list(frames)
      imageio.mimsave(tmp, stills, format='GIF', duration=1000.0 / rate, loop=0)
      return len(stills)
    # imageio-ffmpeg starts ffmpeg with a fork, which JAX warns of: ffmpeg runs no JAX.
    with warnings.catch_warnings():
      warnings.filterwarnings('ignore', 'os.fork', RuntimeWarning)
      try:
        writer = imageio.get_writer(tmp, format='FFMPEG', fps=rate, macro_block_size=2)
      except (ImportError, ValueError, RuntimeError) as e:
        raise VideoError(f'{path}: writing an MP4 needs imageio-ffmpeg (pip install '
                         '"ailgin[video]"), or write a .gif.') from e
      with writer:
        for frame in frames:
          writer.append_data(frame)
          count += 1
  return count
