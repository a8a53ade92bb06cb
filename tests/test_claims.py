"""The claims reader (ailgin.study.claims): hand-computed verdicts on small tables, the
file checks, and ailgin-analyze --claims on a table with planted effects."""
import math
import os

import pandas as pd
import pytest

from ailgin import config
from ailgin.study import analysis, claims, sweeps

CLAIMS_DIR = os.path.join(config.REPO_ROOT, 'launch', 'claims')


def percentiles(choice, cells, group='all', few=False, n=20):
  """cells: value -> (p95_mean, p95_std)."""
  return pd.DataFrame([(choice, v, group, m, m, s, n, few) for v, (m, s) in cells.items()],
                      columns=['choice', 'value', 'group', 'p95_all', 'p95_mean', 'p95_std',
                               'n_runs', 'few_runs'])


def read(tmp_path, text, tables, tasks=('hopper',)):
  path = tmp_path / 'claims.toml'
  path.write_text(text)
  return claims.evaluate(claims.load(str(path)), tables, list(tasks)).iloc[0]


BETTER = '''[[claim]]
id = "c"
statement = "s"
choice = "gail_reward"
kind = "better"
better = ["airl"]
worse = ["log_d"]
'''


@pytest.mark.parametrize('airl,log_d,verdict', [
    ((0.5, 0.05), (0.3, 0.05), 'agrees'),  # d = 0.2 > 2 sqrt(0.05² + 0.05²) = 0.141.
    ((0.5, 0.08), (0.3, 0.08), 'not resolved'),  # d = 0.2 < 2 sqrt(2) 0.08 = 0.226.
    ((0.3, 0.05), (0.5, 0.05), 'disagrees'),
])
def test_better_reads_the_difference_against_twice_the_halves_combined_std(tmp_path, airl, log_d,
                                                                          verdict):
  row = read(tmp_path, BETTER, {'percentiles': percentiles('gail_reward',
                                                           {'airl': airl, 'log_d': log_d})})
  assert row['verdict'] == verdict
  assert row['difference'] == pytest.approx(airl[0] - log_d[0])
  assert row['detectable'] == pytest.approx(2 * (airl[1] ** 2 + log_d[1] ** 2) ** 0.5)


def test_a_value_with_few_runs_makes_the_verdict_few_runs_and_says_what_it_would_be(tmp_path):
  row = read(tmp_path, BETTER, {'percentiles': percentiles(
      'gail_reward', {'airl': (0.5, 0.01), 'log_d': (0.3, 0.01)}, few=True, n=3)})
  assert row['verdict'] == 'few runs' and '(on these runs: agrees)' in row['figure']
  assert row['min_runs_per_value'] == 3


@pytest.mark.parametrize('text,cells,figure', [
    (BETTER, {'airl': (0.5, 0.01)}, 'no finished run has log_d'),
    (BETTER, {}, 'no finished run has airl, log_d'),
])
def test_a_value_without_runs_makes_the_verdict_few_runs_with_none_of_it(tmp_path, text, cells,
                                                                         figure):
  other = percentiles('discount', {0.99: (0.3, 0.01)})  # The group all exists without them.
  table = pd.concat([percentiles('gail_reward', cells), other])
  row = read(tmp_path, text, {'percentiles': table})
  assert row['verdict'] == 'few runs' and row['figure'] == figure
  assert row['min_runs_per_value'] == 0 and math.isnan(row['difference'])


SAME = '''tolerance = 0.1
[[claim]]
id = "c"
statement = "s"
choice = "discount"
kind = "{kind}"
'''


def test_a_value_with_one_run_has_no_detectable_difference_and_is_not_resolved(tmp_path):
  # The analysis gives a value with a single run on a task p95_std nan (no spread over halves).
  row = read(tmp_path, BETTER, {'percentiles': percentiles(
      'gail_reward', {'airl': (0.5, float('nan')), 'log_d': (0.3, 0.01)}, few=True, n=1)})
  assert row['verdict'] == 'few runs' and '(on these runs: not resolved)' in row['figure']
  assert 'detectable undefined (a value has a single run on a task)' in row['figure']
  assert row['difference'] == pytest.approx(0.2) and math.isnan(row['detectable'])


BEST_IN = '''[[claim]]
id = "c"
statement = "s"
choice = "discount"
kind = "best_in"
best = [0.97]
'''


def test_among_unreadable_pairs_the_figure_names_the_one_furthest_against_the_claim(tmp_path):
  # Single runs everywhere: 0.97 − 0.99 = −0.02 and 0.97 − 0.95 = −0.20; the second says more.
  row = read(tmp_path, BEST_IN, {'percentiles': percentiles('discount', {
      0.97: (0.30, float('nan')), 0.99: (0.32, float('nan')), 0.95: (0.50, float('nan'))},
      few=True, n=1)})
  assert '0.97 − 0.95 = -0.200' in row['figure']
  assert '(on these runs: not resolved)' in row['figure']
  assert row['difference'] == pytest.approx(-0.2)


@pytest.mark.parametrize('text,figure', [
    (BEST_IN, 'no other value in these runs'),
    (SAME.format(kind='same'), 'fewer than two values in these runs'),
])
def test_a_single_value_leaves_nothing_to_compare_and_is_few_runs(tmp_path, text, figure):
  row = read(tmp_path, text, {'percentiles': percentiles('discount', {0.97: (0.5, 0.01)})})
  assert row['verdict'] == 'few runs' and row['figure'] == figure
  assert row['min_runs_per_value'] == 0


@pytest.mark.parametrize('kind,cells', [
    # 0.97 and 0.99 alike (0.02 < 0.1, detectable 0.028), but 0.95 has a single run.
    ('same', {0.97: (0.50, 0.01), 0.99: (0.49, 0.01), 0.95: (0.51, float('nan'))}),
    # 0.2 is past the tolerance, but 0.97's single run gives nothing to tell it from noise.
    ('matters', {0.97: (0.50, float('nan')), 0.99: (0.30, 0.01)}),
])
def test_same_and_matters_are_not_resolved_while_a_value_has_no_spread(tmp_path, kind, cells):
  row = read(tmp_path, SAME.format(kind=kind), {'percentiles': percentiles('discount', cells)})
  assert row['verdict'] == 'not resolved'
  assert 'undefined (a value has a single run on a task)' in row['figure']


@pytest.mark.parametrize('kind,cells,verdict', [
    ('same', {0.97: (0.50, 0.01), 0.99: (0.45, 0.01)}, 'agrees'),  # 0.05 < 0.1; 0.028 < 0.1.
    ('same', {0.97: (0.50, 0.01), 0.99: (0.30, 0.01)}, 'disagrees'),  # 0.2 > 0.1 and 0.028.
    ('same', {0.97: (0.50, 0.04), 0.99: (0.45, 0.04)}, 'not resolved'),  # Detectable 0.113.
    ('matters', {0.97: (0.50, 0.01), 0.99: (0.30, 0.01)}, 'agrees'),
    ('matters', {0.97: (0.50, 0.01), 0.99: (0.45, 0.01)}, 'disagrees'),
    ('matters', {0.97: (0.50, 0.08), 0.99: (0.35, 0.08)}, 'not resolved'),  # 0.15 < 0.226.
])
def test_same_and_matters_compare_the_largest_difference_with_the_tolerance(tmp_path, kind, cells,
                                                                           verdict):
  row = read(tmp_path, SAME.format(kind=kind), {'percentiles': percentiles('discount', cells)})
  assert row['verdict'] == verdict


DEPENDENT = '''[[claim]]
id = "c"
statement = "s"
choice = "obs_normalization"
kind = "task_dependent"
'''


@pytest.mark.parametrize('hopper,walker,verdict', [
    ({'fixed': (0.8, 0.02), 'online': (0.4, 0.02)}, {'fixed': (0.3, 0.02), 'online': (0.7, 0.02)},
     'agrees'),
    ({'fixed': (0.8, 0.02), 'online': (0.4, 0.02)}, {'fixed': (0.7, 0.02), 'online': (0.3, 0.02)},
     'disagrees'),
    ({'fixed': (0.8, 0.02), 'online': (0.4, 0.02)}, {'fixed': (0.5, 0.2), 'online': (0.6, 0.2)},
     'not resolved'),  # Walker2d's lead of online (0.1) is within 2 sqrt(2) 0.2.
    ({'fixed': (0.8, 0.02), 'online': (0.4, 0.02)},
     {'fixed': (0.3, 0.02), 'online': (0.7, 0.02), 'none': (0.1, float('nan'))},
     'not resolved'),  # Walker2d's lead over none (a single run) cannot be read.
])
def test_task_dependent_needs_two_tasks_each_won_by_another_value(tmp_path, hopper, walker,
                                                                  verdict):
  tables = {'percentiles': pd.concat([percentiles('obs_normalization', hopper, 'hopper'),
                                      percentiles('obs_normalization', walker, 'walker2d'),
                                      percentiles('obs_normalization', hopper, 'all')])}
  row = read(tmp_path, DEPENDENT, tables, ('hopper', 'walker2d'))
  assert row['verdict'] == verdict


def test_given_reads_the_two_choice_table_among_the_runs_with_that_value(tmp_path):
  rows = [('explicit_absorbing_state', a, 'gail_reward', r, 'all', m, m, 0.02, 20, False)
          for a, cells in ((False, {'neg_log_one_minus_d': 0.8, 'airl': 0.3}),
                           (True, {'neg_log_one_minus_d': 0.3, 'airl': 0.8}))
          for r, m in cells.items()]
  tables = {'percentiles': percentiles('gail_reward', {'airl': (0.5, 0.01)}),
            'interactions': pd.DataFrame(rows, columns=analysis.INTERACTION_COLUMNS)}
  text = '''[[claim]]
id = "c"
statement = "s"
choice = "gail_reward"
kind = "best_in"
best = ["neg_log_one_minus_d"]
given = {explicit_absorbing_state = %s}
'''
  assert read(tmp_path, text % 'false', tables)['verdict'] == 'agrees'
  assert read(tmp_path, text % 'true', tables)['verdict'] == 'disagrees'
  assert claims.load(str(tmp_path / 'claims.toml')).pairs() == [('explicit_absorbing_state',
                                                                  'gail_reward')]


@pytest.mark.parametrize('text,message', [
    ('[[claim]]\nid = "c"\nstatement = "s"\nchoice = "gail_reward"\nkind = "worse"\n',
     "kind 'worse'; allowed: better, best_in, same, matters, task_dependent"),
    ('[[claim]]\nid = "c"\nstatement = "s"\nchoice = "no_such"\nkind = "same"\n',
     "no choice 'no_such'"),
    (BETTER.replace('"log_d"', '"ln_d"'), "gail_reward has no value 'ln_d'"),
    (BETTER + BETTER, 'the id is used twice'),
    ('claims = []\n', "unknown keys ['claims']"),
])
def test_a_bad_claims_file_is_one_line_naming_what_is_wrong(tmp_path, text, message):
  path = tmp_path / 'claims.toml'
  path.write_text(text)
  with pytest.raises(claims.ClaimsError, match=message.replace('[', r'\[').replace(']', r'\]')):
    claims.load(str(path))


def test_a_claim_on_a_group_the_runs_lack_is_refused_naming_the_groups(tmp_path):
  with pytest.raises(claims.ClaimsError, match="group 'ant', which these runs do not have; "
                                               'they have: all'):
    read(tmp_path, BETTER + 'group = "ant"\n', {'percentiles': percentiles(
        'gail_reward', {'airl': (0.5, 0.01), 'log_d': (0.3, 0.01)})})


@pytest.mark.parametrize('name', sorted(os.listdir(CLAIMS_DIR)))
def test_every_committed_claims_file_loads_and_reads_choices_its_sweep_samples(name):
  loaded = claims.load(os.path.join(CLAIMS_DIR, name))
  sweep = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', name))
  sampled = set()
  for k in range(sweep.num_configs):
    sampled |= set(sweeps.sample(sweep, k))
  for c in loaded.claims:
    assert c.choice in sampled and (c.given is None or c.given[0] in sampled), c.id
