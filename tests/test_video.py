"""Videos (ailgin.video, ailgin-render), drawn headless by MuJoCo's own renderer: a few frames
each, of a policy, of a demonstration file and of a run, whose page links them."""
import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

import ailgin
from ailgin import config, video
from ailgin.tasks import demos, envs

DEMOS = os.path.join(config.REPO_ROOT, 'ailgin', 'data', 'demos')


def _frames(path):
  return [np.asarray(f)[..., :3] for f in imageio.mimread(path, memtest=False)]


@pytest.mark.parametrize('suffix', ['.mp4', '.gif'])
def test_a_policy_is_filmed_in_real_time_from_the_episodes_rollout_plays(tmp_path, suffix):
  """A policy's video holds its episode's frames, every k-th control step's where the task runs
  faster than the format (InvertedPendulum: 25 steps per second, within both), and the episode
  filmed is the one ailgin.rollout plays with the same seed."""
  policy = lambda obs: np.array([0.8])  # Pushes the cart one way: the pole falls in ~10 steps.
  path = str(tmp_path / f'p{suffix}')
  episodes = ailgin.record(policy, 'InvertedPendulum-v5', path, episodes=2, seed=3,
                           size=(64, 48))
  played = ailgin.rollout(policy, 'InvertedPendulum-v5', episodes=2, seed=3)
  assert episodes.to_dict('records') == played.to_dict('records')
  frames = _frames(path)
  assert len(frames) == int(played['length'].sum()) + 2  # One per step and one per reset.
  assert frames[0].shape == (48, 64, 3)
  assert len({f.tobytes() for f in frames}) > len(frames) // 2  # The pole moves.


def test_a_fast_task_keeps_every_kth_frame_and_max_frames_stops_it(tmp_path):
  """Hopper runs 125 control steps a second: an MP4 (at most 60 fps) keeps every 3rd step's
  frame at 125/3 fps, a GIF (at most 25) every 5th at 25 fps."""
  env = video._render_env('Hopper-v5', (32, 32))
  env.reset(seed=0)
  assert video.env_fps(env) == 125
  for suffix, step in (('.mp4', 3), ('.gif', 5)):
    film = video._Film(env, 'x' + suffix, max_frames=4)
    kept = [len(list(film())) for _ in range(30)]
    assert film.step == step and film.fps == pytest.approx(125 / step)
    assert kept[:2 * step + 1] == ([1] + [0] * (step - 1)) * 2 + [1] and sum(kept) == 4


@pytest.mark.parametrize('task,skip', [('InvertedPendulum-v5', 0), ('Hopper-v5', 1),
                                       ('Ant-v5', 2)])
def test_the_state_a_demonstration_frame_shows_gives_back_its_observation(task, skip):
  """Drawing a demonstration puts the simulator in the state its observation lists (positions
  without the root's x (Ant: x and y), then velocities): that state's observation is the
  recorded one (its positions and velocities; Ant's contact forces need a step), here for the
  shipped demonstrations' first 50 steps."""
  env = video._render_env(task, (32, 32))
  assert video.state_layout(env) == skip
  trajectories, _ = demos.load(os.path.join(DEMOS, f'{task}.h5'), *envs.dims(env))
  u = env.unwrapped
  nq, nv = len(u.data.qpos), len(u.data.qvel)
  for obs in trajectories[0]['observations'][:50]:
    root = np.full(skip, 7.0)  # Any x (y): the observation leaves it out.
    u.set_state(np.concatenate([root, obs[:nq - skip]]), obs[nq - skip:nq - skip + nv])
    shown = u._get_obs()[:nq - skip + nv]  # pylint: disable=protected-access
    np.testing.assert_allclose(shown, obs[:nq - skip + nv], atol=1e-5)


def test_a_demonstration_file_is_drawn_and_travels(tmp_path):
  """ailgin-render --demonstrations: a few frames of the shipped Hopper demonstrations, at the
  size asked for, the body carried forward (the frames change though the camera follows it)."""
  path = tmp_path / 'demo.mp4'
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.render',
                        f'--demonstrations={os.path.join(DEMOS, "Hopper-v5.h5")}',
                        '--trajectory=1', '--max_frames=8', '--width=48', '--height=32',
                        f'--out={path}'], capture_output=True, text=True, cwd=tmp_path)
  assert out.returncode == 0, out.stderr
  assert out.stdout.startswith(f'wrote 8 frames of Hopper-v5 to {path}'), out.stdout
  frames = _frames(str(path))
  assert len(frames) == 8 and frames[0].shape == (32, 48, 3)
  assert len({f.tobytes() for f in frames}) == 8
  assert os.listdir(tmp_path) == ['demo.mp4']  # Nothing else left beside it.


def test_a_runs_video_goes_into_its_folder_and_its_page_shows_it(tmp_path):
  """ailgin-render --workdir: videos/policy-step<N>-seed<S>.mp4 in the run, and report.html
  linking it beside the run's result, evaluation curve and config."""
  from test_train import FILES, TINY  # pylint: disable=import-outside-toplevel
  workdir = tmp_path / 'run'
  ailgin.train(FILES, TINY, workdir=str(workdir))
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.render', f'--workdir={workdir}',
                        '--max_frames=5', '--width=32', '--height=32'],
                       capture_output=True, text=True, cwd=tmp_path)
  assert out.returncode == 0, out.stderr
  clip = 'videos/policy-step600-seed0.mp4'
  assert len(_frames(str(workdir / clip))) == 5
  page = (workdir / 'report.html').read_text()
  for link in (clip, 'figures/eval.png', 'operative_config.gin', 'result.json'):
    assert f'"{link}"' in page, link
  assert (workdir / 'figures' / 'eval.png').stat().st_size > 1000


@pytest.mark.parametrize('args,message', [
    (['--out=x.avi'], "ailgin-render: 'x.avi': a video is one of .mp4, .gif."),
    (['--out=x.gif', '--camera=top'],
     "ailgin-render: camera 'top': Hopper-v5 has the cameras track."),
    (['--out=x.gif', '--trajectory=11'],
     'ailgin-render: trajectory 11: {demos} holds trajectories 0-10.'),
])
def test_bad_video_requests_are_one_line(tmp_path, args, message):
  path = os.path.join(DEMOS, 'Hopper-v5.h5')
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.render',
                        f'--demonstrations={path}'] + args,
                       capture_output=True, text=True, cwd=tmp_path)
  assert out.returncode != 0 and 'Traceback' not in out.stderr
  assert out.stderr.strip().splitlines()[-1] == message.format(demos=path), out.stderr
  assert not os.listdir(tmp_path)


ABSL_SCRIPT = '''
from absl import app, logging
import ailgin

def main(_):
  logging.info('the script logs at INFO')
  ailgin.record(lambda obs: 0 * obs[:1] + 3, 'InvertedPendulum-v5', '{out}')  # Falls at once.

app.run(main)
'''


@pytest.mark.parametrize('gl', ['egl', None])
def test_a_users_absl_script_gets_no_line_of_pyopengl(tmp_path, gl):
  """Where MUJOCO_GL=egl is set (or ailgin.video sets it), PyOpenGL logs its accelerate module's
  absence at INFO on import, which absl's handler would print; the script's own INFO stays."""
  script = tmp_path / 'script.py'
  script.write_text(ABSL_SCRIPT.format(out=tmp_path / 'v.gif'))
  env = {k: v for k, v in os.environ.items() if k not in ('MUJOCO_GL', 'DISPLAY')}
  env.update({'MUJOCO_GL': gl} if gl else {})
  proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env,
                        cwd=tmp_path, check=True)
  assert 'the script logs at INFO' in proc.stderr and 'OpenGL' not in proc.stderr, proc.stderr
  assert (tmp_path / 'v.gif').exists()
