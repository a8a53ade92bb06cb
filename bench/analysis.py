"""Time of ailgin-analyze on a synthetic table of the paper's scale.

  python bench/analysis.py [--sweep=launch/sweeps/main.toml] [--num_configs=25334] [--nofigures]

The table is ``synthetic_results`` (tests/synthetic.py) of the sweep: its configurations (the
main design has 25,334, each on its 10 tasks: 253,340 runs, as the paper's main experiment) with
a planted effect. Prints the time of every stage of the analysis and in total (table generation
excluded), with the default settings of ailgin-analyze (20 halves, 1,000 bootstrap samples, the
3 strongest interactions plus regularizer x discriminator learning rate), as JSON.
"""
import json
import os
import sys
import tempfile
import time

from absl import app
from absl import flags

_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [_REPO, os.path.join(_REPO, 'tests')]
# ailgin.commands.analyze also defines --figures (time the figures and the report too).
from ailgin.commands import analyze  # pylint: disable=wrong-import-position
from ailgin.study import pipeline, sweeps
from synthetic import synthetic_results  # tests/synthetic.py: a test fixture.

flags.DEFINE_string('sweep', 'launch/sweeps/main.toml', 'Sweep whose design the table follows.')
flags.DEFINE_integer('num_configs', 25334, 'Configurations (each run on every task).')
FLAGS = flags.FLAGS


def main(argv):
  del argv
  sweep = sweeps.load(FLAGS.sweep)
  t0 = time.time()
  df = synthetic_results(sweep, FLAGS.num_configs, {'regularizer': {'spectral_norm': 0.3}},
                         failed_fraction=0.01)
  generation = time.time() - t0
  with tempfile.TemporaryDirectory() as out:
    start = time.time()
    options = pipeline.Options(pairs=[('regularizer', 'gail_discriminator_learning_rate')],
                               figures=FLAGS.figures)
    _, summary = pipeline.run(df, out, options, analyze.Progress())
    total = time.time() - start
  print(json.dumps({'sweep': FLAGS.sweep, 'configs': FLAGS.num_configs, 'runs': len(df),
                    'choices': len(summary['choices']), 'tasks': len(summary['tasks']),
                    'table_generation_s': round(generation, 1), 'analysis_s': round(total, 1),
                    'stages_s': summary['stage_seconds']}, indent=1))

if __name__ == '__main__':
  app.run(main)
