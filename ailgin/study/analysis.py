"""The paper's analysis of a sweep (Sec. 2 "Analysis", App. F-H) and more, as a library.

Input: the table of ``ailgin-sweep --export`` as ailgin.study.results reads it: one row per run with
``run_id, config_id, task, seed``, one column per sampled choice (empty where inactive),
``eval_*``/``norm_eval_*``, ``avg`` and ``final`` (normalized: 0 = random policy, 1 = expert,
not clipped) and ``status``. A table with ``avg``/``final`` and no evaluations is valid too.

All statistics work per task on the runs where a choice is active, then average per-task
figures over task groups (GROUPS). Everything random (halves, bootstrap) is seeded.

- ``conditional_percentile``: the 95th percentile (linear interpolation) of the score per value,
  on all runs (``p95_all``) and on ``num_halves`` random halves of each task's runs (mean, std).
- ``top_ratio``: frequency of a value among the top 5% of a task's active runs over its
  frequency among all of them. The top 5% are the runs scoring at least the k-th best score,
  k = ceil(0.05 n), so runs tied with the k-th best are all in.
- ``quantile_table``: 90/95/99% quantiles and max of ``final`` and ``avg`` per task.
- ``interaction``: the conditional percentile of choice A x choice B.
- Beyond the paper: ``iqm`` (interquartile mean, the 25% trimmed mean of rliable, with a
  stratified bootstrap interval: runs resampled within each task), ``expected_best`` (expected
  maximum score of k configurations drawn at random), ``importance`` (spread of the
  conditional percentile across values) and ``strongest_interactions`` (departure from
  additivity of the two-choice percentile table).
"""
import math
import warnings
import zlib
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd

from ailgin.study import results
from ailgin.study.results import ResultsError

GYM = ('hopper', 'half_cheetah', 'walker2d', 'ant', 'humanoid')
ADROIT_EXPERT = ('door_expert', 'hammer_expert')
ADROIT_HUMAN = ('door_human', 'hammer_human')
GROUPS = {'Gym': GYM, 'Adroit': ('pen_expert',) + ADROIT_EXPERT + ADROIT_HUMAN,
          'Adroit-expert': ADROIT_EXPERT, 'Adroit-human': ADROIT_HUMAN}
FAILED = ('exclude', 'zero')
INTERACTION_COLUMNS = ['choice_a', 'value_a', 'choice_b', 'value_b', 'group', 'p95_all',
                       'p95_mean', 'p95_std', 'n_runs', 'few_runs']


def select_runs(df: pd.DataFrame, score: str = 'avg', failed: str = 'exclude') -> pd.DataFrame:
  """The runs analysed and a count of what was left out.

  ``failed``: 'exclude' drops runs whose status is not 'done'; 'zero' scores them 0 (the
  random policy). Finished runs without the score (a normalized one of a task without an expert
  score) are always dropped and counted. With a raw score (RAW_SCORES) the curves
  (``norm_eval_*``) are the raw returns.
  """
  if score not in results.SCORES:
    raise ResultsError(f'Unknown score {score!r}; allowed: {results.SCORES}')
  if failed not in FAILED:
    raise ResultsError(f'Unknown failed-run treatment {failed!r}; allowed: {FAILED}')
  if failed == 'zero' and score in results.RAW_SCORES:
    raise ResultsError(f'failed=zero scores a failed run as the random policy, which a raw score '
                       f'({score}) does not know; use failed=exclude.')
  done = df['status'] == 'done'
  out = df.copy()
  if score in results.RAW_SCORES:  # The curves follow the score: raw returns.
    for col in results.eval_columns(out, 'norm_eval_'):
      out = out.drop(columns=col)
    for col in results.eval_columns(out, 'eval_'):
      out[f'norm_{col}'] = out[col]
  if failed == 'zero':
    out.loc[~done, score] = 0.0
  else:
    out = out[done]
  unscored = out[score].isna()
  counts = {'runs': len(df), 'not_done': int((~done).sum()), 'unscored': int(unscored.sum()),
            'analysed': int((~unscored).sum()), 'failed_treatment': failed}
  return out[~unscored].reset_index(drop=True), counts


def task_groups(tasks: Sequence[str]) -> Dict[str, Tuple[str, ...]]:
  """Group name -> tasks present: 'all', then the paper's groups that have a task here."""
  groups = {'all': tuple(tasks)}
  for name, members in GROUPS.items():
    present = tuple(t for t in members if t in tasks)
    if present:
      groups[name] = present
  return groups


def _value_order(values):
  try:
    return sorted(values, key=float)
  except ValueError:
    return sorted(values)


def interpolated_quantile(sorted_scores: np.ndarray, q: float) -> float:
  """Quantile ``q`` of ascending scores by linear interpolation (numpy's default method)."""
  n = len(sorted_scores)
  if n == 0:
    return math.nan
  h = (n - 1) * q
  lo = int(math.floor(h))
  hi = min(lo + 1, n - 1)
  return float(sorted_scores[lo] + (h - lo) * (sorted_scores[hi] - sorted_scores[lo]))


class Prepared:
  """Per task: scores in ascending order and the choice values of those runs as codes.

  ``codes[task]`` is [n, num_choices] int16, -1 where the choice is inactive; ``values[j]``
  lists the value strings of choice j in order (numeric order where they are numbers);
  ``config_ids[task]`` and ``seeds[task]`` the runs' configurations and seeds (a run of its
  own where the table has none).
  """

  def __init__(self, runs: pd.DataFrame, score: str, choices: Optional[Sequence[str]] = None):
    self.score = score
    self.choices = list(choices if choices is not None else results.choice_columns(runs))
    unknown = [c for c in self.choices if c not in runs.columns]
    if unknown:
      raise ResultsError(f'No column {unknown} in the results; choices: '
                         f'{results.choice_columns(runs)}')
    self.values = []
    for c in self.choices:
      present = set(runs[c].unique()) - {''}
      self.values.append(_value_order(present))
    self.tasks = sorted(runs['task'].unique())
    self.groups = task_groups(self.tasks)
    self.scores, self.codes, self.config_ids, self.seeds = {}, {}, {}, {}
    for task, sub in runs.groupby('task', sort=True):
      order = np.argsort(sub[score].to_numpy(), kind='stable')
      sub = sub.iloc[order]
      self.scores[task] = sub[score].to_numpy(np.float64)
      # Each run's configuration (a run of its own where the table names none).
      ids = sub['config_id'] if 'config_id' in sub else sub['run_id'] if 'run_id' in sub else None
      self.config_ids[task] = (ids.astype(str).to_numpy() if ids is not None else
                               np.array([f'{task}/{i}' for i in sub.index]))
      self.seeds[task] = (sub['seed'].astype(str).to_numpy() if 'seed' in sub else
                          np.array([str(i) for i in sub.index]))
      codes = np.full((len(sub), len(self.choices)), -1, np.int16)
      for j, c in enumerate(self.choices):  # '' (inactive) is not a value: code -1.
        codes[:, j] = pd.Index(self.values[j], dtype=object).get_indexer(sub[c])
      self.codes[task] = codes

  def column(self, task: str, j: int) -> np.ndarray:
    return self.codes[task][:, j]

  def combined(self, task: str, ja: int, jb: int) -> np.ndarray:
    """Codes of the pair (A, B) as one choice: a * len(B) + b where both are active."""
    a, b = self.codes[task][:, ja].astype(np.int32), self.codes[task][:, jb].astype(np.int32)
    return np.where((a >= 0) & (b >= 0), a * len(self.values[jb]) + b, -1)


def grouped_quantiles(scores: np.ndarray, codes: np.ndarray, num_values: int, q: float,
                      order: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
  """Quantile ``q`` of ``scores`` (ascending) per code 0..num_values-1 and the counts.

  ``order`` may be a precomputed stable argsort of ``codes``; the scores within each code
  then stay ascending, so each quantile is read off by position.
  """
  if order is None:
    order = np.argsort(codes, kind='stable')
  c = codes[order]
  s = scores[order]
  keep = c >= 0
  c, s = c[keep], s[keep]
  counts = np.bincount(c, minlength=num_values)[:num_values]
  start = np.concatenate([[0], np.cumsum(counts)[:-1]])
  h = (counts - 1) * q
  lo = np.floor(np.maximum(h, 0)).astype(np.int64)
  hi = np.minimum(lo + 1, np.maximum(counts - 1, 0))
  out = np.full(num_values, np.nan)
  ok = counts > 0
  a, b = s[(start + lo)[ok]], s[(start + hi)[ok]]
  out[ok] = a + (h[ok] - lo[ok]) * (b - a)
  return out, counts


def _halves(prep, num_halves, seed):
  """``num_halves`` masks per task, each keeping floor(n / 2) of its runs at random."""
  rng = np.random.default_rng(seed)
  masks = {t: [] for t in prep.tasks}
  for _ in range(num_halves):
    for t in prep.tasks:
      n = len(prep.scores[t])
      m = np.zeros(n, bool)
      m[rng.choice(n, n // 2, replace=False)] = True
      masks[t].append(m)
  return masks


def _nanmean(x, axis=0):
  """Mean ignoring nan, nan (without a warning) where all are nan."""
  with warnings.catch_warnings():
    warnings.simplefilter('ignore', RuntimeWarning)
    return np.nanmean(x, axis=axis)


def _percentile_rows(prep, num_values, codes_fn, q, masks, min_runs):
  """Rows of the conditional percentile for one (possibly combined) choice.

  ``codes_fn(task)`` gives the codes of the runs of ``task``; returns per-value arrays
  {task or group: (p_all, p_mean, p_std, n, few)}, p_mean and p_std over the halves. p_std is
  nan where a task of the group has a single run of the value: every half that holds the run
  gives its score, so the halves have no spread to read.
  """
  per_task = {}
  for t in prep.tasks:
    codes = codes_fn(t)
    order = np.argsort(codes, kind='stable')
    p_all, n = grouped_quantiles(prep.scores[t], codes, num_values, q, order)
    halves = []
    for m in masks[t]:
      sub_order = order[m[order]]
      remap = np.cumsum(m) - 1  # Positions of the kept runs in the masked arrays.
      halves.append(grouped_quantiles(prep.scores[t][m], codes[m], num_values, q,
                                      remap[sub_order])[0])
    per_task[t] = (p_all, np.array(halves).reshape(len(masks[t]), num_values), n)
  out = {}
  for g, members in [(t, (t,)) for t in prep.tasks] + list(prep.groups.items()):
    counts = np.array([per_task[t][2] for t in members])
    p_all = _nanmean(np.array([per_task[t][0] for t in members]))
    halves = _nanmean(np.array([per_task[t][1] for t in members]))
    with warnings.catch_warnings():
      warnings.simplefilter('ignore', RuntimeWarning)
      mean, std = np.nanmean(halves, axis=0), np.nanstd(halves, axis=0)
    std[np.any(counts == 1, axis=0)] = np.nan
    out[g] = (p_all, mean, std, counts.sum(axis=0), np.any(counts < min_runs, axis=0))
  return out


def conditional_percentile(prep: Prepared, q: float = 0.95, num_halves: int = 20, seed: int = 0,
                           min_runs: int = 20, progress: Optional[Callable] = None) -> pd.DataFrame:
  """The paper's conditional 95th percentile of every choice.

  Columns: choice, value, group (a task or a task group), p95_all (all runs), p95_mean and
  p95_std (over ``num_halves`` random halves of each task's runs; nan where a task of the cell
  has a single run of the value), n_runs, few_runs (some task of the cell has fewer than
  ``min_runs`` runs).
  """
  masks = _halves(prep, num_halves, seed)
  rows = []
  for j, name in enumerate(prep.choices):
    nv = len(prep.values[j])
    res = _percentile_rows(prep, nv, lambda t: prep.column(t, j), q, masks, min_runs)
    for g, (p_all, mean, std, n, few) in res.items():
      for v in range(nv):
        rows.append((name, prep.values[j][v], g, p_all[v], mean[v], std[v], int(n[v]),
                     bool(few[v])))
    if progress:
      progress('conditional percentile', j + 1, len(prep.choices))
  return pd.DataFrame(rows, columns=['choice', 'value', 'group', 'p95_all', 'p95_mean',
                                     'p95_std', 'n_runs', 'few_runs'])


def interaction(prep: Prepared, choice_a: str, choice_b: str, q: float = 0.95, num_halves: int = 20,
                seed: int = 0, min_runs: int = 20) -> pd.DataFrame:
  """Conditional percentile of choice A (panels) x choice B (bars), on runs with both active.

  Columns: choice_a, value_a, choice_b, value_b, group, p95_all, p95_mean, p95_std, n_runs,
  few_runs.
  """
  ja, jb = _index(prep, choice_a), _index(prep, choice_b)
  na, nb = len(prep.values[ja]), len(prep.values[jb])
  masks = _halves(prep, num_halves, seed)
  res = _percentile_rows(prep, na * nb,
                         lambda t: prep.combined(t, ja, jb), q, masks, min_runs)
  rows = []
  for g, (p_all, mean, std, n, few) in res.items():
    for code in range(na * nb):
      if n[code] == 0:
        continue
      a, b = divmod(code, nb)
      rows.append((choice_a, prep.values[ja][a], choice_b, prep.values[jb][b], g, p_all[code],
                   mean[code], std[code], int(n[code]), bool(few[code])))
  return pd.DataFrame(rows, columns=INTERACTION_COLUMNS)


def spread_by_runs(runs: pd.DataFrame, score: str, fractions: Sequence[float] = (0.5, 0.75, 1.0),
                   draws: int = 10, q: float = 0.95, num_halves: int = 20, seed: int = 0,
                   choices: Optional[Sequence[str]] = None) -> pd.DataFrame:
  """How the spread of the conditional percentile shrinks as runs are added: for each fraction f,
  ``draws`` times (once at f = 1), keep round(f n) of each task's n runs at random and take the
  median over the cells (choice, value) of group all of ``p95_std``; then the mean over the draws.

  Columns: fraction, runs_per_task (mean over the tasks), p95_std, cells (the cells with a
  finite std in every draw, the same at every fraction).
  """
  rng = np.random.default_rng(seed)
  stds: Dict[float, List[Tuple[float, pd.Series]]] = {}
  for f in fractions:
    for _ in range(1 if f >= 1 else draws):
      keep = np.concatenate([rng.choice(idx, max(2, int(round(f * len(idx)))), replace=False)
                             for idx in runs.groupby('task').indices.values()])
      sub = runs.iloc[np.sort(keep)]
      p = conditional_percentile(Prepared(sub, score, choices), q, num_halves, seed, min_runs=1)
      p = p[p['group'] == 'all'].set_index(['choice', 'value'])['p95_std']
      stds.setdefault(f, []).append((len(sub) / sub['task'].nunique(), p))
  cells = sorted(set.intersection(*[set(p.index[np.isfinite(p.to_numpy())])
                                    for ds in stds.values() for _, p in ds]))
  rows = [(f, float(np.mean([n for n, _ in ds])),
           float(np.mean([np.median(p.loc[cells].to_numpy()) for _, p in ds])) if cells
           else math.nan, len(cells)) for f, ds in stds.items()]
  return pd.DataFrame(rows, columns=['fraction', 'runs_per_task', 'p95_std', 'cells'])


def spread_exponent(spread: pd.DataFrame) -> float:
  """b of the least-squares fit p95_std = c runs_per_task^b to ``spread_by_runs``' rows (nan
  with fewer than two finite, positive spreads); a sample quantile's std goes as n^-1/2."""
  n, std = spread['runs_per_task'].to_numpy(), spread['p95_std'].to_numpy()
  ok = np.isfinite(std) & (std > 0)
  if ok.sum() < 2:
    return math.nan
  return float(np.polyfit(np.log(n[ok]), np.log(std[ok]), 1)[0])


def _index(prep, choice):
  if choice not in prep.choices:
    raise ResultsError(f'No choice {choice!r} in the results; choices: {prep.choices}')
  return prep.choices.index(choice)


def top_ratio(prep: Prepared, fraction: float = 0.05) -> pd.DataFrame:
  """Per task: frequency of each value among the top ``fraction`` of the runs where the choice
  is active, over its frequency among all those runs. Columns: choice, value, task,
  top5_ratio, n_top, n_runs."""
  rows = []
  for j, name in enumerate(prep.choices):
    nv = len(prep.values[j])
    for t in prep.tasks:
      codes = prep.column(t, j)
      active = codes >= 0
      n = int(active.sum())
      if n == 0:
        continue
      c, s = codes[active], prep.scores[t][active]  # Scores ascending.
      k = max(1, math.ceil(fraction * n))
      top = s >= s[n - k]
      all_counts = np.bincount(c, minlength=nv)
      top_counts = np.bincount(c[top], minlength=nv)
      for v in range(nv):
        if all_counts[v] == 0:
          continue
        ratio = (top_counts[v] / top.sum()) / (all_counts[v] / n)
        rows.append((name, prep.values[j][v], t, ratio, int(top_counts[v]), int(all_counts[v])))
  return pd.DataFrame(rows, columns=['choice', 'value', 'task', 'top5_ratio', 'n_top', 'n_runs'])


def quantile_table(runs: pd.DataFrame) -> pd.DataFrame:
  """The appendix tables: per task and score (final, avg), the 90/95/99% quantiles and max."""
  rows = []
  for task, sub in runs.groupby('task', sort=True):
    for score in ('final', 'avg'):
      s = np.sort(sub[score].dropna().to_numpy(np.float64))
      rows.append((task, score) + tuple(interpolated_quantile(s, q) for q in (0.9, 0.95, 0.99))
                  + (float(s[-1]) if len(s) else math.nan, len(s)))
  return pd.DataFrame(rows, columns=['task', 'score', 'q90', 'q95', 'q99', 'max', 'n_runs'])


def importance(percentiles: pd.DataFrame, group: str = 'all') -> pd.DataFrame:
  """Choices ranked by the spread (max - min) of ``p95_all`` across their values in ``group``.

  Columns: choice, importance, best_value, best_p95, worst_value, worst_p95, num_values.
  """
  rows = []
  sub = percentiles[(percentiles['group'] == group) & percentiles['p95_all'].notna()]
  for name, g in sub.groupby('choice', sort=False):
    if len(g) < 2:
      continue
    best, worst = g.loc[g['p95_all'].idxmax()], g.loc[g['p95_all'].idxmin()]
    rows.append((name, best['p95_all'] - worst['p95_all'], best['value'], best['p95_all'],
                 worst['value'], worst['p95_all'], len(g)))
  out = pd.DataFrame(rows, columns=['choice', 'importance', 'best_value', 'best_p95',
                                    'worst_value', 'worst_p95', 'num_values'])
  return out.sort_values('importance', ascending=False, kind='stable').reset_index(drop=True)


def sets(runs: pd.DataFrame, choice_a: str, choice_b: str) -> bool:
  """Whether ``choice_a`` sets ``choice_b`` in these runs: ``choice_b`` takes two values or more,
  and all runs with one value of ``choice_a`` share one value of ``choice_b`` (App. D's C42 per
  C45 regularizer in the regularizer comparison). Then B's statistics repeat A's, and an
  interaction of the two has no cell to compare."""
  if choice_a == choice_b or runs[choice_b].nunique() < 2:
    return False
  return bool((runs.groupby(choice_a)[choice_b].nunique() == 1).all())


def set_by(runs: pd.DataFrame, pairs: Sequence[Tuple[str, str]]) -> Dict[str, str]:
  """{B: A} for the pairs (A, B) of which one choice ``sets`` the other in ``runs`` (where each
  sets the other, the pair's second is set by its first)."""
  out: Dict[str, str] = {}
  for a, b in pairs:
    if sets(runs, a, b):
      out.setdefault(b, a)
    elif sets(runs, b, a):
      out.setdefault(a, b)
  return out


def interaction_strength(table: pd.DataFrame) -> float:
  """Departure from additivity of a two-way table [A, B] of percentiles: the largest
  |P[a, b] - row mean - column mean + grand mean| over the cells (nan where < 2 x 2)."""
  table = np.asarray(table, np.float64)
  rows = ~np.all(np.isnan(table), axis=1)
  cols = ~np.all(np.isnan(table), axis=0)
  table = table[rows][:, cols]
  if table.shape[0] < 2 or table.shape[1] < 2 or np.isnan(table).any():
    return math.nan
  resid = (table - table.mean(1, keepdims=True) - table.mean(0, keepdims=True) + table.mean())
  return float(np.abs(resid).max())


def strongest_interactions(prep: Prepared, top: int = 5, q: float = 0.95, group: str = 'all',
                           candidates: Optional[Sequence[str]] = None,
                           progress: Optional[Callable] = None) -> pd.DataFrame:
  """Pairs of choices ranked by ``interaction_strength`` of their point-estimate table in
  ``group``; pairs whose full grid of values is not observed are skipped. Columns:
  choice_a, choice_b, strength."""
  names = candidates if candidates is not None else prep.choices
  idx = [_index(prep, c) for c in names if len(prep.values[_index(prep, c)]) >= 2]
  members = prep.groups[group]
  pairs = [(a, b) for i, a in enumerate(idx) for b in idx[i + 1:]]
  rows = []
  for done, (ja, jb) in enumerate(pairs):
    na, nb = len(prep.values[ja]), len(prep.values[jb])
    per_task = [grouped_quantiles(prep.scores[t], prep.combined(t, ja, jb), na * nb, q)[0]
                for t in members]
    table = _nanmean(np.array(per_task)).reshape(na, nb)
    strength = interaction_strength(table)
    if not math.isnan(strength):
      rows.append((prep.choices[ja], prep.choices[jb], strength))
    if progress:
      progress('interactions', done + 1, len(pairs))
  out = pd.DataFrame(rows, columns=['choice_a', 'choice_b', 'strength'])
  out = out.sort_values('strength', ascending=False, kind='stable')
  return out.head(top).reset_index(drop=True)


def weighted_trimmed_mean(values: np.ndarray, counts: np.ndarray,
                          proportion: float = 0.25) -> np.ndarray:
  """scipy.stats.trim_mean of the sample holding ``counts[i]`` copies of ``values[i]``
  (``values`` ascending; ``counts`` may be [reps, n] for many samples at once): floor(p N)
  items are cut from each end, N = sum of counts."""
  counts = np.asarray(counts, np.float64)
  total = counts.sum(-1, keepdims=True)
  cut = np.floor(proportion * total)
  hi_edge = np.cumsum(counts, axis=-1)
  lo_edge = hi_edge - counts
  kept = np.clip(np.minimum(hi_edge, total - cut) - np.maximum(lo_edge, cut), 0, None)
  return (kept * values).sum(-1) / (total[..., 0] - 2 * cut[..., 0])


def _atoms(scores, max_atoms):
  """Atom values and sizes of ascending ``scores``: one atom per run up to ``max_atoms`` runs
  (the bootstrap is then exact), else ``max_atoms`` consecutive equal-count bins at their mean
  (each bin is redrawn as a whole: the within-bin spread, under 1/max_atoms of the quantile
  range, is left out of the interval)."""
  if len(scores) <= max_atoms:
    return scores, np.ones(len(scores))
  sizes = np.full(max_atoms, len(scores) // max_atoms)
  sizes[:len(scores) % max_atoms] += 1  # As np.array_split.
  starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
  return np.add.reduceat(scores, starts) / sizes, sizes.astype(np.float64)


def _bootstrap_counts(scores, reps, rng, max_atoms):
  """(atom values, [reps, atoms] counts) of ``reps`` resamples with replacement of ``scores``."""
  values, sizes = _atoms(scores, max_atoms)
  return values, rng.multinomial(len(scores), sizes / sizes.sum(), size=reps)


def _iqm_interval(strata_counts, reps, ci):
  """Stratified bootstrap: each sample pools one resample of every stratum."""
  values = np.concatenate([v for v, _ in strata_counts])
  counts = np.concatenate([c for _, c in strata_counts], axis=1).reshape(reps, -1)
  order = np.argsort(values, kind='stable')
  samples = weighted_trimmed_mean(values[order], counts[:, order])
  alpha = (1 - ci) / 2
  return tuple(float(x) for x in np.quantile(samples, [alpha, 1 - alpha]))


def stratified_bootstrap_iqm(strata: Sequence[np.ndarray], reps: int = 1000, seed: int = 0,
                             max_atoms: int = 50, ci: float = 0.95) -> Tuple[float, float, float]:
  """IQM of the pooled runs and its percentile interval from a stratified bootstrap.

  ``strata``: one array of scores per task; each bootstrap sample redraws every task's runs
  with replacement (rliable's stratified bootstrap). Returns (iqm, low, high).
  """
  strata = [np.sort(np.asarray(s, np.float64)) for s in strata if len(s)]
  if not strata:
    return math.nan, math.nan, math.nan
  pooled = np.sort(np.concatenate(strata))
  rng = np.random.default_rng(seed)
  low, high = _iqm_interval([_bootstrap_counts(s, reps, rng, max_atoms) for s in strata], reps, ci)
  return float(weighted_trimmed_mean(pooled, np.ones(len(pooled)))), low, high


def iqm(prep: Prepared, reps: int = 1000, seed: int = 0, max_atoms: int = 50, ci: float = 0.95,
        progress: Optional[Callable] = None) -> pd.DataFrame:
  """Interquartile mean per choice value and task group with stratified-bootstrap intervals.

  A task's resamples are drawn once per value and shared by every group holding the task.
  Columns: choice, value, group, iqm, ci_low, ci_high, n_runs.
  """
  rows = []
  for j, name in enumerate(prep.choices):
    for v, label in enumerate(prep.values[j]):
      # Seeded by the choice's name and value, so a subset of choices draws the same samples.
      rng = np.random.default_rng([seed, zlib.crc32(f'{name}={label}'.encode())])
      per_task = {}
      for t in prep.tasks:
        s = prep.scores[t][prep.column(t, j) == v]
        if len(s):
          per_task[t] = (s, _bootstrap_counts(s, reps, rng, max_atoms))
      for g, members in prep.groups.items():
        present = [per_task[t] for t in members if t in per_task]
        if not present:
          continue
        pooled = np.sort(np.concatenate([s for s, _ in present]))
        point = float(weighted_trimmed_mean(pooled, np.ones(len(pooled))))
        low, high = _iqm_interval([c for _, c in present], reps, ci)
        rows.append((name, label, g, point, low, high, len(pooled)))
    if progress:
      progress('iqm', j + 1, len(prep.choices))
  return pd.DataFrame(rows, columns=['choice', 'value', 'group', 'iqm', 'ci_low', 'ci_high',
                                     'n_runs'])


def expected_max(sorted_scores: np.ndarray, k: int) -> float:
  """E[max of k draws with replacement] from the empirical distribution of ascending scores:
  sum_i s_(i) ((i / n)^k - ((i - 1) / n)^k)."""
  n = len(sorted_scores)
  if n == 0:
    return math.nan
  i = np.arange(1, n + 1)
  return float(np.sum(sorted_scores * ((i / n) ** k - ((i - 1) / n) ** k)))


def expected_best(prep: Prepared, budgets: Sequence[int] = (1, 2, 4, 8, 16, 32, 64),
                  groups: Optional[Sequence[str]] = None) -> pd.DataFrame:
  """Expected best score of k configurations drawn at random with each value, per task,
  averaged over the tasks of each group. Columns: choice, value, group, k, expected_best."""
  groups = groups or list(prep.groups)
  rows = []
  for j, name in enumerate(prep.choices):
    for v, label in enumerate(prep.values[j]):
      per_task = {t: prep.scores[t][prep.column(t, j) == v] for t in prep.tasks}
      for g in groups:
        present = [per_task[t] for t in prep.groups[g] if len(per_task[t])]
        if not present:
          continue
        for k in budgets:
          rows.append((name, label, g, k, float(np.mean([expected_max(s, k) for s in present]))))
  return pd.DataFrame(rows, columns=['choice', 'value', 'group', 'k', 'expected_best'])


def top_configurations(runs: pd.DataFrame, num: int = 5, score: str = 'avg') -> pd.DataFrame:
  """Per task, the ``num`` configurations with the best mean ``score`` over seeds, with their
  mean normalized evaluation curve. Returns {task: [(config_id, score, curve array)]}."""
  curve_cols = _curve_columns(runs)
  out: Dict[str, list] = {}
  if 'config_id' not in runs.columns:
    return out
  for task, sub in runs.groupby('task', sort=True):
    means = sub.groupby('config_id')[[score] + curve_cols].mean()
    best = means.sort_values(score, ascending=False, kind='stable').head(num)
    out[task] = [(cid, row[score], row[curve_cols].to_numpy(np.float64))
                 for cid, row in best.iterrows()]
  return out


def _curve_columns(runs):
  return results.eval_columns(runs, 'norm_eval_')


# cell_curves' columns after the task and the choices.
CELL_COLUMNS = ('eval_index', 'env_steps', 'normalized_return', 'episode_length', 'n_runs')


def cell_choices(cells: pd.DataFrame) -> List[str]:
  """The choices a cell_curves table is keyed by, in order."""
  return [c for c in cells.columns if c not in ('task', *CELL_COLUMNS)]


def cell_curves(runs: pd.DataFrame, choices: Sequence[str]) -> pd.DataFrame:
  """Per task and combination of the ``choices``' values (a cell): the mean over its runs of
  the normalized return and of the training-episode length at each evaluation (the paper's
  reward-function x absorbing-state figure reads both).

  Columns: task, the choices, eval_index, env_steps (mean env steps of the evaluation; nan
  where the results do not have them), normalized_return, episode_length, n_runs.
  """
  missing = [c for c in choices if c not in runs.columns]
  if missing:
    raise ResultsError(f'No column {missing} in the results; choices: '
                       f'{results.choice_columns(runs)}')
  rows = []
  for key, sub in runs.groupby(['task', *choices], sort=True):
    for i, col in enumerate(_curve_columns(runs)):
      mean = lambda name: sub[name].mean() if name in sub else np.nan
      rows.append((*key, i, mean(f'step_{i}'), sub[col].mean(), mean(f'ep_len_{i}'), len(sub)))
  return pd.DataFrame(rows, columns=['task', *choices, *CELL_COLUMNS])


def best_variants(runs: pd.DataFrame, choice: str, variants: Sequence[str],
                  score: str = 'avg') -> pd.DataFrame:
  """The paper's comparison at the best configuration (e.g. of regularizers): per task and value
  of ``choice``, the combination of the ``variants`` choices with the best mean ``score`` over
  its runs (seeds), with that mean, the std, the number of runs and the mean normalized curve.

  Columns: task, choice, the variants, mean, std, n_runs, norm_eval_* and step_* (means).
  """
  missing = [c for c in [choice, *variants] if c not in runs.columns]
  if missing:
    raise ResultsError(f'No column {missing} in the results; choices: '
                       f'{results.choice_columns(runs)}')
  keys = ['task', choice, *variants]
  grouped = runs.groupby(keys, sort=True)
  table = grouped[score].agg(['mean', 'std', 'count']).rename(columns={'count': 'n_runs'})
  steps = [c for c in (f'step_{i}' for i in range(len(_curve_columns(runs)))) if c in runs]
  table = table.join(grouped[_curve_columns(runs) + steps].mean()).reset_index()
  best = table.loc[table.groupby(['task', choice], sort=True)['mean'].idxmax()]
  return best.reset_index(drop=True)


