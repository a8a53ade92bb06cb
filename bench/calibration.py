"""The claims' error rate on nulls, the stability of their verdicts, and their speed.

  taskset -c 1 python bench/calibration.py [--results=bench/results/study/main_gym/results.csv]
      [--claims=launch/claims/main_gym.toml] [--nulls=100] [--seeds=5] [--resamples=3000]
      [--min_runs=5] [--synthetic_configs=25334]

Prints, as JSON:
- ``seconds_real``: the calibrated claims of the results (ailgin.study.claims.evaluate) once;
- ``null``: the claims read on ``--nulls`` full nulls, the scores permuted within each task by
  configuration (configuration k takes configuration j's score on every task: every choice then
  does nothing, and a configuration's runs stay as correlated as they were), and the rate of
  verdicts a null must not give (FORBIDDEN: "agrees" on a difference or an order, "disagrees"
  on a sameness or an order; a "matters" claim's "disagrees" and a "same" one's "agrees" are
  right): over all verdicts read, per claim, and the share of nulls with any (Holm's correction
  holds that share, the file's familywise rate, at alpha);
- ``stability``: each claim's verdict on the real results over ``--seeds`` resampling seeds,
  the claims whose verdict changed, and those the table marks on_the_line;
- ``synthetic``: the seconds of the claims on tests/synthetic.py's table of the main design at
  ``--synthetic_configs`` configurations (25,334 x 10 tasks = 253,340 runs: the paper's scale);
  0 skips it.
"""
import json
import os
import platform
import sys
import time

from absl import app
from absl import flags
import numpy as np
import pandas as pd

_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [_REPO, os.path.join(_REPO, 'tests')]
# pylint: disable=wrong-import-position
from ailgin.study import analysis, claims, results, sweeps
from synthetic import synthetic_results  # tests/synthetic.py: a test fixture.

flags.DEFINE_string('results', 'bench/results/study/main_gym/results.csv', 'An export.')
flags.DEFINE_string('claims', 'launch/claims/main_gym.toml', 'The claims file read.')
flags.DEFINE_integer('nulls', 100, 'Full nulls (score permutations within task).')
flags.DEFINE_integer('seeds', 5, 'Resampling seeds of the stability check.')
flags.DEFINE_integer('resamples', 3000, 'Permutations and bootstrap samples per claim.')
flags.DEFINE_integer('min_runs', 5, 'As ailgin-analyze --min_runs.')
flags.DEFINE_integer('synthetic_configs', 25334, 'Configurations of the synthetic table (0: none).')
flags.DEFINE_string('conditions', '', 'What else the machine ran meanwhile (for the record).')
FLAGS = flags.FLAGS

# kind -> the verdicts a null (no choice does anything) must not give.
FORBIDDEN = {'better': ('agrees', 'disagrees'), 'best_in': ('agrees', 'disagrees'),
             'task_dependent': ('agrees', 'disagrees'), 'matters': ('agrees',),
             'same': ('disagrees',), 'small': ('disagrees',)}


def cpu_model():
  try:
    with open('/proc/cpuinfo') as f:
      return next(line.split(':', 1)[1].strip() for line in f if line.startswith('model name'))
  except (OSError, StopIteration):
    return platform.machine()


def read(runs, claims_file, seed, resamples, min_runs):
  prep = analysis.Prepared(runs, 'avg')
  configs = float(runs.groupby('task')['config_id'].nunique().mean())
  return claims.evaluate(claims_file, prep, configs, resamples, seed, min_runs)


def null_rates(runs, claims_file):
  rng = np.random.default_rng(12345)
  forbidden, read_, any_forbidden = {}, {}, 0
  scores = runs.pivot(index='config_id', columns='task', values='avg')
  for k in range(FLAGS.nulls):
    shuffled = scores.iloc[rng.permutation(len(scores))].set_axis(scores.index)
    null = runs.copy()
    null['avg'] = shuffled.stack().reindex(pd.MultiIndex.from_arrays(
        [null['config_id'], null['task']])).to_numpy()
    table = read(null.dropna(subset=['avg']), claims_file, k, FLAGS.resamples, FLAGS.min_runs)
    hit = False
    for row in table.itertuples():
      if row.verdict == claims.FEW:
        continue
      read_[row.id] = read_.get(row.id, 0) + 1
      bad = row.verdict in FORBIDDEN[row.kind]
      forbidden[row.id] = forbidden.get(row.id, 0) + bad
      hit |= bad
    any_forbidden += hit
  total = sum(read_.values())
  return {'nulls': FLAGS.nulls, 'verdicts_read': total,
          'forbidden_rate': sum(forbidden.values()) / max(total, 1),
          'familywise_rate': any_forbidden / FLAGS.nulls,
          'per_claim': {c: forbidden[c] / read_[c] for c in read_}}


def stability(runs, claims_file):
  tables = [read(runs, claims_file, s, FLAGS.resamples, FLAGS.min_runs)
            for s in range(FLAGS.seeds)]
  verdicts = {r.id: [t.loc[i, 'verdict'] for t in tables] for i, r in tables[0].iterrows()}
  return {'verdicts': verdicts,
          'changed': sorted(c for c, v in verdicts.items() if len(set(v)) > 1),
          'on_the_line': sorted(set(t.loc[i, 'id'] for t in tables for i in t.index
                                    if t.loc[i, 'on_the_line']))}


def synthetic(claims_file):
  sweep = sweeps.load('launch/sweeps/main.toml')
  df = synthetic_results(sweep, FLAGS.synthetic_configs, {'regularizer': {'spectral_norm': 0.3}},
                         failed_fraction=0.01)
  runs, _ = analysis.select_runs(results.clean(df), 'avg')
  start = time.time()
  table = read(runs, claims_file, 0, FLAGS.resamples, FLAGS.min_runs)
  return {'runs': len(runs), 'seconds': round(time.time() - start, 1),
          'verdicts': dict(zip(table['id'], table['verdict']))}


def main(argv):
  claims_file = claims.load(FLAGS.claims)
  runs, _ = analysis.select_runs(results.read_results([FLAGS.results], False), 'avg')
  start = time.time()
  real = read(runs, claims_file, 0, FLAGS.resamples, FLAGS.min_runs)
  out = {'command': 'taskset -c 1 python bench/calibration.py ' + ' '.join(argv[1:]),
         'machine': f'{cpu_model()}, {os.cpu_count()} cores' + (
             f'; {FLAGS.conditions}' if FLAGS.conditions else ''),
         'date': time.strftime('%Y-%m-%d'),
         'results': FLAGS.results, 'claims': FLAGS.claims, 'runs': len(runs),
         'resamples': FLAGS.resamples, 'alpha': claims_file.alpha,
         'seconds_real': round(time.time() - start, 2),
         'real': dict(zip(real['id'], real['verdict']))}
  if FLAGS.nulls:
    out['null'] = null_rates(runs, claims_file)
  if FLAGS.seeds:
    out['stability'] = stability(runs, claims_file)
  if FLAGS.synthetic_configs:
    out['synthetic'] = synthetic(claims_file)
  print(json.dumps(out, indent=1))


if __name__ == '__main__':
  app.run(main)
