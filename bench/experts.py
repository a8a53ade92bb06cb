"""The experts' evaluation curves: bench/results/experts.json and bench/results/experts.png.

  python bench/experts.py --runs=/work/runs/experts/walker2d              # still training
  python bench/experts.py --runs=/work/runs/experts/walker2d --shipped    # its demos shipped
  python bench/experts.py --runs=/work/runs/experts/ant --superseded      # stopped for new settings
  python bench/experts.py --runs=RUN --superseded --note="C17 = 3e-4, before the launch file's 1e-3"
  python bench/experts.py --figure_only

For each expert run directory (an ``ailgin-expert`` workdir) it records, under the run's task
(as the task's entry with ``--shipped``, the expert of the shipped demonstrations; otherwise as
the entry's ``in_training``, beside the shipped expert's; with ``--superseded``, in the entry's
``superseded`` list: a run stopped for other settings, kept as the reason for them), its C8
algorithm and command (``command.txt``), every evaluation of its ``eval.csv`` as [env steps,
mean, std] (the mode policy over the run's ``eval_episodes``), the issue-13 target and, where
``ailgin-demos --pick_snapshot`` has chosen one, the shipped snapshot and its 50-episode score
(``policies/selection.json``), and ``--note`` where given. Tasks not named keep their entries.
Then it draws every curve in the file, one panel per task, its target dashed.
"""
import csv
import json
import os
import sys

from absl import app
from absl import flags

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from ailgin.run import runio  # pylint: disable=wrong-import-position

flags.DEFINE_list('runs', [], 'Expert run directories to record.')
flags.DEFINE_string('results', os.path.join(ROOT, 'bench', 'results'), 'Where results go.')
flags.DEFINE_boolean('shipped', False, 'The runs are the experts of the shipped demonstrations.')
flags.DEFINE_boolean('superseded', False, 'The runs were stopped in favour of other settings.')
flags.DEFINE_boolean('figure_only', False, 'Only redraw the figure.')
flags.DEFINE_string('note', None, 'Stored with each run recorded: what its command no longer says '
                    '(settings of its launch file that have changed since).')
FLAGS = flags.FLAGS

# Issue 13's required mean returns (50 episodes of the mode policy).
TARGETS = {'Hopper-v5': 2798.0, 'HalfCheetah-v5': 7900.0, 'Walker2d-v5': 3700.0,
           'Ant-v5': 5000.0, 'Humanoid-v5': 5500.0}


def task_of(run):
  with open(os.path.join(run, 'config.gin')) as f:
    for line in f:
      if line.startswith('task = '):
        return line.split('=', 1)[1].strip().strip("'\"")
  raise ValueError(f'{run}/config.gin binds no task: not an expert run directory.')


def algorithm_of(run):
  """The run's C8, from the choice record every run writes."""
  with open(os.path.join(run, 'choices.json')) as f:
    return json.load(f)['C8']['value']


def entry(run):
  with open(os.path.join(run, 'command.txt')) as f:
    command = f.read().strip()
  with open(os.path.join(run, 'eval.csv')) as f:
    curve = [[int(r['step']), round(float(r['return']), 1), round(float(r['return_std']), 1)]
             for r in csv.DictReader(f)]
  out = {'algorithm': algorithm_of(run), 'command': command,
         'evaluations': 'mode policy, the run\'s eval_episodes each',
         'curve': curve, 'source': f'{run}/eval.csv'}
  selection = os.path.join(run, 'policies', 'selection.json')
  if os.path.exists(selection):
    with open(selection) as f:
      chosen = json.load(f)
    best = next(c for c in chosen['candidates'] if c['snapshot'] == chosen['chosen'])
    out['shipped'] = {'env_steps': best['env_steps'], 'mean': best['mean'], 'std': best['std'],
                      'episodes': best['episodes'], 'selection': chosen['command']}
  return out


def same_run(a, b):
  """Whether two records are one run (at any path: a portable copy is the run it copies): the
  same command and the same evaluations as far as both go. Two runs of one command, made before
  and after its launch file changed, differ in their first evaluation."""
  n = min(len(a['curve']), len(b['curve']))
  return a['command'] == b['command'] and n > 0 and a['curve'][:n] == b['curve'][:n]


def labelled_runs(task_entry):
  """(label, run) of the task's shipped expert, its run in training and its superseded runs."""
  runs = [('shipped', task_entry)] if 'curve' in task_entry else []
  if 'in_training' in task_entry:
    runs.append(('in training', task_entry['in_training']))
  return runs + [('superseded', run) for run in task_entry.get('superseded', [])]


def figure(results, path):
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  tasks = sorted(results)
  fig, axes = plt.subplots(1, len(tasks), figsize=(3.2 * len(tasks), 2.8), squeeze=False)
  for ax, task in zip(axes[0], tasks):
    for label, run in labelled_runs(results[task]):
      steps, mean, std = zip(*run['curve'])
      x = [s / 1000 for s in steps]
      ax.plot(x, mean, marker='.', linestyle=':' if label == 'superseded' else '-',
              label=f'{label} ({run.get("algorithm", "sac").upper()})')
      ax.fill_between(x, [m - s for m, s in zip(mean, std)], [m + s for m, s in zip(mean, std)],
                      alpha=0.2)
    ax.legend(fontsize=6)
    if task in TARGETS:
      ax.axhline(TARGETS[task], color='k', linestyle='--', linewidth=0.8)
    ax.set_title(task, fontsize=8)
    ax.set_xlabel('env steps (thousands)', fontsize=7)
  axes[0][0].set_ylabel('return (mode policy)', fontsize=8)
  fig.tight_layout()
  tmp = path + '.tmp.png'
  fig.savefig(tmp, dpi=110)
  plt.close(fig)
  os.replace(tmp, path)


def main(argv):
  del argv
  path = os.path.join(FLAGS.results, 'experts.json')
  results = json.load(open(path)) if os.path.exists(path) else {}
  if not FLAGS.figure_only:
    for run in FLAGS.runs:
      record, task = entry(run), task_of(run)
      if FLAGS.note:
        record['note'] = FLAGS.note
      task_entry = results.setdefault(task, {})
      if FLAGS.shipped:  # Replaces the task's entry, its superseded runs kept.
        results[task] = {**record, 'target': TARGETS.get(task),
                         'superseded': task_entry.get('superseded', [])}
      else:  # A run moves between in_training and superseded (resumed, or stopped).
        if 'in_training' in task_entry and same_run(task_entry['in_training'], record):
          del task_entry['in_training']
        task_entry['superseded'] = [r for r in task_entry.get('superseded', [])
                                    if not same_run(r, record)]
        if FLAGS.superseded:
          task_entry['superseded'].append(record)
        else:
          task_entry['in_training'] = record
    runio.write_json(path, results)
  figure(results, os.path.join(FLAGS.results, 'experts.png'))
  for task, r in sorted(results.items()):
    for label, run in labelled_runs(r):
      last = run['curve'][-1]
      print(f'{task} ({label}, {run.get("algorithm", "sac")}): last evaluation {last[1]:.0f} '
            f'+- {last[2]:.0f} at {last[0]} env steps')


if __name__ == '__main__':
  app.run(main)
