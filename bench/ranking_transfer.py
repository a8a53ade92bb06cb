"""How well short runs rank configurations for longer ones (aggregates.ranking_transfer).

  ailgin-sweep --workdir=/work/sweeps/main_gym --export=/tmp/short.csv
  ailgin-sweep --workdir=/work/sweeps/main_gym_500k --export=/tmp/long.csv
  python3 bench/ranking_transfer.py --short=/tmp/short.csv --long=/tmp/long.csv

Prints per task and pair of scores (the short runs' area against the long runs' area and final
score) Spearman's rho over the configurations both hold, with its 95% interval and its one-sided
permutation p-value.
"""
import sys

from absl import app
from absl import flags

from ailgin.study import aggregates, results

flags.DEFINE_string('short', None, 'The short runs\' results table.', required=True)
flags.DEFINE_string('long', None, 'The long reruns\' results table.', required=True)
FLAGS = flags.FLAGS


def main(argv):
  del argv
  table = aggregates.ranking_transfer(results.read_results(FLAGS.short),
                                      results.read_results(FLAGS.long))
  print(table.to_string(index=False, float_format=lambda v: f'{v:.3f}'))


if __name__ == '__main__':
  sys.exit(app.run(main))
