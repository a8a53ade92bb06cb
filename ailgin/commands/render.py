"""ailgin-render: a video (MP4 or GIF) of a run's policy, a shipped expert or a demonstration file.

  ailgin-render --workdir=runs/hopper            # runs/hopper/videos/policy-<step>.mp4, report.html
  ailgin-render --expert=Hopper-v5 --out=hopper-expert.gif    # a shipped expert, by name
  ailgin-render --demonstrations=ailgin/data/demos/Hopper-v5.h5 --trajectory=3 --out=demo.mp4

A policy acts with its mode (C29 'mode') from episode resets seeded as ailgin.rollout seeds
them; a demonstration is drawn from its observations (positions and velocities, the Gym MuJoCo
layout). With --workdir the video goes into the run's videos/ folder and the run's HTML page,
<workdir>/report.html, is rewritten to show it beside the run's result and evaluation curve.

MuJoCo renders off screen: without a display ailgin sets MUJOCO_GL=egl (Debian/Ubuntu packages
libegl1 and libgl1-mesa-dri); MUJOCO_GL=osmesa (libosmesa6) works too. An MP4 needs the
``video`` extra (imageio-ffmpeg); a GIF needs only Pillow.
"""
import os
import sys
from typing import Sequence

from absl import app
from absl import flags

from ailgin.commands import cli

flags.DEFINE_string('demonstrations', None, 'A demonstration file (ailgin or D4RL HDF5) to draw.')
flags.DEFINE_integer('trajectory', 0, 'With --demonstrations: which trajectory to draw.')
flags.DEFINE_integer('episodes', 1, 'With --workdir or --expert: episodes to film, one after the '
                     'other.')
flags.DEFINE_integer('episode_seed', 0, 'With --workdir or --expert: the seed of the episode '
                     'resets.')
flags.DEFINE_integer('max_frames', None, 'Stop after this many frames (default: the whole '
                     'episodes or trajectory).')
flags.DEFINE_string('camera', None, "A named camera of the task's model (default: its 'track' "
                    "camera, which follows the body on the Gym MuJoCo tasks, else the env's view).")
flags.DEFINE_integer('width', None, 'Frame width in pixels (default: the env\'s, 480 for MuJoCo).')
flags.DEFINE_integer('height', None, 'Frame height in pixels (default: the env\'s).')
FLAGS = flags.FLAGS


def _size():
  if (FLAGS.width is None) != (FLAGS.height is None):
    raise app.UsageError('Give both --width and --height, or neither.')
  if FLAGS.width is not None and min(FLAGS.width, FLAGS.height) < 16:
    raise app.UsageError(f'--width={FLAGS.width} --height={FLAGS.height}: at least 16 pixels each.')
  return None if FLAGS.width is None else (FLAGS.width, FLAGS.height)


def render() -> None:
  """The command: the frames of the source the flags name, written to --out."""
  from ailgin import api, config, video  # pylint: disable=import-outside-toplevel
  from ailgin.run import expert_policy, page  # pylint: disable=import-outside-toplevel
  from ailgin.tasks import demos  # pylint: disable=import-outside-toplevel
  sources = [bool(cli.WORKDIR.value), bool(FLAGS.expert), bool(FLAGS.demonstrations)]
  if sum(sources) != 1:
    raise app.UsageError('Give one of --workdir (a run), --expert (a shipped expert) and '
                         '--demonstrations (a demonstration file).')
  if FLAGS.episodes < 1:
    raise app.UsageError(f'--episodes={FLAGS.episodes}: at least 1.')
  size = _size()
  if FLAGS.max_frames is not None and FLAGS.max_frames < 1:
    raise app.UsageError(f'--max_frames={FLAGS.max_frames}: at least 1.')
  if FLAGS.demonstrations:
    path = config.find_data_file(FLAGS.demonstrations)  # The shipped ones from anywhere.
    task = cli.TASK.value or demos.load(path)[1].get('task')
    if not task:
      raise app.UsageError(f'{FLAGS.demonstrations} records no task: give --task.')
    out = cli.require_out()
    count = video.demonstration_video(out, path, task, FLAGS.trajectory, size,
                                      FLAGS.max_frames, FLAGS.camera)
    said = f' (trajectory {FLAGS.trajectory} of {FLAGS.demonstrations})'
  else:
    if FLAGS.expert:
      task, batch_policy, _, _ = expert_policy.load(FLAGS.expert, FLAGS.trust_expert)
      policy = api.single_or_batch(batch_policy)
      out = cli.require_out()
    else:
      run = api.load_run(cli.require_workdir(), FLAGS.trust_expert)
      task, policy = run.task, run.policy
      name = f'policy-step{run.step}-seed{FLAGS.episode_seed}.mp4'
      out = cli.OUT.value or os.path.join(run.workdir, page.VIDEO_DIR, name)
    count, episodes = video.policy_video(out, policy, task, FLAGS.episodes, FLAGS.episode_seed,
                                         size, FLAGS.max_frames, FLAGS.camera)
    said = ''.join(f'; episode {e["episode"]}: return {e["return"]:.1f}, {e["length"]} steps'
                   for e in episodes)
  print(f'wrote {count} frames of {task} to {out}{said}')
  if cli.WORKDIR.value:
    print(f'the run\'s page: {page.write(cli.WORKDIR.value)}')


def main(argv: Sequence[str]) -> None:
  del argv
  from ailgin import config, video  # pylint: disable=import-outside-toplevel
  from ailgin.run import checkpoints  # pylint: disable=import-outside-toplevel
  from ailgin.tasks import demos  # pylint: disable=import-outside-toplevel
  try:
    render()
  except (video.VideoError, demos.DemonstrationError, config.ConfigError,
          checkpoints.CheckpointError) as e:
    sys.exit(f'ailgin-render: {cli.one_line(e)}')


def console_main() -> None:
  cli.run(main, __doc__, __name__, shared=('workdir', 'out', 'expert', 'trust_expert', 'task'))


if __name__ == '__main__':
  console_main()
