"""The claims reader (ailgin.study.claims) and its tests (ailgin.study.verdicts,
ailgin.study.resampling): hand-computed values that tell the method apart from a near miss, the
file checks, and the error rate and power on synthetic tables where the truth is known."""
import math
import os

import numpy as np
import pandas as pd
import pytest

from ailgin import config
from ailgin.study import analysis, claims, resampling, results, sweeps, verdicts

CLAIMS_DIR = os.path.join(config.REPO_ROOT, 'launch', 'claims')


def table(values, scores, tasks=('hopper',), choice='gail_reward'):
  """A results table: configuration k has ``values[k]`` of ``choice`` and scores ``scores(k,
  task index)`` on each task."""
  rows = [{'run_id': f'c{k}-{t}', 'config_id': k, 'task': t, 'seed': 0, choice: v,
           'avg': float(scores(k, i)), 'final': 0.0, 'status': 'done'}
          for k, v in enumerate(values) for i, t in enumerate(tasks)]
  return pd.DataFrame(rows)


def evaluate(tmp_path, text, df, resamples=1000, seed=0, min_runs=2):
  path = tmp_path / 'claims.toml'
  path.write_text(text)
  runs, _ = analysis.select_runs(results.clean(df), 'avg')
  prep = analysis.Prepared(runs, 'avg')
  configs = float(runs.groupby('task')['config_id'].nunique().mean())
  return claims.evaluate(claims.load(str(path)), prep, configs, resamples, seed, min_runs)


BETTER = '''[[claim]]
id = "c"
statement = "s"
choice = "gail_reward"
kind = "better"
better = ["airl"]
worse = ["log_d"]
'''


def test_subset_quantile_is_numpys_linear_quantile_of_the_positions_kept():
  rng = np.random.default_rng(0)
  scores = np.sort(rng.normal(size=50))
  positions = rng.integers(-1, 50, (40, 17))  # Repeats (a bootstrap) and -1 (no run).
  got = resampling.subset_quantile(scores, positions, 0.95)
  want = [np.quantile(scores[p[p >= 0]], 0.95) for p in positions]
  np.testing.assert_allclose(got, want)


def test_the_rank_statistic_is_mann_whitney_u_over_its_pairs_ties_half():
  # a = [1, 3, 5, 5], b = [2, 5]: pairs a > b: 3>2, 5>2, 5>2 = 3; ties 5=5 twice = 1; of 8.
  df = table(['airl'] * 4 + ['log_d'] * 2, lambda k, t: [1, 3, 5, 5, 2, 5][k])
  prep = analysis.Prepared(results.clean(df), 'avg')
  data = claims.claim_data(claims.Claim('c', 's', 'gail_reward', 'better', {}), prep, ['hopper'])
  airl, log_d = data.labels.index('airl'), data.labels.index('log_d')
  assert resampling.auc(data.runs.restricted([airl, log_d]))[0] == pytest.approx(4 / 8)


def test_holm_steps_down_and_keeps_the_order():
  # Sorted 0.005 x4, 0.01 x3, 0.03 x2 = 0.06, 0.04 x1 (kept at 0.06). Bonferroni would give
  # [0.04, 0.16, 0.12, 0.02]; Hochberg's step-up [0.03, 0.04, 0.04, 0.02].
  assert verdicts.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_a_p_value_below_what_the_draws_can_count_comes_from_their_normal_fit():
  null = np.random.default_rng(0).normal(0.0, 1.0, 1000)
  # 6 standard deviations out no draw reaches: 1/1001 by count, ~1e-9 by the normal fit.
  z = (6.0 - null.mean()) / null.std()
  assert verdicts._p_ge(null, 6.0) == pytest.approx(0.5 * math.erfc(z / math.sqrt(2)))
  assert verdicts._p_ge(null, 6.0, normal_tail=False) == pytest.approx(1 / 1001)
  # Where enough draws reach it, the count: one standard deviation out, ~0.16.
  count = (1 + (null >= 1.0).sum()) / 1001
  assert verdicts._p_ge(null, 1.0) == pytest.approx(count)


def test_the_permutation_p_value_is_the_exact_share_of_assignments(tmp_path):
  # airl [3, 4], log_d [1, 2]: P95 3.95 - 1.95 = 2.0; of the 6 ways to give two of the four
  # configurations airl, only the observed one reaches 2.0: p = 1/6 (a t-test says 0.02).
  df = table(['airl', 'airl', 'log_d', 'log_d'], lambda k, t: [3, 4, 1, 2][k])
  row = evaluate(tmp_path, BETTER, df, resamples=4000).iloc[0]
  assert row['difference'] == pytest.approx(2.0)
  assert row['p_agree_raw'] == pytest.approx(1 / 6, abs=0.02)


def test_a_configuration_keeps_its_value_on_every_task(tmp_path):
  # Three tasks that are copies of one: the configurations' draws are the same on all three, so
  # the mean over tasks is one task's statistic and the p-value is one task's. Shuffling each
  # task's runs on its own would make three copies look like three times the evidence.
  values = ['airl', 'log_d'] * 6
  score = lambda k, t: (k * 7919 % 13) / 13 + (0.1 if k % 2 == 0 else 0.0)
  one = evaluate(tmp_path, BETTER, table(values, score)).iloc[0]
  three = evaluate(tmp_path, BETTER, table(values, score, ('hopper', 'walker2d', 'ant'))).iloc[0]
  assert three['p_agree_raw'] == pytest.approx(one['p_agree_raw'])
  assert three['ci_low'] == pytest.approx(one['ci_low'])


def normal_table(effects, n=30, noise=0.1, tasks=('hopper', 'walker2d'), seed=0,
                 choice='gail_reward'):
  """n configurations per value (effects: value -> shift), a configuration's score its shift +
  N(0, noise), the same configuration effect on every task plus a little task noise."""
  rng = np.random.default_rng(seed)
  values = [v for v in effects for _ in range(n)]
  base = rng.normal(0, noise, len(values))
  per_task = rng.normal(0, noise / 4, (len(values), len(tasks)))
  return table(values, lambda k, t: 0.5 + effects[values[k]] + base[k] + per_task[k, t], tasks,
               choice)


@pytest.mark.parametrize('airl,verdict', [(0.15, 'agrees'), (-0.15, 'disagrees'),
                                          (0.0, 'not resolved')])
def test_better_agrees_disagrees_or_is_not_resolved_by_a_planted_difference(tmp_path, airl,
                                                                           verdict):
  row = evaluate(tmp_path, BETTER, normal_table({'airl': airl, 'log_d': 0.0})).iloc[0]
  assert row['verdict'] == verdict


SAME = '''tolerance = 0.1
[[claim]]
id = "c"
statement = "s"
choice = "gail_reward"
kind = "{kind}"
'''


@pytest.mark.parametrize('kind,shift,noise,verdict', [
    ('same', 0.0, 0.02, 'agrees'),  # Every pair's 90% interval inside +-0.1.
    ('same', 0.3, 0.02, 'disagrees'),
    ('same', 0.0, 0.3, 'not resolved'),  # Intervals wider than the tolerance.
    ('matters', 0.3, 0.02, 'agrees'),
    ('matters', 0.0, 0.02, 'disagrees'),
    ('matters', 0.06, 0.01, 'disagrees'),  # A real but sub-tolerance difference matters not.
])
def test_same_and_matters_read_equivalence_and_max_t(tmp_path, kind, shift, noise, verdict):
  df = normal_table({'airl': shift, 'log_d': 0.0, 'neg_log_one_minus_d': 0.0}, noise=noise)
  assert evaluate(tmp_path, SAME.format(kind=kind), df).iloc[0]['verdict'] == verdict


def test_same_with_values_reads_only_those(tmp_path):
  df = normal_table({'airl': 0.3, 'log_d': 0.0, 'neg_log_one_minus_d': 0.0}, noise=0.02)
  text = SAME.format(kind='same') + 'values = ["log_d", "neg_log_one_minus_d"]\n'
  row = evaluate(tmp_path, text, df).iloc[0]
  assert row['verdict'] == 'agrees' and 'airl' not in row['figure']


SMALL = BETTER.replace('kind = "better"', 'kind = "small"')


@pytest.mark.parametrize('airl,verdict', [
    (0.02, 'agrees'),  # Within the tolerance and not significantly below.
    (0.4, 'disagrees'),  # A gain, but not a small one.
    (-0.2, 'disagrees'),  # The other way.
])
def test_small_reads_a_gain_within_the_tolerance(tmp_path, airl, verdict):
  df = normal_table({'airl': airl, 'log_d': 0.0}, noise=0.02)
  assert evaluate(tmp_path, 'tolerance = 0.1\n' + SMALL, df).iloc[0]['verdict'] == verdict


DEPENDENT = '''[[claim]]
id = "c"
statement = "s"
choice = "obs_normalization"
kind = "task_dependent"
'''


@pytest.mark.parametrize('walker_fixed,verdict', [(-0.3, 'agrees'), (0.3, 'disagrees'),
                                                  (0.0, 'not resolved')])
def test_task_dependent_needs_a_crossover(tmp_path, walker_fixed, verdict):
  rng = np.random.default_rng(1)
  values = ['fixed', 'online'] * 30
  noise = rng.normal(0, 0.03, (60, 2))
  lead = {0: 0.3, 1: walker_fixed}
  df = table(values, lambda k, t: 0.5 + (lead[t] if values[k] == 'fixed' else 0) + noise[k, t],
             ('hopper', 'walker2d'), 'obs_normalization')
  assert evaluate(tmp_path, DEPENDENT, df).iloc[0]['verdict'] == verdict


def test_holm_runs_over_the_file_and_few_runs_stay_out(tmp_path):
  df = normal_table({'airl': 0.15, 'log_d': 0.0})
  one = evaluate(tmp_path, BETTER, df).iloc[0]
  text = BETTER + BETTER.replace('id = "c"', 'id = "d"') + SAME.format(kind='same').replace(
      'id = "c"', 'id = "e"').replace('tolerance = 0.1\n', '')
  three = evaluate(tmp_path, text, df)
  assert three.loc[0, 'p_agree_raw'] == pytest.approx(one['p_agree_raw'])
  # Alone, its two p-values are corrected together; in the file, all six.
  assert one['p_agree'] == pytest.approx(min(1, 2 * one['p_agree_raw']))
  family = [p for r in three.itertuples() for p in (r.p_agree_raw, r.p_disagree_raw)]
  adjusted = verdicts.holm(family)
  assert list(three['p_agree']) == pytest.approx(adjusted[0::2])
  assert list(three['p_disagree']) == pytest.approx(adjusted[1::2])
  assert three.loc[0, 'p_agree'] > one['p_agree']
  few = evaluate(tmp_path, text, df, min_runs=31)
  assert set(few['verdict']) == {'few runs'} and few['p_agree'].isna().all()
  assert '(unadjusted, on these runs: agrees)' in few.loc[0, 'figure']


def test_the_same_seed_gives_the_same_table_and_another_seed_changes_only_the_draws(tmp_path):
  df = normal_table({'airl': 0.15, 'log_d': 0.0})
  a, b = evaluate(tmp_path, BETTER, df, seed=3), evaluate(tmp_path, BETTER, df, seed=3)
  pd.testing.assert_frame_equal(a, b)
  c = evaluate(tmp_path, BETTER, df, seed=4)
  assert c.loc[0, 'difference'] == a.loc[0, 'difference']
  assert c.loc[0, 'ci_low'] != a.loc[0, 'ci_low']


def test_a_null_gives_a_forbidden_verdict_at_most_at_the_nominal_rate(tmp_path):
  # 60 tables where the choice does nothing; an order claim must neither agree nor disagree.
  # At alpha 0.05 (two-sided after Holm over its two p-values) the expected count is <= 3;
  # 8 or more has probability < 0.01 under a correct test.
  text = BETTER + SAME.format(kind='same').replace('id = "c"', 'id = "e"').replace(
      'tolerance = 0.1\n', '')
  bad = 0
  for seed in range(60):
    t = evaluate(tmp_path, text, normal_table({'airl': 0.0, 'log_d': 0.0}, n=20, seed=seed))
    bad += t.loc[0, 'verdict'] != 'not resolved'
    bad += t.loc[1, 'verdict'] == 'disagrees'
  assert bad < 8


def test_the_stated_configurations_give_the_stated_power(tmp_path):
  # A planted gain the pilot (15 configurations a value) cannot resolve: the median of the
  # configurations it says would resolve it at 80% power; at that many, the claim agrees on
  # about 80% of new tables (between 55% and 97% with 30 tables, if the statement is right).
  planted = {'airl': 0.06, 'log_d': 0.0}
  pilots = [evaluate(tmp_path, BETTER, normal_table(planted, n=15, seed=s)).iloc[0]
            for s in range(15)]
  stated = [p['configs_to_resolve'] for p in pilots if p['verdict'] == 'not resolved']
  n = int(np.median(stated)) // 2  # Configurations per task: half of each value.
  agree = [evaluate(tmp_path, BETTER, normal_table(planted, n=n, seed=100 + s)).iloc[0]['verdict']
           == 'agrees' for s in range(30)]
  assert 0.55 <= np.mean(agree) <= 0.97, (n, np.mean(agree))


@pytest.mark.parametrize('text,message', [
    ('[[claim]]\nid = "c"\nstatement = "s"\nchoice = "gail_reward"\nkind = "worse"\n',
     "kind 'worse'; allowed: better, best_in, small, same, matters, task_dependent"),
    ('[[claim]]\nid = "c"\nstatement = "s"\nchoice = "no_such"\nkind = "same"\n',
     "no choice 'no_such'"),
    (BETTER.replace('"log_d"', '"ln_d"'), "gail_reward has no value 'ln_d'"),
    (BETTER + BETTER, 'the id is used twice'),
    ('claims = []\n', "unknown keys ['claims']"),
    (BETTER + 'values = ["airl", "log_d"]\n', 'optionally quote, given, group'),
    (SAME.format(kind='same') + 'values = ["airl"]\n', 'values must be a list of two or more'),
    ('alpha = 0.7\n', 'alpha must be a number in \\(0, 0.5\\), got 0.7'),
])
def test_a_bad_claims_file_is_one_line_naming_what_is_wrong(tmp_path, text, message):
  path = tmp_path / 'claims.toml'
  path.write_text(text)
  with pytest.raises(claims.ClaimsError, match=message.replace('[', r'\[').replace(']', r'\]')
                     if '\\(' not in message else message):
    claims.load(str(path))


def test_a_claim_on_a_group_the_runs_lack_is_refused_naming_the_groups(tmp_path):
  with pytest.raises(claims.ClaimsError, match="group 'ant', which these runs do not have; "
                                               'they have: Gym, all, hopper'):
    evaluate(tmp_path, BETTER + 'group = "ant"\n', normal_table({'airl': 0, 'log_d': 0},
                                                                tasks=('hopper',)))


@pytest.mark.parametrize('text,figure', [
    (BETTER.replace('"log_d"', '"fairl"'), 'no finished run has fairl'),
    (SAME.format(kind='same') + 'values = ["airl", "fairl"]\n', 'no finished run has fairl'),
])
def test_a_value_without_runs_makes_the_verdict_few_runs_naming_it(tmp_path, text, figure):
  row = evaluate(tmp_path, text, normal_table({'airl': 0, 'log_d': 0})).iloc[0]
  assert row['verdict'] == 'few runs' and row['figure'] == figure


@pytest.mark.parametrize('name', sorted(os.listdir(CLAIMS_DIR)))
def test_every_committed_claims_file_loads_and_reads_choices_its_sweep_samples(name):
  loaded = claims.load(os.path.join(CLAIMS_DIR, name))
  sweep = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', name))
  sampled = set()
  for k in range(sweep.num_configs):
    sampled |= set(sweeps.sample(sweep, k))
  for c in loaded.claims:
    assert c.choice in sampled and (c.given is None or c.given[0] in sampled), c.id


def test_every_claim_of_the_main_experiment_quotes_the_paper():
  paper = os.path.join(config.REPO_ROOT, '..', 'shared', 'paper',
                       'what-matters-for-adversarial-imitation-learning.tex')
  if not os.path.exists(paper):
    pytest.skip('the paper (../shared/paper) is not beside this checkout')
  with open(paper) as f:
    paper = ' '.join(f.read().split())
  for c in claims.load(os.path.join(CLAIMS_DIR, 'main_gym.toml')).claims:
    assert c.quote and ' '.join(c.quote.split()) in paper, c.id
