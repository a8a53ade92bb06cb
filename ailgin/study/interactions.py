"""Two choices at once: the paper's two-choice percentile (choice A x choice B, e.g. regularizer x
learning rate), which choice sets another in a sweep, and the pairs that interact most.

- ``interaction``: the conditional percentile of A x B, per task and group, with the halves'
  error bars.
- ``sets`` / ``set_by``: A sets B where every run with one value of A has one value of B (App. D's
  C42 per C45): B's statistics then repeat A's, and the pair has no cell to compare.
- ``strongest_interactions``: pairs ranked by their departure from additivity
  (``interaction_strength``).
"""
import math
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt
import pandas as pd

from ailgin.study.analysis import (Prepared, halves, choice_index, nanmean, percentile_rows,
                                   grouped_quantiles)


INTERACTION_COLUMNS = ['choice_a', 'value_a', 'choice_b', 'value_b', 'group', 'p95_all',
                       'p95_mean', 'p95_std', 'n_runs', 'few_runs']


def interaction(prep: Prepared, choice_a: str, choice_b: str, q: float = 0.95, num_halves: int = 20,
                seed: int = 0, min_runs: int = 20) -> pd.DataFrame:
  """Conditional percentile of choice A (panels) x choice B (bars), on runs with both active.

  Columns: choice_a, value_a, choice_b, value_b, group, p95_all, p95_mean, p95_std, n_runs,
  few_runs.
  """
  ja, jb = choice_index(prep, choice_a), choice_index(prep, choice_b)
  na, nb = len(prep.values[ja]), len(prep.values[jb])
  masks = halves(prep, num_halves, seed)
  res = percentile_rows(prep, na * nb,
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


def interaction_strength(table: npt.ArrayLike) -> float:
  """Departure from additivity of a two-way table [A, B] of percentiles: the largest
  |P[a, b] - row mean - column mean + grand mean| over the cells (nan where < 2 x 2)."""
  full = np.asarray(table, np.float64)
  rows = ~np.all(np.isnan(full), axis=1)
  cols = ~np.all(np.isnan(full), axis=0)
  grid = full[rows][:, cols]
  if grid.shape[0] < 2 or grid.shape[1] < 2 or np.isnan(grid).any():
    return math.nan
  resid = grid - grid.mean(1, keepdims=True) - grid.mean(0, keepdims=True) + grid.mean()
  return float(np.abs(resid).max())


def strongest_interactions(prep: Prepared, top: int = 5, q: float = 0.95, group: str = 'all',
                           candidates: Optional[Sequence[str]] = None,
                           progress: Optional[Callable] = None) -> pd.DataFrame:
  """Pairs of choices ranked by ``interaction_strength`` of their point-estimate table in
  ``group``; pairs whose full grid of values is not observed are skipped. Columns:
  choice_a, choice_b, strength."""
  names = candidates if candidates is not None else prep.choices
  idx = [choice_index(prep, c) for c in names if len(prep.values[choice_index(prep, c)]) >= 2]
  members = prep.groups[group]
  pairs = [(a, b) for i, a in enumerate(idx) for b in idx[i + 1:]]
  rows = []
  for done, (ja, jb) in enumerate(pairs):
    na, nb = len(prep.values[ja]), len(prep.values[jb])
    per_task = [grouped_quantiles(prep.scores[t], prep.combined(t, ja, jb), na * nb, q)[0]
                for t in members]
    table = nanmean(np.array(per_task)).reshape(na, nb)
    strength = interaction_strength(table)
    if not math.isnan(strength):
      rows.append((prep.choices[ja], prep.choices[jb], strength))
    if progress:
      progress('interactions', done + 1, len(pairs))
  out = pd.DataFrame(rows, columns=['choice_a', 'choice_b', 'strength'])
  out = out.sort_values('strength', ascending=False, kind='stable')
  return out.head(top).reset_index(drop=True)
