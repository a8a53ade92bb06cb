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
- ``importance`` (beyond the paper): the spread of the conditional percentile across values.

Two choices at once are ailgin.study.interactions, the statistics beyond the paper's (IQM,
expected best of k, the spread's projection) ailgin.study.aggregates, the curves
ailgin.study.curves; ailgin.study.pipeline runs them all in order.
"""
import math
import warnings
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd

from ailgin.study import results, schema
from ailgin.study.results import ResultsError

GYM = ('hopper', 'half_cheetah', 'walker2d', 'ant', 'humanoid')
ADROIT_EXPERT = ('door_expert', 'hammer_expert')
ADROIT_HUMAN = ('door_human', 'hammer_human')
GROUPS = {'Gym': GYM, 'Adroit': ('pen_expert',) + ADROIT_EXPERT + ADROIT_HUMAN,
          'Adroit-expert': ADROIT_EXPERT, 'Adroit-human': ADROIT_HUMAN}
FAILED = schema.FAILED


def select_runs(df: pd.DataFrame, score: str = 'avg',
                failed: str = 'exclude') -> Tuple[pd.DataFrame, Dict[str, Any]]:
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


def halves(prep: 'Prepared', num_halves: int, seed: int) -> Dict[str, List[np.ndarray]]:
  """``num_halves`` masks per task, each keeping floor(n / 2) of its runs at random."""
  rng = np.random.default_rng(seed)
  masks: Dict[str, List[np.ndarray]] = {t: [] for t in prep.tasks}
  for _ in range(num_halves):
    for t in prep.tasks:
      n = len(prep.scores[t])
      m = np.zeros(n, bool)
      m[rng.choice(n, n // 2, replace=False)] = True
      masks[t].append(m)
  return masks


def nanmean(x: np.ndarray, axis: int = 0) -> np.ndarray:
  """Mean ignoring nan, nan (without a warning) where all are nan."""
  with warnings.catch_warnings():
    warnings.simplefilter('ignore', RuntimeWarning)
    return np.nanmean(x, axis=axis)


def percentile_rows(prep: 'Prepared', num_values: int, codes_fn: Callable[[str], np.ndarray],
                    q: float, masks: Dict[str, List[np.ndarray]],
                    min_runs: int) -> Dict[str, tuple]:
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
    of_halves = []
    for m in masks[t]:
      sub_order = order[m[order]]
      remap = np.cumsum(m) - 1  # Positions of the kept runs in the masked arrays.
      of_halves.append(grouped_quantiles(prep.scores[t][m], codes[m], num_values, q,
                                         remap[sub_order])[0])
    per_task[t] = (p_all, np.array(of_halves).reshape(len(masks[t]), num_values), n)
  out = {}
  for g, members in [(t, (t,)) for t in prep.tasks] + list(prep.groups.items()):
    counts = np.array([per_task[t][2] for t in members])
    p_all = nanmean(np.array([per_task[t][0] for t in members]))
    group_halves = nanmean(np.array([per_task[t][1] for t in members]))
    with warnings.catch_warnings():
      warnings.simplefilter('ignore', RuntimeWarning)
      mean, std = np.nanmean(group_halves, axis=0), np.nanstd(group_halves, axis=0)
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
  masks = halves(prep, num_halves, seed)
  rows = []
  for j, name in enumerate(prep.choices):
    nv = len(prep.values[j])
    res = percentile_rows(prep, nv, lambda t: prep.column(t, j), q, masks, min_runs)
    for g, (p_all, mean, std, n, few) in res.items():
      for v in range(nv):
        rows.append((name, prep.values[j][v], g, p_all[v], mean[v], std[v], int(n[v]),
                     bool(few[v])))
    if progress:
      progress('conditional percentile', j + 1, len(prep.choices))
  return pd.DataFrame(rows, columns=['choice', 'value', 'group', 'p95_all', 'p95_mean',
                                     'p95_std', 'n_runs', 'few_runs'])


def choice_index(prep: 'Prepared', choice: str) -> int:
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
    p95 = g['p95_all'].to_numpy(np.float64)
    best, worst = g.iloc[int(np.argmax(p95))], g.iloc[int(np.argmin(p95))]
    rows.append((name, best['p95_all'] - worst['p95_all'], best['value'], best['p95_all'],
                 worst['value'], worst['p95_all'], len(g)))
  out = pd.DataFrame(rows, columns=['choice', 'importance', 'best_value', 'best_p95',
                                    'worst_value', 'worst_p95', 'num_values'])
  return out.sort_values('importance', ascending=False, kind='stable').reset_index(drop=True)


