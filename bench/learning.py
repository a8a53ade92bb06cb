"""Learning checks on the paper's tasks: the best configuration (App. D) from the shipped demos.

  taskset -c 0 python bench/learning.py --task=hopper --seeds=0,1,2 --num_env_steps=100000
  taskset -c 1 python bench/learning.py --task=hopper --algorithm=td3 --num_env_steps=300000
  taskset -c 1 python bench/learning.py --task=hopper --algorithm=ppo --num_env_steps=2000000
  python bench/learning.py --figure_only

Each seed is one ``ailgin-train`` run of ``launch/<task>.gin`` (with ``direct_rl_algorithm`` bound
when ``--algorithm`` is TD3 or D4PG; for PPO with ``gin/rl/ppo.gin`` added) in
``--workdir/<name>/seed<k>``; re-running the same command resumes every unfinished run from its
checkpoint. After every run, and once more at the end, it writes
``bench/results/learning-<name>.json`` (``<name>`` is the task, plus the algorithm when not SAC):
the command, and per seed every evaluation (env steps, raw and normalized return), its C55 and the
training curve (mean episode length and the rewards of ordinary transitions and of the absorbing
self-loop, every ``--curve_every`` env steps), and redraws ``bench/results/learning.png`` from every
``learning-*.json`` there. A check passes when some evaluation of every seed reaches ``--target``
(normalized with ``ailgin/data/scores.json``), finished or not; ``--record_only`` writes the
file from the runs as they stand, e.g. for a run stopped at a session's end.
"""
import glob
import json
import os
import subprocess
import sys

from absl import app
from absl import flags

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from ailgin.run import runio  # pylint: disable=wrong-import-position

flags.DEFINE_string('task', 'hopper', 'Task launch file: launch/<task>.gin.')
flags.DEFINE_enum('algorithm', 'sac', ['sac', 'td3', 'd4pg', 'ppo'], 'C8, the RL algorithm '
                  '(ppo: with gin/rl/ppo.gin).')
flags.DEFINE_list('seeds', ['0'], 'Seeds, one run each, in order.')
flags.DEFINE_integer('num_env_steps', 100000, 'Env steps of each run.')
flags.DEFINE_integer('num_evaluations', 10, 'Evaluations of each run, evenly spaced.')
flags.DEFINE_integer('eval_episodes', 10, 'Episodes of each evaluation.')
flags.DEFINE_float('target', 0.8, 'Normalized return that some evaluation of each seed must reach.')
flags.DEFINE_integer('curve_every', 5000, 'Env steps between the points of the training curve.')
flags.DEFINE_string('workdir', 'runs/learning', 'Where the runs live (checkpoints, logs).')
flags.DEFINE_string('results', os.path.join(ROOT, 'bench', 'results'), 'Where results go.')
flags.DEFINE_boolean('figure_only', False, 'Only redraw the figure from the results files.')
flags.DEFINE_boolean('record_only', False, 'Write the results file from the runs as they stand '
                     '(a run stopped before num_env_steps included), without training.')
FLAGS = flags.FLAGS

CURVE_KEYS = ('mean_episode_length', 'mean_episode_return', 'reward_ordinary', 'reward_absorbing',
              'disc_expert_logit', 'disc_policy_logit')


def check_name():
  return FLAGS.task if FLAGS.algorithm == 'sac' else f'{FLAGS.task}-{FLAGS.algorithm}'


def train_command(seed, workdir):
  bindings = [f'num_env_steps={FLAGS.num_env_steps}',
              f'num_evaluations={FLAGS.num_evaluations}', f'eval_episodes={FLAGS.eval_episodes}']
  files = [f'launch/{FLAGS.task}.gin'] + (['rl/ppo.gin'] if FLAGS.algorithm == 'ppo' else [])
  if FLAGS.algorithm in ('td3', 'd4pg'):
    bindings.append(f"direct_rl_algorithm='{FLAGS.algorithm}'")
  return ([sys.executable, '-m', 'ailgin.commands.train']
          + [f'--gin_files={f}' for f in files] + [f'--gin_bindings={b}' for b in bindings]
          + [f'--workdir={workdir}', f'--seed={seed}', '--noprogress'])


def read_rows(path):
  if not os.path.exists(path):
    return []
  with open(path) as f:
    return [json.loads(line) for line in f if line.strip()]


def curve(train_rows):
  """Every ``curve_every`` env steps: the row's step and the failure signs it logged."""
  points, next_step = [], FLAGS.curve_every
  for row in train_rows:
    if row['step'] >= next_step:
      points.append({'step': row['step'], **{k: row.get(k) for k in CURVE_KEYS}})
      next_step += FLAGS.curve_every
  return points


def run_record(seed, workdir):
  evals = read_rows(os.path.join(workdir, 'eval.jsonl'))
  train_rows = read_rows(os.path.join(workdir, 'train.jsonl'))
  norm = [e['normalized_return'] for e in evals]
  with open(os.path.join(workdir, 'choices.json')) as f:
    choices = json.load(f)
  return {'seed': seed, 'workdir': workdir,
          'command': ' '.join(['ailgin-train'] + train_command(seed, workdir)[3:]),
          # The task's C55 comes from its gin/env fragment, which may change after the run.
          'obs_normalization': choices['C55']['value'],
          'env_steps': [e['step'] for e in evals], 'evals': [e['return'] for e in evals],
          'normalized_evals': norm, 'finished': len(evals) == FLAGS.num_evaluations,
          'env_steps_done': train_rows[-1]['step'] if train_rows else 0,
          # Mean length of the training episodes since the evaluation before.
          'train_episode_lengths': [e.get('train_episode_length') for e in evals],
          'reached_target': any(v is not None and v >= FLAGS.target for v in norm),
          'train_curve': curve(train_rows)}


def write_results(runs):
  record = {
      'check': check_name(), 'task': FLAGS.task, 'algorithm': FLAGS.algorithm,
      'command': 'python bench/learning.py ' + ' '.join(a for a in sys.argv[1:]
                                                        if a != '--record_only'),
      'target': f'an evaluation >= {FLAGS.target} normalized by {FLAGS.num_env_steps} env steps, '
                'every seed',
      'num_env_steps': FLAGS.num_env_steps, 'eval_episodes': FLAGS.eval_episodes,
      # The target is an evaluation by num_env_steps: a run stopped after reaching it passes.
      'passed': bool(runs) and all(r['reached_target'] for r in runs)
                and len(runs) == len(FLAGS.seeds),
      'runs': runs}
  runio.write_json(os.path.join(FLAGS.results, f'learning-{check_name()}.json'), record)
  draw_figure()


def draw_figure():
  """One panel per results file: normalized evaluations of every seed against env steps."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  import matplotlib.ticker  # pylint: disable=import-outside-toplevel
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  paths = sorted(glob.glob(os.path.join(FLAGS.results, 'learning-*.json')))
  paths = [p for p in paths if not p.endswith('learning-checks.json')]
  if not paths:
    return
  cols = min(3, len(paths))
  rows = -(-len(paths) // cols)
  fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
  for ax in axes.flat[len(paths):]:
    ax.set_visible(False)
  for ax, path in zip(axes.flat, paths):
    with open(path) as f:
      record = json.load(f)
    for run in record['runs']:
      norm = [v if v is not None else float('nan') for v in run['normalized_evals']]
      ax.plot(run['env_steps'], norm, marker='o', ms=3, label=f'seed {run["seed"]}')
    ax.axhline(1.0, color='gray', lw=0.8, ls='--')
    bottom, top = ax.get_ylim()  # the same scale from 0 (random) to 1 (expert) on every panel
    ax.set_ylim(min(bottom, -0.05), max(top, 1.1))
    ax.set_title(f'{record["check"]} ({record["algorithm"].upper()})')
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(
        lambda x, _: f'{x / 1e6:g}M' if abs(x) >= 1e6 else f'{x / 1e3:.0f}k'))
    ax.set_xlabel('env steps')
    ax.set_ylabel('normalized return')
    ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(os.path.join(FLAGS.results, 'learning.png'), dpi=100)
  plt.close(fig)


def main(argv):
  del argv
  if FLAGS.figure_only:
    draw_figure()
    return
  runs = []
  for seed in FLAGS.seeds:
    workdir = os.path.abspath(os.path.join(FLAGS.workdir, check_name(), f'seed{seed}'))
    print(f'seed {seed}: {workdir}', flush=True)
    if FLAGS.record_only and not os.path.exists(os.path.join(workdir, 'choices.json')):
      sys.exit(f'--record_only: seed {seed} has no run in {workdir}')
    proc = None if FLAGS.record_only else subprocess.run(train_command(seed, workdir), cwd=ROOT,
                                                         check=False)
    runs.append(run_record(int(seed), workdir))
    write_results(runs)
    if proc is not None and proc.returncode != 0:
      sys.exit(f'the run of seed {seed} failed (exit {proc.returncode}); see {workdir}')
  print(json.dumps([{k: r[k] for k in ('seed', 'normalized_evals', 'reached_target')}
                    for r in runs]))


if __name__ == '__main__':
  app.run(main)
