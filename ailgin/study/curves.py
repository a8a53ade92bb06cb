"""The evaluation curves of an analysis: the top configurations per task, the mean curves per
cell of a grid sweep and the paper's comparison of a choice at its best variant.
"""
from typing import Dict, List, Sequence, Tuple

import numpy as np
import pandas as pd

from ailgin.study import results
from ailgin.study.results import ResultsError


# Per task: (configuration id, its mean score, its mean normalized curve), best first.
Curves = Dict[str, List[Tuple[str, float, np.ndarray]]]


def top_configurations(runs: pd.DataFrame, num: int = 5, score: str = 'avg') -> Curves:
  """Per task, the ``num`` configurations with the best mean ``score`` over seeds, with their
  mean normalized evaluation curve."""
  curve_cols = _curve_columns(runs)
  out: Curves = {}
  if 'config_id' not in runs.columns:
    return out
  for task, sub in runs.groupby('task', sort=True):
    means = sub.groupby('config_id')[[score] + curve_cols].mean()
    best = means.sort_values(score, ascending=False, kind='stable').head(num)
    out[str(task)] = [(str(cid), float(row[score]), row[curve_cols].to_numpy(np.float64))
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
