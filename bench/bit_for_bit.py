"""Whether a change keeps every run's result bit for bit: tiny runs of another checkout (the
baseline, e.g. a worktree of the commit before the change) and of this one, compared file by
file, and a checkpoint the baseline wrote resumed by this checkout.

  git worktree add --detach /tmp/base HEAD~1
  python bench/bit_for_bit.py --baseline=/tmp/base --out=/tmp/bit_for_bit

Each case is ``python -m ailgin.commands.train`` started in a checkout's directory (so that the
checkout's ailgin runs), same seed; ``train.jsonl`` (without ``steps_per_sec``), ``eval.jsonl``
and ``result.json`` must be identical. The resume case kills the baseline's run after its first
checkpoint and finishes it with this checkout (with --trust_unchecked_checkpoint where the
baseline writes an older checkpoint version, as a user resuming a run across the upgrade would).
Prints a line per case; exits 1 on a difference.
"""
import json
import os
import signal
import subprocess
import sys
import time

from absl import app
from absl import flags
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
# pylint: disable=wrong-import-position
from ailgin.run import checkpoints
flags.DEFINE_string('baseline', None, 'The checkout to compare with.', required=True)
flags.DEFINE_string('out', '/tmp/bit_for_bit', 'Where the runs go (emptied first).')
flags.DEFINE_list('cases', None, 'Only these cases (default: all).')
FLAGS = flags.FLAGS

TINY = ['num_env_steps=1000', 'min_replay_size=300', 'bc_steps=50', 'eval_episodes=2',
        'num_evaluations=2']
HOPPER = ['num_env_steps=3000', 'min_replay_size=1000', 'bc_steps=100', 'eval_episodes=2',
          'num_evaluations=3']
CASES = {
    'quickstart_sac': (['launch/quickstart.gin'], TINY),
    'quickstart_d4pg': (['launch/quickstart.gin'], TINY + ["direct_rl_algorithm='d4pg'"]),
    'quickstart_ppo': (['launch/ail_inverted_pendulum_ppo.gin'],
                       ['num_env_steps=2048', 'bc_steps=50', 'eval_episodes=2',
                        'num_evaluations=2']),
    'hopper_sac': (['launch/hopper.gin'], HOPPER),
    'hopper_td3': (['launch/hopper.gin'], HOPPER + ["direct_rl_algorithm='td3'"]),
}
CASES.update({f'quickstart_{r}': (['launch/quickstart.gin'], TINY + [f"regularizer='{r}'"])
              for r in ('none', 'gp', 'mixup', 'pugail', 'dropout', 'weight_decay', 'entropy')})
RESUME = ('hopper_sac_resumed', ['launch/hopper.gin'], HOPPER)


def checkpoint_every(steps):
  return f'RunConfig.checkpoint_interval={steps}'


def command(workdir, files, bindings, extra=()):
  return ([sys.executable, '-m', 'ailgin.commands.train', f'--workdir={workdir}', '--seed=0',
           '--noprogress', *extra] + [f'--gin_files={f}' for f in files]
          + [f'--gin_bindings={b}' for b in bindings])


def start(checkout, workdir, files, bindings, extra=()):
  env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
  return subprocess.Popen(command(workdir, files, bindings, extra), cwd=checkout, env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def finish(proc, workdir):
  _, err = proc.communicate()
  if proc.returncode != 0:
    sys.exit(f'{workdir}: exit code {proc.returncode}: {err.strip().splitlines()[-1:]}')


def outputs(workdir):
  rows = lambda name: [json.loads(line) for line in open(os.path.join(workdir, name))]
  train = [{k: v for k, v in r.items() if k != 'steps_per_sec'} for r in rows('train.jsonl')]
  with open(os.path.join(workdir, 'result.json')) as f:
    return {'train.jsonl': train, 'eval.jsonl': rows('eval.jsonl'), 'result.json': json.load(f)}


def older_checkpoint(workdir):
  """Whether the checkpoint in ``workdir`` is of a version before this checkout's."""
  with np.load(os.path.join(workdir, checkpoints.CHECKPOINT), allow_pickle=False) as f:
    version = json.loads(f['__meta__'].tobytes())['version']
  return version < checkpoints.CHECKPOINT_VERSION


def differences(a, b):
  return [name for name in a if a[name] != b[name]]


def main(argv):
  del argv
  if os.path.exists(FLAGS.out):
    subprocess.run(['rm', '-rf', FLAGS.out], check=True)
  unknown = set(FLAGS.cases or ()) - set(CASES) - {RESUME[0]}
  if unknown:
    sys.exit(f'--cases: no case {sorted(unknown)}; cases: {", ".join(list(CASES) + [RESUME[0]])}')
  names = [n for n in FLAGS.cases or CASES if n in CASES]
  failed = False
  for name in names:
    files, bindings = CASES[name]
    dirs = {side: os.path.join(FLAGS.out, side, name) for side in ('baseline', 'this')}
    procs = {side: start(checkout, dirs[side], files, bindings)
             for side, checkout in (('baseline', FLAGS.baseline), ('this', ROOT))}
    for side, proc in procs.items():
      finish(proc, dirs[side])
    diff = differences(outputs(dirs['baseline']), outputs(dirs['this']))
    failed |= bool(diff)
    print(f'{name}: {"differs in " + ", ".join(diff) if diff else "identical"}', flush=True)
  if FLAGS.cases is None or RESUME[0] in FLAGS.cases:
    name, files, bindings = RESUME
    killed, whole = (os.path.join(FLAGS.out, side, name) for side in ('baseline', 'this'))
    this = bindings + [checkpoint_every(500)]
    uninterrupted = start(ROOT, whole, files, this)
    proc = start(FLAGS.baseline, killed, files, bindings + [checkpoint_every(500)])
    while not os.path.exists(os.path.join(killed, 'checkpoint.npz')) and proc.poll() is None:
      time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    older = older_checkpoint(killed)
    finish(start(ROOT, killed, files, this, [checkpoints.TRUST_FLAG] * older), killed)
    finish(uninterrupted, whole)
    diff = differences(outputs(killed), outputs(whole))
    failed |= bool(diff)
    how = f', an older checkpoint version, with {checkpoints.TRUST_FLAG}' if older else ''
    print(f'{name} (the baseline killed after its first checkpoint, resumed by this checkout'
          f'{how}): {"differs in " + ", ".join(diff) if diff else "identical"}')
  return 1 if failed else 0


if __name__ == '__main__':
  app.run(lambda argv: sys.exit(main(argv)))
