"""Statistics beyond the paper's, on the same prepared runs (ailgin.study.analysis.Prepared).

- ``iqm``: the interquartile mean (the 25% trimmed mean of rliable) per value and task group,
  with a stratified bootstrap interval (runs resampled within each task).
- ``expected_best``: the expected best score of k configurations drawn at random with a value.
- ``spread_by_runs`` / ``spread_exponent``: how the percentile's spread over halves shrinks as
  runs are added, to project a sweep's size.
- ``ranking_transfer``: how well a short run's ranking of configurations predicts longer runs of
  the same configurations (Spearman's rho with its permutation p-value, exact for a few, and
  its 95% interval, ``spearman_interval``).
"""
import itertools
import math
import statistics
import zlib
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd

from ailgin.study.analysis import Prepared, conditional_percentile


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
      std = p[p['group'] == 'all'].set_index(['choice', 'value'])['p95_std']
      stds.setdefault(f, []).append((len(sub) / sub['task'].nunique(), std))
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


def spearman_test(x: Sequence[float], y: Sequence[float], resamples: int = 100000,
                  seed: int = 0) -> Tuple[float, float]:
  """Spearman's rho of ``x`` and ``y`` (average ranks for ties) and its one-sided permutation
  p-value, P(rho >= observed) under every ordering of ``y``: exact over all n! orderings up to
  n = 9 pairs, else over ``resamples`` random ones, (1 + at least as large) / (1 + resamples)."""
  if len(x) != len(y) or len(x) < 3:
    raise ValueError(f'spearman_test needs 3 pairs or more, got {len(x)} and {len(y)} values')
  rank = lambda v: pd.Series(v, dtype=float).rank().to_numpy()
  rx, ry = rank(x), rank(y)
  cx = rx - rx.mean()
  observed = float(cx @ (ry - ry.mean()) / (np.linalg.norm(cx) * np.linalg.norm(ry - ry.mean())))
  if len(x) <= 9:
    orderings = np.array(list(itertools.permutations(ry)))
  else:
    rng = np.random.default_rng(seed)
    orderings = np.array([rng.permutation(ry) for _ in range(resamples)])
  centred = orderings - orderings.mean(1, keepdims=True)
  null = centred @ cx / (np.linalg.norm(centred, axis=1) * np.linalg.norm(cx))
  larger = int(np.sum(null >= observed - 1e-12))
  return observed, (larger / len(null) if len(x) <= 9 else (1 + larger) / (1 + resamples))


def spearman_interval(rho: float, n: int, level: float = 0.95) -> Tuple[float, float]:
  """The confidence interval of Spearman's ``rho`` over ``n`` pairs by Fisher's transform with
  Bonett and Wright's (2000) standard error for Spearman's rho, sqrt((1 + rho^2 / 2) / (n - 3))
  (Fisher's 1 / sqrt(n - 3) is Pearson's, too narrow for ranks). A perfect ordering (|rho| = 1,
  where the transform is infinite) is taken at the largest |rho| below 1 that n pairs can give,
  1 - 12 / (n (n^2 - 1)). Fewer than 4 pairs know nothing: (-1, 1)."""
  if n < 4:
    return -1.0, 1.0
  top = 1 - 12 / (n * (n * n - 1))
  rho = float(np.clip(rho, -top, top))
  z = math.atanh(rho)
  half = statistics.NormalDist().inv_cdf(0.5 + level / 2) * math.sqrt((1 + rho * rho / 2) / (n - 3))
  return math.tanh(z - half), math.tanh(z + half)


def ranking_transfer(short: pd.DataFrame, long: pd.DataFrame,
                     pairs: Sequence[Tuple[str, str]] = (('avg', 'avg'), ('avg', 'final'))
                     ) -> pd.DataFrame:
  """Per task, how the short runs' ranking of the configurations both tables hold (finished
  runs, scores averaged over seeds) predicts the long runs': for each (short score, long score)
  of ``pairs``, Spearman's rho over the configurations, its exact one-sided p-value
  (``spearman_test``) and its 95% interval (``spearman_interval``). Columns: task, short, long,
  n_configs, rho, rho_low, rho_high, p_one_sided."""
  mean = lambda df, score: (df[df['status'] == 'done'].groupby(['task', 'config_id'])[score]
                            .mean())
  rows = []
  for short_score, long_score in pairs:
    both = pd.concat([mean(short, short_score).rename('short'),
                      mean(long, long_score).rename('long')], axis=1, join='inner')
    for task, sub in both.groupby(level='task', sort=True):
      rho, p = spearman_test(sub['short'].to_numpy(), sub['long'].to_numpy())
      rows.append((task, short_score, long_score, len(sub), rho,
                   *spearman_interval(rho, len(sub)), p))
  return pd.DataFrame(rows, columns=['task', 'short', 'long', 'n_configs', 'rho', 'rho_low',
                                     'rho_high', 'p_one_sided'])
