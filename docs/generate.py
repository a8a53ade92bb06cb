"""Writes the tables of README.md and docs/ from the committed result files.

  python docs/generate.py           # rewrite every generated block in place
  python docs/generate.py --check   # list the stale blocks and exit 1 (tests/test_docs.py)

A block is the lines between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``; NAME
is a function of BLOCKS, which reads only committed files (``bench/results/``, the registry), so
a figure in a table is the figure in its file. Prose around a table quotes the same files.
"""
import csv
import functools
import glob
import io
import json
import math
import os
import re
import sys
import tarfile
import tomllib

import numpy as np
import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from ailgin.commands import choices  # pylint: disable=wrong-import-position
from ailgin.study import results, sweeps  # pylint: disable=wrong-import-position

STUDY = os.path.join(ROOT, 'bench', 'results', 'study')
PAGES = ['README.md'] + sorted(os.path.relpath(p, ROOT) for p in glob.glob(
    os.path.join(ROOT, 'docs', '**', '*.md'), recursive=True))
BLOCK = re.compile(r'(<!-- generated: (\w+) -->\n)(.*?)(<!-- end generated -->)', re.S)


def num(x, digits=2):
  """A figure as the pages write it: fixed decimals, a true minus sign, — where undefined."""
  return '—' if x != x else f'{x:.{digits}f}'.replace('-', '−')


def per_seed(values, fmt=num):
  return ' / '.join(fmt(v) for v in values)


def kilo(step):
  return f'{int(step) / 1e6:.3g}M' if int(step) >= 1000000 else f'{int(step) // 1000}k'


def table(headers, rows):
  lines = ['| ' + ' | '.join(headers) + ' |', '|' + '---|' * len(headers)]
  return '\n'.join(lines + ['| ' + ' | '.join(str(c) for c in r) + ' |' for r in rows])


def study(*names, reruns=False):
  """The exports of the named studies as ailgin-analyze reads them (choices as strings; with
  ``reruns``, a later export's runs replace the earlier ones'), ordered by seed."""
  paths = [os.path.join(STUDY, name, 'results.csv') for name in names]
  return results.read_results(paths, reruns).sort_values('seed', kind='stable')


def curve(run, prefix='norm_eval'):
  """A run's ``<prefix>_<i>`` values in evaluation order."""
  return run[results.eval_columns(run.to_frame().T, prefix + '_')].to_numpy(float)


def learning_rate_is(runs, lr):
  return np.isclose(runs.gail_discriminator_learning_rate.astype(float), lr)


REWARDS = [('neg_log_one_minus_d', '−ln(1−D)'), ('airl', 'AIRL'), ('log_d', 'ln D'),
           ('fairl', 'FAIRL')]


def reward_absorbing_runs():
  return study('reward_absorbing_hopper', 'reward_absorbing_with_absorbing', reruns=True)


def reward_absorbing():
  runs, rows = reward_absorbing_runs(), []
  for absorbing in (False, True):
    for value, label in REWARDS:
      cell = runs[(runs.gail_reward == value) & (runs.explicit_absorbing_state == str(absorbing))]
      rows.append([label, absorbing, per_seed(cell['final']), per_seed(cell['avg']),
                   per_seed(cell['ep_len_9'], lambda v: f'{v:.0f}')])
  return table(['C30 reward', 'C32 absorbing', 'final normalized return (per seed)',
                'area under the curve (per seed)', 'training-episode length at 100k'], rows)


NORMALIZATIONS = ['none', 'fixed', 'online']


def obs_normalization():
  runs = study('obs_normalization_hopper')
  out = os.path.join(STUDY, 'obs_normalization_hopper')
  iqm = pd.read_csv(os.path.join(out, 'iqm.csv')).query("group == 'all'").set_index('value')
  p95 = pd.read_csv(os.path.join(out, 'percentiles.csv')).query(
      "group == 'hopper'").set_index('value')
  rows = []
  for mode in NORMALIZATIONS:
    cell = runs[runs.obs_normalization == mode]
    lowest = [curve(r)[curve(r, 'step') >= 60000].min() for _, r in cell.iterrows()]
    i, p = iqm.loc[mode], p95.loc[mode]
    rows.append([mode, per_seed(cell['avg']), num(cell['avg'].mean()),
                 f'{num(i.iqm)} [{num(i.ci_low)}, {num(i.ci_high)}]',
                 f'{num(p.p95_all)}; {num(p.p95_mean)} ± {num(p.p95_std)}',
                 per_seed(cell['final']), per_seed(lowest)])
  return table(['C55', 'area under the curve (per seed)', 'mean', 'IQM [95% CI]',
                '95th percentile (all runs; mean ± std over halves)', 'final (per seed)',
                'lowest evaluation from 60k (per seed)'], rows)


REGULARIZERS = [('none', 1e-6), ('none', 3e-5), ('gp', 3e-5), ('spectral_norm', 3e-5),
                ('mixup', 3e-5), ('pugail', 1e-6), ('pugail', 3e-5), ('dropout', 3e-5),
                ('weight_decay', 3e-5), ('entropy', 1e-6), ('entropy', 3e-5)]
REGULARIZER_LABELS = {'none': 'none', 'gp': 'GP', 'spectral_norm': 'spectral norm',
                      'mixup': 'mixup', 'pugail': 'PUGAIL', 'dropout': 'dropout',
                      'weight_decay': 'weight decay', 'entropy': 'entropy'}


def regularizer_runs():
  return study('regularizers_hopper', 'regularizers_hopper_none_lr',
               'regularizers_hopper_pugail_entropy_lr')


def regularizers():
  runs, rows = regularizer_runs(), []
  for reg, lr in REGULARIZERS:
    cell = runs[(runs.regularizer == reg) & learning_rate_is(runs, lr)]
    first, lowest = [], []
    for _, r in cell.iterrows():
      evals, steps = curve(r), curve(r, 'step')
      hit = np.flatnonzero(evals >= 0.9)
      first.append(kilo(steps[hit[0]]) if hit.size else '—')
      lowest.append(num(evals[hit[0]:].min()) if hit.size else '—')
    rows.append([REGULARIZER_LABELS[reg], f'{lr:.0e}'.replace('e-0', 'e-'), per_seed(cell['avg']),
                 num(cell['avg'].mean()), per_seed(cell['final']), ' / '.join(first),
                 ' / '.join(lowest), per_seed(cell['ep_len_9'], lambda v: f'{v:.0f}')])
  return table(['C45', 'C42', 'area under the curve (per seed)', 'mean', 'final (per seed)',
                'first ≥ 0.9 (per seed)', 'lowest evaluation from then on',
                'training-episode length at 200k'], rows)


LEARNING_CHECKS = ['hopper', 'hopper-td3', 'hopper-d4pg', 'hopper-ppo', 'walker2d', 'half_cheetah',
                   'ant', 'humanoid']
TASK_IDS = {'hopper': 'Hopper-v5', 'walker2d': 'Walker2d-v5', 'half_cheetah': 'HalfCheetah-v5',
            'ant': 'Ant-v5', 'humanoid': 'Humanoid-v5'}


def learning_check(name):
  with open(os.path.join(ROOT, 'bench', 'results', f'learning-{name}.json')) as f:
    return json.load(f)


def learning_checks():
  rows = []
  for name in LEARNING_CHECKS:
    check = learning_check(name)
    for run in check['runs']:
      evals, steps = np.array(run['normalized_evals']), np.array(run['env_steps'])
      hit = np.flatnonzero(evals >= 0.8)
      rows.append([f"{TASK_IDS[check['task']]}, {check['algorithm'].upper()}", run['seed'],
                   f"≥ 0.8 by {kilo(check['num_env_steps'])}",
                   ' '.join(num(e) for e in evals)
                   + ('' if run['finished'] else f" (stopped at {kilo(run['env_steps_done'])})"),
                   f'{num(evals.max())} at {kilo(steps[evals.argmax()])}',
                   kilo(steps[hit[0]]) if hit.size else '—', run.get('obs_normalization', '—'),
                   'yes' if run['reached_target'] else 'no' if run['finished'] else 'not yet'])
  return table(['check', 'seed', 'target', 'normalized evaluations (of 10 episodes each, evenly '
                'spaced)', 'best', 'first ≥ 0.8', 'C55', 'passed'], rows)


def learning_ppo_curve():
  """Hopper's PPO check per evaluation: the score, the mean length of the training episodes since
  the evaluation before, and the rewards of ordinary and absorbing transitions at the training
  curve's last point before it."""
  run = learning_check('hopper-ppo')['runs'][0]
  rows = []
  for step, norm, length in zip(run['env_steps'], run['normalized_evals'],
                                run['train_episode_lengths']):
    point = [p for p in run['train_curve'] if p['step'] <= step][-1]
    rows.append((kilo(step), num(norm), f'{length:.0f}', kilo(point['step']),
                 num(point['reward_ordinary']), num(point['reward_absorbing'])))
  return table(['env steps', 'normalized evaluation', 'training-episode length since the last',
                'curve point', 'reward, ordinary', 'reward, absorbing'], rows)


def headline():
  ra = reward_absorbing_runs()
  area = lambda v, a: ra[(ra.gail_reward == v)
                         & (ra.explicit_absorbing_state == str(a))]['avg'].mean()
  on = ' / '.join(num(area(v, True)) for v, _ in REWARDS[:3])
  off = ' / '.join(num(area(v, False)) for v, _ in REWARDS[:3])
  on_runs = study('obs_normalization_hopper')
  norm = ', '.join(f'{m} {num(on_runs[on_runs.obs_normalization == m]["avg"].mean())}'
                   for m in ('fixed', 'online', 'none'))
  rr = regularizer_runs()
  reg = lambda r, lr: num(rr[(rr.regularizer == r) & learning_rate_is(rr, lr)]['avg'].mean())
  passed = [learning_check(n) for n in LEARNING_CHECKS]
  rows = [
      ['Reward function × absorbing state (Hopper-v5, 2 seeds, 100k)',
       f'area under the curve, −ln(1−D) / AIRL / ln D: {on} with the absorbing state, {off} '
       'without', 'without it, −ln(1−D) ≫ ln D (a reward bias); with it the gap closes, AIRL '
       'best', '[page](docs/findings/reward-absorbing.md)'],
      ['Observation normalization (Hopper-v5, 3 seeds, 200k)', f'area: {norm}',
       'strong effect, best mode task dependent', '[page](docs/findings/obs-normalization.md)'],
      ['Regularizers at their best C42 (Hopper-v5, 2 seeds, 200k)',
       f"area: mixup {reg('mixup', 3e-5)}, spectral norm {reg('spectral_norm', 3e-5)}, none "
       f"{reg('none', 3e-5)}, GP {reg('gp', 3e-5)}; none / PUGAIL / entropy at 1e-6: "
       f"{reg('none', 1e-6)} / {reg('pugail', 1e-6)} / {reg('entropy', 1e-6)}",
       'minor gains on the easy tasks; none / PUGAIL / entropy best at low C42',
       '[page](docs/findings/regularizers.md)'],
      ['Learning checks (best configuration)',
       f"{sum(c['passed'] for c in passed)} of {len(passed)} passed: "
       + ', '.join(f"{TASK_IDS[c['task']]} {c['algorithm'].upper()}" for c in passed),
       'the best configuration imitates every Gym task', '[page](docs/learning-checks.md)'],
  ]
  return table(['finding', "ailgin's figure", "the paper's claim", 'details'], rows)


def bench_results(name):
  with open(os.path.join(ROOT, 'bench', 'results', f'{name}-cpu.json')) as f:
    return json.load(f)


def throughput():
  data = bench_results('throughput')
  rows = [[r['algorithm'].upper(), r['task'], f"`{r.get('command', data['command'])}`",
           f"{r['env_steps_per_sec']:.1f}", f"{r['update_call_ms']:.1f}",
           num(r['update_fraction_of_roofline']), num(r['loop_fraction_of_roofline'])]
          for r in data['results']]
  return table(['C8', 'task', 'command', 'env steps/s', 'one update call (ms)',
                'update / roofline', 'loop / roofline'], rows) + (
      f"\n\n{data['machine']}, {data['date']}; rows with their own command ran pinned to a core.")


def analysis_bench():
  data = bench_results('analysis')
  rows = [[f"{r['runs']:,}", r['choices'], r['tasks'], f"{r['analysis_s']:.0f}",
           f"{r['stages_s'].get('figures_and_report', 0):.0f}", f"`{r['command']}`"]
          for r in data['results']]
  return table(['runs', 'choices', 'tasks', 'analysis (s)', 'of which figures and report (s)',
                'command'], rows) + f"\n\n{data['machine']}, {data['date']}."


def main_gym_calibration():
  """bench/calibration.py's figures (bench/results/calibration-cpu.json): the rate of verdicts a
  null must not give, the stability over resampling seeds, and the time."""
  data = bench_results('calibration')
  null, stab, syn = data['null'], data['stability'], data['synthetic']
  per_claim = ', '.join(f'{c} {r:.2f}' for c, r in null['per_claim'].items() if r) or 'none'
  rows = [
      ('forbidden verdicts on full nulls (of the verdicts read)',
       f"{null['forbidden_rate']:.4f} ({null['verdicts_read']:,} verdicts, {null['nulls']} nulls)"),
      ('nulls with any forbidden verdict (familywise, alpha 0.05)',
       f"{null['familywise_rate']:.2f}"),
      ('claims with a forbidden verdict on some null (their rate)', per_claim),
      (f"verdicts that changed over {len(next(iter(stab['verdicts'].values())))} resampling "
       'seeds', ', '.join(stab['changed']) or 'none'),
      ('marked on the line on some seed', ', '.join(stab['on_the_line']) or 'none'),
      (f"seconds for the claims of the {data['runs']} runs", f"{data['seconds_real']:.1f}"),
      (f"seconds for the claims of the synthetic table ({syn['runs']:,} runs)",
       f"{syn['seconds']:.0f}"),
  ]
  return table(['', f"{data['resamples']:,} resamples a claim"], rows) + (
      f"\n\n`{data['command']}`, {data['machine']}, {data['date']}.")


def choices_reference():
  return choices.render(choices.rows(), 'markdown', None)


def choices_main():
  return choices.render(choices.rows(), 'markdown', 'main')


MAIN_GYM_TASKS = ['hopper', 'walker2d', 'half_cheetah']
GRID = 'regularizer_lr_hopper'


def _csv(name, file):
  return pd.read_csv(os.path.join(STUDY, name, file), keep_default_na=False, na_values=[''])


def main_gym_status():
  """Runs finished per task of the committed export, of the runs the sweep file plans a task,
  and their scores."""
  runs = study('main_gym')
  sweep = sweeps.load(os.path.join(ROOT, 'launch', 'sweeps', 'main_gym.toml'))
  planned = sweep.num_configs * len(sweep.seeds)
  rows = []
  for task in MAIN_GYM_TASKS:
    t = runs[runs['task'] == task]
    done = t[t['status'] == 'done']
    rows.append((TASK_IDS[task], f'{len(done)} of {planned}',
                 num(done['avg'].mean()) if len(done) else '',
                 num(done['avg'].max()) if len(done) else '',
                 num(done['final'].mean()) if len(done) else ''))
  return table(['task', 'runs finished', 'mean area under the curve', 'best area',
                'mean final'], rows)


def _p(x):
  return '' if x == '' else f'{float(x):.3f}'


def _configs(r):
  """'N (as verdict)' for a claim not resolved: the configurations per task at 80% power."""
  if r.verdict != 'not resolved' or r.configs_to_resolve == '':
    return ''
  n = float(r.configs_to_resolve)
  return ('none would (its estimate sits on the bound)' if math.isinf(n) else
          f'{n:,.0f} ({r.resolves_as})')


def claims_table(name):
  """The verdict of every claim of a study's claims file (claims.csv of ailgin-analyze): its
  figure, the Holm-adjusted p-values, the rank test's second opinion and, where not resolved,
  the configurations per task that would resolve it."""
  t = pd.read_csv(os.path.join(STUDY, name, 'claims.csv'), keep_default_na=False, dtype=str)
  rows = [[r.id, r.statement + (f' (given {r.given})' if r.given else ''),
           f'**{r.verdict}**' + (' (on the line)' if r.on_the_line == 'True' else ''),
           r.figure.replace('-', '−'), f'{_p(r.p_agree)} / {_p(r.p_disagree)}',
           r.rank_figure + (' — differs' if r.second_opinion_differs == 'True' else ''),
           r.min_runs_per_value, _configs(r)]
          for r in t.itertuples()]
  return table(['claim', 'statement', 'verdict', 'figure (90% interval)',
                'p agrees / disagrees (Holm)', 'rank test (second opinion)',
                'fewest runs of a value', 'configurations per task to resolve (80% power)'],
               rows)


def unaddressed_table(name):
  with open(os.path.join(ROOT, 'launch', 'claims', f'{name}.toml'), 'rb') as f:
    data = tomllib.load(f)
  return table(['statement', 'why not here'],
               [(u['statement'], u['why']) for u in data.get('unaddressed', [])])


def main_gym_claims():
  return claims_table('main_gym')


def main_gym_percentiles():
  """The conditional 95th percentile of each value of each claim's choice, over the three tasks
  and on each: of all its runs (what the claims read), then mean ± std over random halves (the
  paper's error bars), and the runs."""
  t = _csv('main_gym', 'percentiles.csv')
  groups = ['all'] + MAIN_GYM_TASKS

  def cell(rows, group):
    if group not in rows.index:
      return ''
    r = rows.loc[group]
    return (f'{num(r.p95_all)}; {num(r.p95_mean)} ± {num(r.p95_std)}'
            if r.p95_mean == r.p95_mean else '—') + f' ({r.n_runs})'

  rows = []
  for choice in dict.fromkeys(_csv('main_gym', 'claims.csv')['choice']):
    c = t[t['choice'] == choice]
    for value in dict.fromkeys(c['value']):
      v = c[c['value'] == value].set_index('group')
      rows.append([choice, value] + [cell(v, g) for g in groups])
  return table(['choice', 'value', 'all three tasks'] + [TASK_IDS[g] for g in MAIN_GYM_TASKS],
               rows)


def main_gym_verdicts():
  """The claims by verdict: how many, and which."""
  t = _csv('main_gym', 'claims.csv')
  rows = [(f'**{v}**', int((t['verdict'] == v).sum()),
           ', '.join(t.loc[t['verdict'] == v, 'id']))
          for v in ('agrees', 'disagrees', 'not resolved', 'few runs')]
  return table(['verdict', 'claims', 'which'], rows)


def _without_absorbing(runs, task):
  done = runs[(runs['status'] == 'done') & (runs['task'] == task)]
  return done[done['explicit_absorbing_state'] == 'False']


def main_gym_reward_bias():
  """Per reward on Hopper and Walker2d without the absorbing state: the runs' areas, how many
  fell (area at most 0.10) and the median training-episode length at 100k."""
  runs = study('main_gym')
  rows = []
  for task in ('hopper', 'walker2d'):
    t = _without_absorbing(runs, task)
    for reward, r in t.groupby('gail_reward'):
      rows.append((TASK_IDS[task], reward, len(r), f'{num(r.avg.min())} to {num(r.avg.max())}',
                   num(r.avg.median()), int((r.avg <= 0.10).sum()),
                   f'{r.ep_len_9.median():.0f}'))
  return table(['task', 'C32 reward', 'runs', 'areas', 'median area', 'areas <= 0.10',
                'median training-episode length at 100k'], rows)


@functools.lru_cache(maxsize=None)
def open_archive(path):
  return tarfile.open(path)


def run_file(sweep, run_id, name):
  """A run's file from the sweep's portable copy, kept as SWEEP.tar.gz and its later parts
  SWEEP.part<k>.tar.gz (bench/runs/README.md)."""
  member = f'runs/{run_id}/{name}'
  parts = sorted(glob.glob(os.path.join(ROOT, 'bench', 'runs', 'sweeps', f'{sweep}.part*.tar.gz')))
  for path in [os.path.join(ROOT, 'bench', 'runs', 'sweeps', f'{sweep}.tar.gz')] + parts:
    archive = open_archive(path)
    if member in archive.getnames():
      return archive.extractfile(member)
  raise FileNotFoundError(f'{member} is in no part of the portable copy of {sweep}')


def main_gym_falls():
  """The runs with the absorbing state that fell on Hopper or Walker2d (training episodes under
  20 steps at 100k), and what their discriminators paid at 100k (their train.csv in the portable
  copy's archive, as bench/rewards.py reads it)."""
  runs = study('main_gym')
  fell = runs[(runs['status'] == 'done') & runs['task'].isin(['hopper', 'walker2d'])
              & (runs['explicit_absorbing_state'] == 'True') & (runs['ep_len_9'] < 20)]
  rows = []
  for r in fell.sort_values(['config_id', 'task']).itertuples():
    last = list(csv.DictReader(io.TextIOWrapper(run_file('main_gym', r.run_id, 'train.csv'))))[-1]
    rows.append((r.config_id, TASK_IDS[r.task], r.gail_reward, REGULARIZER_LABELS[r.regularizer],
                 r.gail_discriminator_learning_rate, num(r.avg), f'{r.ep_len_9:.0f}',
                 num(float(last['reward_absorbing']), 3), num(float(last['reward_ordinary']), 3),
                 num(float(last['disc_accuracy']))))
  return table(['configuration', 'task', 'C32 reward', 'C45', 'C42', 'area',
                'training-episode length at 100k', 'reward of the absorbing state',
                'of the ordinary states', 'discriminator accuracy'], rows)


def main_gym_unaddressed():
  return unaddressed_table('main_gym')


def grid_cells():
  """Each C45 x C42 cell of the grid (its sweep file's values): its finished runs' areas, finals,
  episode lengths."""
  values = sweeps.load(os.path.join(ROOT, 'launch', 'sweeps', f'{GRID}.toml')).value_sets
  runs = study(GRID)
  runs = runs[runs['status'] == 'done']
  rows = []
  for reg in values['regularizer']:
    for lr in values['gail_discriminator_learning_rate']:
      cell = runs[(runs.regularizer == reg) & learning_rate_is(runs, lr)]
      rows.append([REGULARIZER_LABELS[reg], f'{lr:.0e}'.replace('e-0', 'e-'), len(cell),
                   per_seed(cell['avg']), num(cell['avg'].mean()), per_seed(cell['final']),
                   per_seed(cell['ep_len_9'], lambda v: f'{v:.0f}')])
  return table(['C45', 'C42', 'runs', 'area under the curve (per seed)', 'mean',
                'final (per seed)', 'training-episode length at 100k'], rows)


def grid_rewards():
  """Each grid run's discriminator at 100k env steps (rewards.csv, from bench/rewards.py): the
  mean reward of the absorbing state and of the ordinary states, and its accuracy, per seed."""
  rewards = pd.read_csv(os.path.join(STUDY, GRID, 'rewards.csv'))
  rewards = rewards[rewards['step'] == 100000].set_index('run')
  values = sweeps.load(os.path.join(ROOT, 'launch', 'sweeps', f'{GRID}.toml')).value_sets
  runs = study(GRID)
  rows = []
  for reg in values['regularizer']:
    for lr in values['gail_discriminator_learning_rate']:
      cell = runs[(runs.regularizer == reg) & learning_rate_is(runs, lr)]
      at = [rewards.loc[f'{GRID}/runs/{r}'] for r in cell['run_id']]
      rows.append([REGULARIZER_LABELS[reg], f'{lr:.0e}'.replace('e-0', 'e-')]
                  + [' / '.join(num(float(a[k]), d) for a in at)
                     for k, d in (('reward_absorbing', 1), ('reward_ordinary', 1),
                                  ('disc_accuracy', 2))])
  return table(['C45', 'C42', 'reward of the absorbing state (per seed)',
                'of the ordinary states', 'discriminator accuracy'], rows)


def grid_claims():
  return claims_table(GRID)


def grid_unaddressed():
  return unaddressed_table(GRID)


BLOCKS = {f.__name__: f for f in (reward_absorbing, obs_normalization, regularizers,
                                  learning_checks, learning_ppo_curve, headline, throughput,
                                  analysis_bench, choices_reference, choices_main, main_gym_status,
                                  main_gym_claims, main_gym_percentiles, main_gym_unaddressed,
                                  main_gym_verdicts, main_gym_reward_bias, main_gym_falls,
                                  main_gym_calibration,
                                  grid_cells, grid_claims, grid_unaddressed, grid_rewards)}


def render(text, path):
  def fill(m):
    if m.group(2) not in BLOCKS:
      raise KeyError(f'{path}: no generator named {m.group(2)!r}; known: {sorted(BLOCKS)}')
    return m.group(1) + BLOCKS[m.group(2)]() + '\n' + m.group(4)
  return BLOCK.sub(fill, text)


def stale():
  """The (page, block) pairs whose text differs from what the files give now."""
  out = []
  for page in PAGES:
    with open(os.path.join(ROOT, page)) as f:
      text = f.read()
    fresh = render(text, page)
    if fresh != text:
      out += [(page, m.group(2)) for m, n in zip(BLOCK.finditer(text), BLOCK.finditer(fresh))
              if m.group(0) != n.group(0)]
  return out


def main(argv):
  if '--check' in argv:
    bad = stale()
    for page, name in bad:
      print(f'{page}: block {name} is stale: python docs/generate.py rewrites it')
    return 1 if bad else 0
  for page in PAGES:
    path = os.path.join(ROOT, page)
    with open(path) as f:
      text = f.read()
    fresh = render(text, page)
    if fresh != text:
      with open(path, 'w') as f:
        f.write(fresh)
      print(f'wrote {page}')
  return 0


if __name__ == '__main__':
  sys.exit(main(sys.argv[1:]))
