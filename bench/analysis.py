"""Time of ailgin-analyze on a synthetic table of the paper's scale.

  python bench/analysis.py [--sweep=launch/sweeps/main.toml] [--num_configs=25334] [--nofigures]

The table is ``analysis.synthetic_results`` of the sweep: its configurations (the main design
has 25,334, each on its 10 tasks: 253,340 runs, as the paper's main experiment) with a planted
effect. Prints the time of every stage of the analysis and in total (table generation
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

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# ailgin.analyze also defines --figures (time the figures and the report too).
from ailgin import analysis, analyze, report, sweeps  # pylint: disable=wrong-import-position

flags.DEFINE_string('sweep', 'launch/sweeps/main.toml', 'Sweep whose design the table follows.')
flags.DEFINE_integer('num_configs', 25334, 'Configurations (each run on every task).')
FLAGS = flags.FLAGS


def main(argv):
  del argv
  sweep = sweeps.load(FLAGS.sweep)
  t0 = time.time()
  df = analysis.synthetic_results(sweep, FLAGS.num_configs,
                                  {'regularizer': {'spectral_norm': 0.3}}, failed_fraction=0.01)
  generation = time.time() - t0
  stages = {}

  def timed(name, fn, *args, **kwargs):
    t = time.time()
    out = fn(*args, **kwargs)
    stages[name] = round(time.time() - t, 2)
    return out

  start = time.time()
  runs, _ = timed('select', analysis.select_runs, analysis.clean(df))
  prep = timed('prepare', analysis.Prepared, runs, 'avg')
  tables = {'percentiles': timed('conditional_percentile', analysis.conditional_percentile, prep)}
  tables['top5'] = timed('top_ratio', analysis.top_ratio, prep)
  tables['quantiles'] = timed('quantile_table', analysis.quantile_table, runs)
  tables['importance'] = analysis.importance(tables['percentiles'])
  strongest = timed('strongest_interactions', analysis.strongest_interactions, prep, 3)
  pairs = [('regularizer', 'gail_discriminator_learning_rate')] + list(
      zip(strongest['choice_a'], strongest['choice_b']))
  tables['interactions'] = timed('interaction', lambda: analysis.pd.concat(
      [analysis.interaction(prep, a, b) for a, b in pairs]))
  tables['iqm'] = timed('iqm', analysis.iqm, prep)
  tables['budget'] = timed('expected_best', analysis.expected_best, prep)
  if FLAGS.figures:
    with tempfile.TemporaryDirectory() as out:
      curves = analysis.top_configurations(runs)
      summary = {'counts': analysis.select_runs(df)[1], 'score': 'avg', 'num_halves': 20,
                 'min_runs': 20, 'strongest_interactions': strongest.to_dict('records')}
      timed('figures_and_report', report.write, out, prep, tables, pairs, curves, summary,
            analyze.Progress())
  print(json.dumps({'sweep': FLAGS.sweep, 'configs': FLAGS.num_configs, 'runs': len(df),
                    'choices': len(prep.choices), 'tasks': len(prep.tasks),
                    'table_generation_s': round(generation, 1),
                    'analysis_s': round(time.time() - start, 1), 'stages_s': stages}, indent=1))


if __name__ == '__main__':
  app.run(main)
