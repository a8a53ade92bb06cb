import csv
import json
import os

import pandas as pd

from ailgin import analysis, analyze, config, sweep_runner, sweeps

SMOKE = os.path.join(config.REPO_ROOT, 'launch', 'sweeps', 'smoke.toml')


def _done_lines(workdir):
  counts = {}
  for rid in os.listdir(os.path.join(workdir, 'runs')):
    with open(os.path.join(workdir, 'runs', rid, 'log.txt')) as f:
      counts[rid] = sum(line.startswith('done: ') for line in f)
  return counts


def test_interrupted_sweep_finishes_every_run_exactly_once_and_exports(tmp_path):
  sweep = sweeps.load(SMOKE)
  workdir = str(tmp_path / 'sweep')
  # A driver stopped after its first run: re-running the command finishes the rest.
  rows = sweep_runner.run_sweep(sweep, workdir, workers=1, max_runs=1)
  assert [r['status'] for r in rows] == ['done']
  rows = sweep_runner.run_sweep(sweep, workdir, workers=2)
  assert [r['status'] for r in rows] == ['done'] * 3
  assert _done_lines(workdir) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}
  rows = sweep_runner.run_sweep(sweep, workdir, workers=2)  # Nothing left to run.
  assert _done_lines(workdir) == {sweep_runner.run_id(k, 'quickstart', 0): 1 for k in range(3)}

  out = tmp_path / 'results.csv'
  sweep_runner.export(rows, str(out))
  table = list(csv.DictReader(open(out)))
  assert len(table) == 3 and {'run_id', 'config_id', 'task', 'seed', 'eval_0', 'norm_eval_0',
                              'avg', 'final', 'status'} <= set(table[0])
  for row, k in zip(table, range(3)):
    sampled = sweeps.sample(sweep, k)
    assert row['direct_rl_algorithm'] == sampled['direct_rl_algorithm']
    assert (row['sac_learning_rate'] != '') == ('sac_learning_rate' in sampled)
    choices = json.load(open(os.path.join(workdir, 'runs', row['run_id'], 'choices.json')))
    assert choices['C8']['value'] == sampled['direct_rl_algorithm']
  sweep_runner.export(rows, str(tmp_path / 'results.parquet'))
  parquet = analysis.read_results(str(tmp_path / 'results.parquet'))
  pd.testing.assert_frame_equal(parquet, analysis.read_results(str(out)))
  # The export is the analysis input: the tables come out of it without figures.
  tables, summary = analyze.analyze(str(out), str(tmp_path / 'analysis'), num_halves=2,
                                    bootstrap_reps=10, figures=False)
  assert summary['counts']['analysed'] == 3 and summary['tasks'] == ['quickstart']
  assert set(tables['percentiles']['choice']) == set(analysis.choice_columns(parquet))


def test_a_failing_run_is_recorded_and_does_not_stop_the_sweep(tmp_path):
  path = tmp_path / 'mixed.toml'
  path.write_text(open(SMOKE).read().replace('tasks = ["quickstart"]',
                                             'tasks = ["quickstart", "hopper"]')
                  .replace('num_configs = 3', 'num_configs = 1'))
  rows = sweep_runner.run_sweep(sweeps.load(str(path)), str(tmp_path / 'sweep'), workers=2)
  status = {r['task']: r for r in rows}
  assert status['quickstart']['status'] == 'done'
  assert status['hopper']['status'] == 'failed'
  assert 'Hopper-v5.h5' in status['hopper']['error']
  assert sweep_runner.summary(rows) == 'done: 1, failed: 1'
