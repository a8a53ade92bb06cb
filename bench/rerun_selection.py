"""The configurations to rerun longer: per task, six spread evenly over a sweep's ranking.

  python3 bench/rerun_selection.py --results=bench/results/study/main_gym/results.csv \
      --tasks=hopper,half_cheetah

Ranks each task's configurations by their mean ``--score`` over seeds (best first, ties by
configuration id) and keeps those at ranks round(i (n - 1) / (k - 1)), i = 0 .. k - 1: the best,
the worst and k - 2 evenly between, so that a longer rerun measures how well the whole ranking,
not only its top, predicts the longer runs. Prints the sweep file's [configs] table.
"""
import sys

from absl import app
from absl import flags
import pandas as pd

flags.DEFINE_string('results', None, 'The results table (ailgin-sweep --export).', required=True)
flags.DEFINE_list('tasks', None, 'The tasks to select on.', required=True)
flags.DEFINE_integer('per_task', 6, 'Configurations per task.', lower_bound=2)
flags.DEFINE_string('score', 'avg', 'The score the ranking reads.')
FLAGS = flags.FLAGS


def spread_over_ranking(results: pd.DataFrame, task: str, k: int, score: str) -> list:
  """The configuration ids at k evenly spread ranks of ``task``'s ranking by mean ``score``."""
  done = results[(results['task'] == task) & (results['status'] == 'done')]
  means = done.groupby('config_id')[score].mean().reset_index()
  ranking = means.sort_values([score, 'config_id'], ascending=[False, True])['config_id'].tolist()
  if len(ranking) < k:
    raise ValueError(f'{task}: {len(ranking)} configurations, fewer than {k}')
  return [int(ranking[round(i * (len(ranking) - 1) / (k - 1))]) for i in range(k)]


def main(argv):
  del argv
  results = pd.read_csv(FLAGS.results)
  print('[configs]')
  for task in FLAGS.tasks:
    print(f'{task} = {spread_over_ranking(results, task, FLAGS.per_task, FLAGS.score)}')


if __name__ == '__main__':
  sys.exit(app.run(main))
