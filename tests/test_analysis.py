"""The analysis library and ailgin-analyze: hand-computed statistics on small tables."""
import dataclasses
import math
import os
import subprocess
import sys

import matplotlib.image
import numpy as np
import pandas as pd
import pytest
import scipy.stats

from ailgin import config
from ailgin.study import (aggregates, analysis, claims, curves, figures, interactions, pipeline,
                          results, stages, sweeps)

import synthetic  # tests/synthetic.py: results tables with planted effects (bench/ uses them too).


def table(rows, choices):
  """rows: (task, score, {choice: value}); returns an export-like DataFrame."""
  out = []
  for i, (task, score, values) in enumerate(rows):
    out.append({'run_id': f'r{i}', 'config_id': i, 'task': task, 'seed': 0,
                **{c: values.get(c, '') for c in choices}, 'avg': score, 'final': score,
                'status': 'done'})
  return results.clean(pd.DataFrame(out))


def prepared(rows, choices):
  return analysis.Prepared(analysis.select_runs(table(rows, choices))[0], 'avg')


def test_grouped_quantiles_interpolate_linearly_per_value():
  scores = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
  codes = np.array([0, 1, 0, 1, -1])
  q, n = analysis.grouped_quantiles(scores, codes, 3, 0.95)
  # Value 0: [0, 2] -> 0 + 0.95 * 2 = 1.9; value 1: [1, 3] -> 2.9; value 2: no run.
  np.testing.assert_allclose(q[:2], [1.9, 2.9])
  assert math.isnan(q[2]) and list(n) == [2, 2, 0]
  assert analysis.interpolated_quantile(np.array([0.0, 2.0, 4.0]), 0.95) == pytest.approx(3.8)


def test_conditional_percentile_uses_active_runs_and_averages_groups():
  rows = ([('hopper', s, {'algo': 'sac', 'lr': '0.1'}) for s in (0.0, 1.0)]
          + [('hopper', s, {'algo': 'ppo'}) for s in (5.0, 5.0)]  # lr inactive under ppo.
          + [('ant', s, {'algo': 'sac', 'lr': '0.1'}) for s in (2.0, 4.0)]
          + [('ant', 3.0, {'algo': 'ppo'})])
  prep = prepared(rows, ['algo', 'lr'])
  p = analysis.conditional_percentile(prep, num_halves=4, min_runs=2).set_index(
      ['choice', 'value', 'group'])
  assert p.loc[('lr', '0.1', 'hopper'), 'p95_all'] == pytest.approx(0.95)
  assert p.loc[('lr', '0.1', 'ant'), 'p95_all'] == pytest.approx(3.9)
  # Groups average the per-task percentiles: (0.95 + 3.9) / 2.
  assert p.loc[('lr', '0.1', 'Gym'), 'p95_all'] == pytest.approx(2.425)
  assert p.loc[('lr', '0.1', 'all'), 'n_runs'] == 4
  assert p.loc[('algo', 'ppo', 'ant'), 'few_runs']
  assert not p.loc[('algo', 'ppo', 'hopper'), 'few_runs']
  assert set(p.reset_index()['group']) == {'all', 'Gym', 'ant', 'hopper'}


def test_halves_are_half_of_each_task_and_match_a_brute_force():
  rng = np.random.default_rng(3)
  rows = [(t, float(rng.random()), {'c': str(rng.integers(3))}) for t in ('hopper', 'ant')
          for _ in range(11)]
  prep = prepared(rows, ['c'])
  p = analysis.conditional_percentile(prep, num_halves=5, seed=7).set_index(['value', 'group'])
  masks = analysis.halves(prep, 5, 7)
  for t in prep.tasks:
    assert all(m.sum() == 5 for m in masks[t])
    for v, label in enumerate(prep.values[0]):
      per_half = []
      for m in masks[t]:
        s = prep.scores[t][m][prep.column(t, 0)[m] == v]
        per_half.append(np.percentile(s, 95) if len(s) else np.nan)
      assert p.loc[(label, t), 'p95_mean'] == pytest.approx(np.nanmean(per_half))
      single = (prep.column(t, 0) == v).sum() == 1  # No spread over halves (the next test).
      assert p.loc[(label, t), 'p95_std'] == pytest.approx(
          np.nan if single else np.nanstd(per_half), nan_ok=True)


def test_a_single_run_of_a_value_on_a_task_has_no_spread_there_nor_in_its_groups():
  rows = ([('hopper', s, {'c': 'a'}) for s in (0.1, 0.5, 0.9)] + [('hopper', 0.7, {'c': 'b'})]
          + [('ant', s, {'c': c}) for s, c in ((0.2, 'a'), (0.6, 'a'), (0.3, 'b'), (0.8, 'b'))])
  p = analysis.conditional_percentile(prepared(rows, ['c']), num_halves=8).set_index(
      ['value', 'group'])
  # b's one hopper run is in some halves (0.7) and not in others (nan): nanstd would say 0.
  for g in ('hopper', 'Gym', 'all'):
    assert math.isnan(p.loc[('b', g), 'p95_std'])
    assert p.loc[('a', g), 'p95_std'] > 0
  assert p.loc[('b', 'ant'), 'p95_std'] > 0
  assert p.loc[('b', 'hopper'), 'p95_mean'] == pytest.approx(0.7)


def test_a_value_set_that_differs_between_parents_counts_only_its_runs():
  rows = ([('hopper', 1.0, {'algo': 'ppo', 'batch_size': '64'})] * 2
          + [('hopper', 0.5, {'algo': 'ppo', 'batch_size': '256'})]
          + [('hopper', 0.0, {'algo': 'sac', 'batch_size': '256'})] * 3)
  p = analysis.conditional_percentile(prepared(rows, ['algo', 'batch_size']), num_halves=2)
  cell = p[(p['choice'] == 'batch_size') & (p['group'] == 'hopper')].set_index('value')
  assert list(cell.index) == ['64', '256']  # Numeric order.
  assert cell.loc['64', 'n_runs'] == 2 and cell.loc['256', 'n_runs'] == 4


def test_top_ratio_includes_runs_tied_with_the_kth_best():
  # 20 active runs: the top 5% is k = 1 run, but two runs tie for the best score.
  rows = ([('hopper', 0.9, {'c': 'a'}), ('hopper', 0.9, {'c': 'b'})]
          + [('hopper', 0.1 * i / 18, {'c': 'b'}) for i in range(18)]
          + [('hopper', 2.0, {})])  # Inactive: not part of the analysis of c.
  r = analysis.top_ratio(prepared(rows, ['c'])).set_index('value')
  # a: (1/2) / (1/20) = 10; b: (1/2) / (19/20) = 10/19.
  assert r.loc['a', 'top5_ratio'] == pytest.approx(10.0)
  assert r.loc['b', 'top5_ratio'] == pytest.approx(10 / 19)
  assert r.loc['a', 'n_runs'] == 1 and r.loc['b', 'n_top'] == 1


def test_quantile_table_matches_numpy():
  scores = np.linspace(0, 1, 37) ** 2
  rows = [('ant', float(s), {'c': 'x'}) for s in scores]
  q = analysis.quantile_table(analysis.select_runs(table(rows, ['c']))[0]).set_index('score')
  for col, level in (('q90', 90), ('q95', 95), ('q99', 99)):
    assert q.loc['avg', col] == pytest.approx(np.percentile(scores, level))
  assert q.loc['final', 'max'] == 1.0 and list(q['task']) == ['ant', 'ant']


def test_failed_runs_are_excluded_or_scored_zero():
  df = table([('ant', 0.5, {'c': 'x'}), ('ant', 0.7, {'c': 'x'})], ['c'])
  df.loc[1, 'status'] = 'failed'
  df.loc[1, 'avg'] = np.nan
  runs, counts = analysis.select_runs(df)
  assert len(runs) == 1 and counts['not_done'] == 1
  runs, _ = analysis.select_runs(df, failed='zero')
  assert sorted(runs['avg']) == [0.0, 0.5]
  with pytest.raises(results.ResultsError, match="Unknown score 'auc'.*allowed"):
    analysis.select_runs(df, score='auc')


def test_weighted_trimmed_mean_is_scipy_trim_mean_of_the_repeated_sample():
  values = np.array([0.0, 1.0, 2.0, 5.0, 9.0])
  counts = np.array([[2, 1, 3, 1, 2], [1, 1, 1, 1, 1]])
  got = aggregates.weighted_trimmed_mean(values, counts)
  for row, g in zip(counts, got):
    assert g == pytest.approx(scipy.stats.trim_mean(np.repeat(values, row), 0.25))


def _iqm_of(strata, reps, seed=0, max_atoms=50):
  """aggregates.iqm of one choice with one value over tasks holding ``strata``: (iqm, low, high)
  of group all."""
  rows = [(f'task{i}', float(x), {'c': 'v'}) for i, s in enumerate(strata) for x in s]
  t = aggregates.iqm(prepared(rows, ['c']), reps=reps, seed=seed, max_atoms=max_atoms)
  row = t[t['group'] == 'all'].iloc[0]
  return row['iqm'], row['ci_low'], row['ci_high']


def test_iqm_point_and_bootstrap_interval():
  rng = np.random.default_rng(0)
  strata = [rng.normal(0, 1, 40), rng.normal(3, 1, 25)]
  point, low, high = _iqm_of(strata, reps=500, seed=1)
  assert point == pytest.approx(scipy.stats.trim_mean(np.concatenate(strata), 0.25))
  assert low < point < high
  assert _iqm_of(strata, reps=500, seed=1) == (point, low, high)
  # Constant strata: every resample has the same IQM.
  assert _iqm_of([np.full(7, 0.5), np.full(200, 0.5)], 50) == (
      pytest.approx(0.5), pytest.approx(0.5), pytest.approx(0.5))


def test_binned_bootstrap_keeps_the_interval_of_the_exact_one():
  scores = np.random.default_rng(2).normal(0, 1, 3000)
  exact = _iqm_of([scores], reps=2000, max_atoms=5000)
  binned = _iqm_of([scores], reps=2000, max_atoms=50)
  assert exact[0] == binned[0]
  width = exact[2] - exact[1]
  assert abs((binned[2] - binned[1]) - width) < 0.15 * width


def test_expected_max_of_k_draws():
  assert aggregates.expected_max(np.array([0.0, 1.0]), 2) == pytest.approx(0.75)
  assert aggregates.expected_max(np.array([0.0, 1.0, 2.0]), 1) == pytest.approx(1.0)
  # P(max = 2) = 1 - (2/3)^2 = 5/9, P(max = 1) = (2/3)^2 - (1/3)^2 = 3/9.
  assert aggregates.expected_max(np.array([0.0, 1.0, 2.0]), 2) == pytest.approx(13 / 9)


def test_interaction_strength_is_the_departure_from_additivity():
  assert interactions.interaction_strength([[0, 0], [0, 1]]) == pytest.approx(0.25)
  assert interactions.interaction_strength([[0, 1], [2, 3]]) == pytest.approx(0.0)
  assert math.isnan(interactions.interaction_strength([[0, np.nan], [1, 2]]))


def test_interaction_table_crosses_two_choices():
  rows = [('hopper', float(a == 'x' and b == 'y'), {'a': a, 'b': b})
          for a in 'xz' for b in 'yw' for _ in range(3)]
  t = interactions.interaction(prepared(rows, ['a', 'b']), 'a', 'b', num_halves=2)
  cell = t[t['group'] == 'hopper'].set_index(['value_a', 'value_b'])
  assert cell.loc[('x', 'y'), 'p95_all'] == 1.0 and cell.loc[('z', 'y'), 'p95_all'] == 0.0
  assert cell.loc[('x', 'w'), 'n_runs'] == 3


def test_read_results_round_trips_csv_and_parquet(tmp_path):
  df = table([('ant', 0.5, {'c': 'True'}), ('ant', 0.25, {})], ['c'])
  df.to_csv(tmp_path / 'r.csv', index=False)
  df.to_parquet(tmp_path / 'r.parquet')
  for name in ('r.csv', 'r.parquet'):
    back = results.read_results(str(tmp_path / name))
    assert list(back['c']) == ['True', ''] and list(back['avg']) == [0.5, 0.25]
  df.drop(columns=['final']).to_csv(tmp_path / 'bad.csv', index=False)
  with pytest.raises(results.ResultsError, match=r"bad.csv lacks the column\(s\) \['final'\]"):
    results.read_results(str(tmp_path / 'bad.csv'))
  with pytest.raises(results.ResultsError, match='does not exist'):
    results.read_results(str(tmp_path / 'missing.csv'))


def test_the_exports_of_two_sweeps_are_analysed_as_one_table(tmp_path):
  """A follow-up sweep (no regularizer at a second C42) beside the one it follows: the best
  variant of 'none' is then chosen between the two rates, and configuration 0 of each sweep
  stays its own."""
  main = table([('hopper', 0.3, {'regularizer': 'none', 'lr': '1e-06'}),
                ('hopper', 0.8, {'regularizer': 'gp', 'lr': '3e-05'})], ['regularizer', 'lr'])
  follow = table([('hopper', 0.7, {'regularizer': 'none', 'lr': '3e-05'})], ['regularizer', 'lr'])
  follow['config_id'] = 0
  paths = []
  for name, df in (('reg', main), ('reg_lr', follow.drop(columns=['seed']))):
    os.makedirs(tmp_path / name)
    paths.append(str(tmp_path / name / 'results.csv'))
    df.to_csv(paths[-1], index=False)
  both = results.read_results(paths)
  assert list(results.read_results(paths[:1])['run_id']) == ['r0', 'r1']  # One file: as it is.
  assert list(both['run_id']) == ['reg/r0', 'reg/r1', 'reg_lr/r0']
  assert list(both['config_id']) == ['reg/0', 'reg/1', 'reg_lr/0']
  best = curves.best_variants(analysis.select_runs(both)[0], 'regularizer', ['lr'])
  assert best.set_index('regularizer').loc['none', 'lr'] == '3e-05'
  assert curves.top_configurations(both, num=3)['hopper'][1][0] == 'reg_lr/0'
  os.makedirs(tmp_path / 'other' / 'reg')
  again = str(tmp_path / 'other' / 'reg' / 'results.csv')
  main.to_csv(again, index=False)
  with pytest.raises(results.ResultsError, match='directories of different names'):
    results.read_results([paths[0], again])


def test_a_rerun_of_part_of_a_sweep_replaces_its_runs_with_reruns(tmp_path):
  """Finding 1's absorbing-state half rerun after a data fix: the rerun's runs replace the first
  sweep's of the same task, seed and choice values; the other half and other seeds stay. The
  rerun binds C55 as the first sweep ran it by default: a column the first lacks is no key."""
  choices = ['reward', 'absorbing']
  first = table([('hopper', 0.1, {'reward': 'log_d', 'absorbing': 'False'}),
                 ('hopper', 0.2, {'reward': 'log_d', 'absorbing': 'True'}),
                 ('hopper', 0.3, {'reward': 'airl', 'absorbing': 'True'}),
                 ('hopper', 0.4, {'reward': 'airl', 'absorbing': 'True'})], choices)
  first.loc[3, 'seed'] = 1
  rerun = table([('hopper', 0.9, {'reward': 'log_d', 'absorbing': 'True'}),
                 ('hopper', 0.8, {'reward': 'airl', 'absorbing': 'True'})], choices)
  rerun.insert(list(rerun.columns).index('absorbing'), 'obs_normalization', 'fixed')
  paths = []
  for name, df in (('reward_absorbing', first), ('reward_absorbing_with_absorbing', rerun)):
    os.makedirs(tmp_path / name)
    paths.append(str(tmp_path / name / 'results.csv'))
    df.to_csv(paths[-1], index=False)
  assert len(results.read_results(paths)) == 6  # Without reruns: both, side by side.
  both = results.read_results(paths, reruns=True)
  assert dict(zip(both['run_id'], both['avg'])) == {
      'reward_absorbing/r0': 0.1, 'reward_absorbing/r3': 0.4,
      'reward_absorbing_with_absorbing/r0': 0.9, 'reward_absorbing_with_absorbing/r1': 0.8}
  _, summary = pipeline.run(paths, str(tmp_path / 'out'), pipeline.Options(
      num_halves=2, bootstrap_reps=10, min_runs=1, reruns=True))
  assert summary['replaced_by_reruns'] == 2 and summary['counts']['runs'] == 4
  assert (f'Results: `{paths[0]}`, `{paths[1]}`. With `--reruns`: 2 runs of a file replaced' in
          (tmp_path / 'out' / 'report.md').read_text())


@pytest.fixture(scope='module')
def planted(tmp_path_factory):
  """A main-design table with a planted main effect and a planted interaction."""
  sweep = sweeps.load(os.path.join(os.path.dirname(__file__), '..', 'launch', 'sweeps',
                                   'main.toml'))
  effects = {'regularizer': {'gp': 0.4},
             ('gail_input', 'gail_reward'): {('s', 'log_d'): 0.3}}
  df = synthetic.synthetic_results(sweep, 400, effects, noise=0.05, failed_fraction=0.02)
  path = str(tmp_path_factory.mktemp('results') / 'results.csv')
  df.to_csv(path, index=False)
  return path


def test_analyze_recovers_planted_effects_and_writes_the_report(planted, tmp_path):
  out = str(tmp_path / 'analysis')
  choices = ['regularizer', 'gail_input', 'gail_reward', 'discount', 'batch_size']
  tables, summary = pipeline.run(planted, out, pipeline.Options(
      choices=choices, num_halves=4, bootstrap_reps=50, num_interactions=1,
      pairs=[('regularizer', 'discount')], best_variant=('regularizer', ['discount'])))
  imp = tables.importance
  assert imp.iloc[0]['choice'] == 'regularizer' and imp.iloc[0]['best_value'] == 'gp'
  assert imp.iloc[0]['importance'] > 0.2 > imp.iloc[1]['importance']  # 0.4 x 0.55 (a ramp's avg).
  top = summary['strongest_interactions'][0]
  assert {top['choice_a'], top['choice_b']} == {'gail_input', 'gail_reward'}
  assert summary['counts']['not_done'] > 0 and summary['pairs'][0] == ['regularizer', 'discount']
  assert len(tables.best_variants) == 10 * 8  # Every task x regularizer.
  for name in ('percentiles', 'top5', 'quantiles', 'importance', 'interactions', 'iqm',
               'budget', 'best_variants'):
    assert os.path.getsize(os.path.join(out, f'{name}.csv')) > 0
  header = open(os.path.join(out, 'percentiles.csv')).readline().strip()
  assert header == 'choice,value,group,p95_all,p95_mean,p95_std,n_runs,few_runs'
  html = open(os.path.join(out, 'report.html')).read()
  images = [part.split('"')[0] for part in html.split('<img src="')[1:]]
  assert {'figures/choice_regularizer.png', 'figures/best_variants.png'} <= set(images)
  assert len(images) >= len(choices) + 4
  for image in images:
    assert matplotlib.image.imread(os.path.join(out, image)).shape[0] > 100


def test_best_variant_per_task_and_value():
  rows = []
  for task, best_lr in (('hopper', 'a'), ('ant', 'b')):
    for reg in ('gp', 'none'):
      for lr in 'ab':
        for seed_score in (0.0, 1.0):
          bonus = 2.0 if lr == best_lr else 0.0
          rows.append((task, seed_score + bonus + (reg == 'gp'), {'regularizer': reg, 'lr': lr}))
  runs = analysis.select_runs(table(rows, ['regularizer', 'lr']))[0]
  best = curves.best_variants(runs, 'regularizer', ['lr']).set_index(['task', 'regularizer'])
  assert best.loc[('hopper', 'gp'), 'lr'] == 'a' and best.loc[('ant', 'none'), 'lr'] == 'b'
  assert best.loc[('hopper', 'gp'), 'mean'] == 3.5 and best.loc[('ant', 'none'), 'mean'] == 2.5
  assert best.loc[('ant', 'gp'), 'n_runs'] == 2 and len(best) == 4


def test_a_choice_set_by_another_gets_no_interaction_and_is_named_in_the_importance(tmp_path):
  """The regularizer comparison at App. D's C42 per regularizer: each regularizer runs at one
  learning rate, so the rate's spread repeats the regularizer's and their two-choice table has
  one bar per panel. The default pair regularizer:C42 is left out and the importance says why.
  C55, bound by one of the two sweeps combined, has one value: no figure, a line that says so."""
  lr = {'none': '1e-06', 'pugail': '1e-06', 'gp': '3e-05', 'mixup': '3e-05'}
  out = []
  for i, (reg, seed) in enumerate((r, s) for r in lr for s in (0, 1)):
    out.append({'run_id': f'r{i}', 'config_id': i // 2, 'task': 'hopper', 'seed': seed,
                'regularizer': reg, 'gail_discriminator_learning_rate': lr[reg],
                'norm_eval_0': 0.1, 'norm_eval_1': 0.5 + 0.1 * seed + 0.2 * (reg == 'gp'),
                'step_0': 20000 + seed, 'step_1': 40000 + seed, 'avg': 0.3 + 0.1 * i,
                'final': 0.5, 'status': 'done', 'obs_normalization': 'online' if i % 2 else ''})
  runs = analysis.select_runs(results.clean(pd.DataFrame(out)))[0]
  assert interactions.sets(runs, 'regularizer', 'gail_discriminator_learning_rate')
  assert not interactions.sets(runs, 'gail_discriminator_learning_rate', 'regularizer')
  assert not interactions.sets(runs, 'regularizer', 'seed')  # Two seeds per regularizer.
  (tmp_path / 'figures').mkdir()
  stale = ['choice_obs_normalization.png',
           'interaction_regularizer__gail_discriminator_learning_rate.png']
  for name in stale + ['notes.txt']:  # A previous analysis's figures, and a user's file.
    (tmp_path / 'figures' / name).write_text('')
  tables, summary = pipeline.run(pd.DataFrame(out), str(tmp_path), pipeline.Options(
      num_halves=2, bootstrap_reps=10, min_runs=1,
      pairs=[('regularizer', 'gail_discriminator_learning_rate')],
      best_variant=('regularizer', ['gail_discriminator_learning_rate'])))
  assert summary['set_by'] == {'gail_discriminator_learning_rate': 'regularizer'}
  assert summary['pairs'] == [] and len(tables.interactions) == 0
  imp = tables.importance.set_index('choice')['set_by']
  assert imp['gail_discriminator_learning_rate'] == 'regularizer' and imp['regularizer'] == ''
  text = (tmp_path / 'report.md').read_text()
  assert 'regularizer sets gail_discriminator_learning_rate' in text and '× ' not in text
  assert 'Here regularizer sets gail_discriminator_learning_rate (one variant per value)' in text
  assert 'One value in these runs (online): nothing to compare.' in text
  assert not any((tmp_path / 'figures' / name).exists() for name in stale)
  assert (tmp_path / 'figures' / 'choice_regularizer.png').exists()
  assert (tmp_path / 'figures' / 'notes.txt').exists()
  gp = tables.best_variants.set_index('regularizer').loc['gp']
  assert gp['norm_eval_1'] == pytest.approx(0.75) and gp['step_1'] == 40000.5


def test_best_variant_figure_plots_env_steps_with_readable_labels(tmp_path, monkeypatch):
  saved = []
  monkeypatch.setattr(figures, '_save', lambda fig, path: saved.append(fig))
  best = pd.DataFrame([{'task': 'hopper', 'regularizer': r, 'norm_eval_0': 0.1, 'norm_eval_1': y,
                        'step_0': 20000.0, 'step_1': 40000.0} for r, y in (('gp', 0.9),
                                                                            ('none', 0.3))])
  best['gail_discriminator_learning_rate'] = [3e-5, 1e-6]
  figures.best_variant_figure(str(tmp_path / 'b.png'), best, 'regularizer',
                             ['gail_discriminator_learning_rate'])
  ax = saved[0].axes[0]
  assert ax.get_xlabel() == 'env steps (thousands)'
  assert [list(line.get_xdata()) for line in ax.get_lines()[:2]] == [[20.0, 40.0]] * 2
  # Each value is labelled with the variant it is shown at.
  assert [t.get_text() for t in ax.get_legend().get_texts()] == ['gp (3e-05)', 'none (1e-06)']
  figures.best_variant_figure(str(tmp_path / 'b.png'), best.drop(columns=['step_0', 'step_1']),
                             'regularizer')
  assert saved[1].axes[0].get_xlabel() == 'evaluation'
  # The x tick labels and the axis label lie inside the figure (a one-row grid's bottom margin
  # once cut them off).
  saved[0].canvas.draw()
  renderer = saved[0].canvas.get_renderer()
  assert ax.xaxis.label.get_window_extent(renderer).y0 >= 0
  assert ax.xaxis.get_tightbbox(renderer).y0 >= 0


def test_cell_curves_average_return_and_episode_length_per_cell(tmp_path):
  """--cells: per task and value combination, the mean curves of normalized return and of the
  training-episode length; the report draws them."""
  out = []
  for i, (reward, absorbing, seed) in enumerate(
      (r, a, s) for r in ('airl', 'log_d') for a in ('False', 'True') for s in (0, 1)):
    short = reward == 'log_d' and absorbing == 'False'  # ln D without absorbing: short episodes.
    out.append({'run_id': f'r{i}', 'config_id': i // 2, 'task': 'hopper', 'seed': seed,
                'gail_reward': reward, 'explicit_absorbing_state': absorbing,
                'norm_eval_0': 0.1 * seed, 'norm_eval_1': 0.5 + 0.1 * seed,
                'ep_len_0': 10.0 + seed, 'ep_len_1': (20.0 if short else 900.0) + seed,
                'step_0': 5000, 'step_1': 10000, 'avg': 0.3, 'final': 0.5, 'status': 'done'})
  runs = analysis.select_runs(results.clean(pd.DataFrame(out)))[0]
  cells = curves.cell_curves(runs, ['gail_reward', 'explicit_absorbing_state'])
  assert len(cells) == 4 * 2 and set(cells['n_runs']) == {2}
  cell = cells.set_index(['gail_reward', 'explicit_absorbing_state', 'eval_index'])
  assert cell.loc[('log_d', 'False', 1), 'episode_length'] == 20.5
  assert cell.loc[('airl', 'True', 1), 'episode_length'] == 900.5
  assert cell.loc[('airl', 'True', 1), 'normalized_return'] == pytest.approx(0.55)
  assert cell.loc[('airl', 'True', 1), 'env_steps'] == 10000
  with pytest.raises(results.ResultsError, match='No column'):
    curves.cell_curves(runs, ['regularizer'])
  tables, _ = pipeline.run(pd.DataFrame(out), str(tmp_path), pipeline.Options(
      num_halves=2, bootstrap_reps=10, min_runs=1,
      cells=['gail_reward', 'explicit_absorbing_state']))
  assert len(tables.cells) == 8 and (tmp_path / 'cells.csv').exists()
  assert (tmp_path / 'figures' / 'cells.png').exists()
  # The cells are the choices alone (env_steps, a column beside them, once made every point a
  # cell of its own and the figure empty).
  assert '## Curves per cell of gail_reward × explicit_absorbing_state\n' in (
      tmp_path / 'report.md').read_text()


def test_cell_figure_tells_the_values_of_a_single_choice_apart_by_colour(tmp_path, monkeypatch):
  """With one --cells choice every value gets a colour of its own (they once shared one and were
  told apart by line style alone); with two, the first choice's values get the colours."""
  drawn = []
  monkeypatch.setattr(figures, '_save', lambda fig, path: drawn.append(fig))
  rows = [{'task': 'hopper', 'obs_normalization': v, 'gail_reward': r, 'eval_index': i,
           'env_steps': 1000 * (i + 1), 'normalized_return': 0.5, 'episode_length': 100.0}
          for v in ('none', 'fixed', 'online') for r in ('airl', 'log_d') for i in range(2)]
  cells = pd.DataFrame(rows)
  colours = lambda fig: {line.get_label(): line.get_color() for line in fig.axes[0].get_lines()
                         if not line.get_label().startswith('_')}
  one = cells[cells['gail_reward'] == 'airl']
  figures.cells_figure(str(tmp_path / 'one.png'), one, ['obs_normalization'])
  assert len(set(colours(drawn[-1]).values())) == 3
  figures.cells_figure(str(tmp_path / 'two.png'), cells, ['obs_normalization', 'gail_reward'])
  two = colours(drawn[-1])
  assert len(two) == 6 and len(set(two.values())) == 3
  assert two['none, airl'] == two['none, log_d'] != two['fixed, airl']


def test_raw_scores_analyse_runs_of_a_task_without_an_expert_score(tmp_path):
  """raw_avg / raw_final: the mean and the last of a run's eval_* returns; the curves are the
  raw returns; failed runs cannot be scored as the random policy; the normalized score counts
  every run unscored, and the command says what to do."""
  df = pd.DataFrame({'run_id': ['a', 'b', 'c'], 'config_id': [0, 1, 2], 'task': 'mine',
                     'seed': 0, 'regularizer': ['gp', 'none', 'gp'],
                     'eval_0': [10.0, 20.0, 30.0], 'eval_1': [30.0, 40.0, np.nan],
                     'norm_eval_0': np.nan, 'norm_eval_1': np.nan, 'avg': np.nan,
                     'final': np.nan, 'status': ['done', 'done', 'failed']})
  df.to_csv(tmp_path / 'r.csv', index=False)
  runs, counts = analysis.select_runs(results.read_results(str(tmp_path / 'r.csv')), 'raw_avg')
  assert list(runs['raw_avg']) == [20.0, 30.0] and list(runs['raw_final']) == [30.0, 40.0]
  assert list(runs['norm_eval_1']) == [30.0, 40.0] and counts['analysed'] == 2
  with pytest.raises(results.ResultsError, match='failed=zero scores a failed run as the random'):
    analysis.select_runs(results.clean(df), 'raw_final', 'zero')
  assert analysis.select_runs(results.clean(df), 'avg')[1]['unscored'] == 2
  with pytest.raises(results.ResultsError, match=r'--score=raw_avg analyses raw returns'):
    pipeline.run(str(tmp_path / 'r.csv'), str(tmp_path / 'out'), pipeline.Options(figures=False))
  _, summary = pipeline.run(str(tmp_path / 'r.csv'), str(tmp_path / 'out'),
                            pipeline.Options(score='raw_avg', figures=False, min_runs=1))
  assert summary['counts']['analysed'] == 2 and summary['score'] == 'raw_avg'


def test_c29_is_a_choice_column_not_an_evaluation():
  """eval_behavior_policy_type starts like the eval_<i> columns but is C29, a choice."""
  df = results.clean(pd.DataFrame({'task': ['hopper'], 'status': ['done'], 'avg': [0.5],
                                    'final': [0.6], 'eval_behavior_policy_type': ['mode'],
                                    'eval_0': [3.0], 'norm_eval_0': [0.5]}))
  assert results.choice_columns(df) == ['eval_behavior_policy_type']
  assert df['eval_behavior_policy_type'][0] == 'mode' and df['raw_avg'][0] == 3.0


def test_analyze_reads_claims_against_planted_effects(planted, tmp_path):
  """--claims: the planted gp effect and the (s, log_d) interaction are read as agreeing; the
  interaction the `given` claim needs is analysed though not requested."""
  path = tmp_path / 'claims.toml'
  path.write_text('''
[[claim]]
id = "gp"
statement = "gp is better than none"
choice = "regularizer"
kind = "better"
better = ["gp"]
worse = ["none"]

[[claim]]
id = "log_d-with-s"
statement = "log_d is best with state-only input"
choice = "gail_reward"
kind = "best_in"
best = ["log_d"]
given = {gail_input = "s"}

[[unaddressed]]
statement = "Humanoid"
why = "not in these runs"
''')
  out = str(tmp_path / 'analysis')
  tables, summary = pipeline.run(planted, out, pipeline.Options(
      choices=['regularizer', 'gail_input', 'gail_reward'], num_halves=4, bootstrap_reps=10,
      num_interactions=0, min_runs=5, claims=claims.load(str(path))))
  verdicts = dict(zip(tables.claims['id'], tables.claims['verdict']))
  # The interaction's 27 configurations of log_d with s, a handful of them with gp (+0.4 on top),
  # make a two-peaked cell whose 95th percentile hangs on those few: the percentile's test cannot
  # resolve it, and the rank test, which sees every run, says so as a second opinion.
  assert verdicts == {'gp': 'agrees', 'log_d-with-s': 'not resolved'}
  s_row = tables.claims.set_index('id').loc['log_d-with-s']
  assert s_row['rank_p'] < 0.01 and s_row['second_opinion_differs']
  assert ['gail_input', 'gail_reward'] in summary['pairs']
  assert pd.read_csv(os.path.join(out, 'claims.csv'))['verdict'].tolist() == [
      'agrees', 'not resolved']
  report = open(os.path.join(out, 'report.md')).read()
  assert '## Claims' in report and '| Humanoid | not in these runs |' in report


def test_spread_at_all_runs_is_the_median_std_of_the_percentiles_and_larger_on_fewer(planted):
  runs = analysis.select_runs(results.read_results([planted]))[0]
  choices = ['regularizer', 'gail_input']
  spread = aggregates.spread_by_runs(runs, 'avg', (0.25, 1.0), draws=3, num_halves=4,
                                   choices=choices).set_index('fraction')
  p = analysis.conditional_percentile(analysis.Prepared(runs, 'avg', choices), num_halves=4)
  full = p[p['group'] == 'all']['p95_std']
  assert spread.loc[1.0, 'cells'] == len(full)  # Every value of both choices, at every fraction.
  assert spread.loc[1.0, 'p95_std'] == pytest.approx(np.median(full))
  assert spread.loc[1.0, 'runs_per_task'] == runs.groupby('task').size().mean()
  assert spread.loc[0.25, 'runs_per_task'] == pytest.approx(spread.loc[1.0, 'runs_per_task'] / 4,
                                                            abs=1)


def test_spread_exponent_fits_a_power_of_the_runs():
  # std = 0.2 (n / 10)^-0.5 at 10, 40 and 90 runs: b = -0.5.
  spread = pd.DataFrame({'runs_per_task': [10.0, 40.0, 90.0], 'p95_std': [0.2, 0.1, 0.2 / 3]})
  assert aggregates.spread_exponent(spread) == pytest.approx(-0.5)
  assert aggregates.spread_exponent(spread.assign(p95_std=0.1)) == pytest.approx(0.0)
  assert math.isnan(aggregates.spread_exponent(spread.iloc[:1]))


def test_project_runs_adds_the_spread(planted, tmp_path):
  out = str(tmp_path / 'analysis')
  _, summary = pipeline.run(planted, out, pipeline.Options(
      choices=['regularizer'], num_halves=4, bootstrap_reps=10, num_interactions=0, min_runs=5,
      project_runs=1600))
  spread = summary['spread']
  n = analysis.select_runs(results.read_results([planted]))[0].groupby(
      'task').size().mean()
  assert spread['runs_per_task'] == 1600 and spread['runs_per_task_now'] == n
  assert spread['factor'] == pytest.approx(math.sqrt(n / 1600))  # ~392 runs per task: ~0.49.
  assert math.isfinite(spread['measured_exponent'])
  assert os.path.exists(os.path.join(out, 'spread.csv'))
  assert '## Spread of the 95th percentile' in open(os.path.join(out, 'report.md')).read()


def test_rewards_script_keeps_an_empty_value_empty(tmp_path):
  """bench/rewards.py on a run whose row at 10k env steps came before the first update (as
  HalfCheetah's): train.csv leaves the rewards and accuracy empty there, and so does its output."""
  run = tmp_path / 'run'
  run.mkdir()
  (run / 'train.csv').write_text(
      'step,mean_episode_length,reward_absorbing,reward_ordinary,disc_accuracy\n'
      '10000,1000.0,,,\n15000,1000.0,1.0,1.0,0.5\n20000,31.5,2.5,-0.1234,0.75\n')
  out = subprocess.run(
      [sys.executable, os.path.join(config.REPO_ROOT, 'bench', 'rewards.py'), '--every=10000',
       str(run)], capture_output=True, text=True, check=True).stdout
  assert out.splitlines() == [
      'run,step,mean_episode_length,reward_absorbing,reward_ordinary,disc_accuracy',
      f'{run},10000,1000.0,,,', f'{run},20000,31.5,2.5,-0.123,0.75']


def test_the_analysis_command_prints_no_log_lines_of_matplotlib(tmp_path):
  """A fresh matplotlib cache (MPLCONFIGDIR) makes its font manager log 'generated new
  fontManager' at INFO, which absl would print: the command's output is its own lines only."""
  results = os.path.join(config.REPO_ROOT, 'bench', 'results', 'study', 'regularizer_lr_hopper',
                         'results.csv')
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.analyze', f'--results={results}',
                        f'--out={tmp_path / "analysis"}', '--num_halves=2',
                        '--bootstrap_reps=10'], capture_output=True, text=True,
                       env={**os.environ, 'MPLCONFIGDIR': str(tmp_path / 'mpl')})
  assert out.returncode == 0, out.stderr
  assert (tmp_path / 'mpl').exists()  # Matplotlib built its cache in this run.
  assert not [line for line in out.stderr.splitlines() if 'font_manager' in line], out.stderr


def test_a_new_statistic_is_its_stage(tmp_path, monkeypatch):
  """A stage added to STAGES has its table written as NAME.csv and its section in the report,
  with nothing else to edit; every stage of ailgin's own is a typed field of Tables."""
  assert [s.name for s in stages.STAGES] == [
      f.name for f in dataclasses.fields(stages.Tables)]
  def count(inputs, tables):
    return inputs.runs.groupby('task').size().rename('n').reset_index()
  def section(page, tables):
    return ['## Runs per task', '', f'{len(tables.runs_per_task)} tasks.', '']
  monkeypatch.setattr(stages, 'STAGES', (*stages.STAGES,
                                         stages.Stage('runs_per_task', count, section)))
  rows = [(task, 0.1 * i, {'c': 'ab'[i % 2]}) for task in ('ant', 'hopper') for i in range(6)]
  tables, _ = pipeline.run(table(rows, ['c']), str(tmp_path),
                           pipeline.Options(num_halves=2, bootstrap_reps=10, min_runs=1))
  assert list(tables.runs_per_task['n']) == [6, 6]
  assert pd.read_csv(tmp_path / 'runs_per_task.csv')['n'].tolist() == [6, 6]
  assert '## Runs per task\n\n2 tasks.' in (tmp_path / 'report.md').read_text()


def test_the_spearman_test_counts_every_ordering_of_a_few_configurations():
  """Four pairs: 24 orderings, rho by hand (1 - 6 sum d^2 / (n (n^2 - 1))); p = the share of
  orderings at least as concordant."""
  rho, p = aggregates.spearman_test([1, 2, 3, 4], [1, 3, 2, 4])
  # At least 0.8: the identity (rho 1) and the three swaps of neighbours (sum d^2 = 2).
  assert rho == pytest.approx(1 - 6 * 2 / 60) and p == pytest.approx(4 / 24)
  assert aggregates.spearman_test([1, 2, 3, 4], [4, 3, 2, 1]) == (pytest.approx(-1.0), 1.0)
  assert aggregates.spearman_test([0.1, 0.5, 0.3], [2.0, 9.0, 4.0])[1] == pytest.approx(1 / 6)
  with pytest.raises(ValueError, match='3 pairs or more'):
    aggregates.spearman_test([1, 2], [1, 2])
  # Twelve pairs: random orderings; a perfect relation is beaten by none of them.
  rho, p = aggregates.spearman_test(range(12), range(12), resamples=999)
  assert rho == pytest.approx(1.0) and p == pytest.approx(1 / 1000)


def test_the_spearman_test_keeps_its_level_on_nulls_and_finds_a_strong_relation():
  """Six configurations, as main_gym_500k.toml has per task: on independent scores p <= 0.05 at
  most 5% of the time (the test is exact: 21 of 720 orderings, 2.9%); a relation of the strength
  the reading needs (y = x + noise of a third of x's spread) is found most of the time."""
  rng = np.random.default_rng(0)
  nulls = [aggregates.spearman_test(rng.normal(size=6), rng.normal(size=6))[1] for _ in range(400)]
  assert np.mean(np.array(nulls) <= 0.05) <= 0.05
  planted = []
  for _ in range(200):
    x = rng.normal(size=6)
    planted.append(aggregates.spearman_test(x, x + rng.normal(scale=1 / 3, size=6))[1])
  assert np.mean(np.array(planted) <= 0.05) > 0.7


def test_the_spearman_interval_is_bonett_and_wrights():
  """rho = 0.6 over six pairs, by hand: atanh(0.6) = 0.6931, se = sqrt((1 + 0.18) / 3) = 0.6272,
  1.96 se = 1.2292, so tanh(-0.5361) = -0.490 to tanh(1.9224) = 0.958 (Pearson's se 1 / sqrt(3)
  would give -0.412 to 0.949). A perfect ordering is read at 1 - 12 / 210 = 0.943."""
  low, high = aggregates.spearman_interval(0.6, 6)
  assert (low, high) == (pytest.approx(-0.4900, abs=1e-4), pytest.approx(0.9581, abs=1e-4))
  assert aggregates.spearman_interval(1.0, 6) == aggregates.spearman_interval(1 - 12 / 210, 6)
  assert aggregates.spearman_interval(-1.0, 6)[1] == pytest.approx(-0.3827, abs=1e-4)
  assert aggregates.spearman_interval(0.9, 3) == (-1.0, 1.0)


def test_the_spearman_interval_covers_the_truth_of_six_configurations():
  """Six pairs from a bivariate normal of correlation r, whose Spearman's rho is
  (6 / pi) asin(r / 2): the 95% interval holds it in 90% of draws or more at every strength,
  a near-perfect relation included (where a fifth of the draws order all six alike: 96%; without
  the rule for a perfect ordering, 76%)."""
  rng = np.random.default_rng(0)
  rank = lambda v: np.argsort(np.argsort(v, axis=1), axis=1).astype(float)
  for r in (0.0, 0.5, 0.8, 0.95):
    truth = 6 / np.pi * np.arcsin(r / 2)
    x = rng.normal(size=(500, 6))
    y = r * x + np.sqrt(1 - r * r) * rng.normal(size=(500, 6))
    rx, ry = rank(x) - 2.5, rank(y) - 2.5
    rhos = (rx * ry).sum(1) / (rx * rx).sum(1)
    covered = [low <= truth <= high
               for low, high in (aggregates.spearman_interval(rho, 6) for rho in rhos)]
    assert np.mean(covered) >= 0.9, (r, np.mean(covered))


def test_ranking_transfer_reads_the_configurations_both_tables_hold():
  def runs(scores, status='done'):
    return pd.DataFrame([{'task': task, 'config_id': k, 'seed': 0, 'avg': a, 'final': f,
                          'status': status} for task, k, a, f in scores])
  short = runs([('hopper', k, 0.1 * k, 0.1 * k) for k in range(5)]
               + [('ant', k, 0.1 * k, 0.0) for k in range(3)])
  long = runs([('hopper', k, 0.2 * k, 1.0 - 0.2 * k) for k in range(4)]  # config 4 not rerun.
              + [('ant', k, 0.3 * k, 0.3 * k) for k in range(3)])
  t = aggregates.ranking_transfer(short, long).set_index(['task', 'long'])
  assert t.loc[('hopper', 'avg'), 'n_configs'] == 4
  assert t.loc[('hopper', 'avg'), 'rho'] == pytest.approx(1.0)
  assert t.loc[('hopper', 'avg'), 'p_one_sided'] == pytest.approx(1 / 24)
  assert t.loc[('hopper', 'final'), 'rho'] == pytest.approx(-1.0)
  assert t.loc[('ant', 'avg'), 'p_one_sided'] == pytest.approx(1 / 6)
  assert t.loc[('hopper', 'avg'), 'rho_low'] == pytest.approx(
      aggregates.spearman_interval(1.0, 4)[0])
  assert (t.loc[('ant', 'avg'), 'rho_low'], t.loc[('ant', 'avg'), 'rho_high']) == (-1.0, 1.0)
