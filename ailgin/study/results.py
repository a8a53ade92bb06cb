"""Reading a sweep's results table (ailgin-sweep --export: CSV or Parquet, in the columns of
ailgin.study.schema), several as one, checked and typed for the analysis (ailgin.study.analysis):
choice columns as strings ('' where inactive), scores as floats, the raw scores added."""
import os
from typing import List, Sequence, Union

import numpy as np
import pandas as pd

from ailgin.study import schema


NORMALIZED_SCORES, RAW_SCORES, SCORES = schema.SCORE_COLUMNS, schema.RAW_SCORES, schema.SCORES


RESERVED = schema.ID_COLUMNS + SCORES + (schema.STATUS,)


MAX_SCORE = 1e12  # Beyond it a value is not a return (1e308 would overflow a mean).


class ResultsError(ValueError):
  """A results table that cannot be analysed."""


def read_results(path: Union[str, Sequence[str]], reruns: bool = False) -> pd.DataFrame:
  """Reads an export (.csv or .parquet), or several (a list of paths, see ``combine``); choice
  columns become strings, '' where inactive."""
  if not isinstance(path, str):
    paths = list(path)
    return read_results(paths[0]) if len(paths) == 1 else combine(paths, reruns)
  if not os.path.exists(path):
    raise ResultsError(f'Results file {path!r} does not exist.')
  if not path.endswith(('.csv', '.parquet')):
    raise ResultsError(f'Results file {path!r}: the extension must be .csv or .parquet.')
  try:
    if path.endswith('.parquet'):
      df = pd.read_parquet(path)
    else:
      df = pd.read_csv(path, dtype={'run_id': str, 'task': str, 'status': str},
                       keep_default_na=False, na_values={c: [''] for c in SCORES})
  except ImportError as e:
    raise ResultsError(f'Reading {path!r} needs pyarrow: pip install -e .[parquet]') from e
  except Exception as e:  # pandas and pyarrow raise many types for a file that is not a table.
    raise ResultsError(f'Results file {path!r} is not a readable '
                       f'{"Parquet" if path.endswith(".parquet") else "CSV"} table: '
                       f'{type(e).__name__}: {" ".join(str(e).split())}') from e
  return clean(df, path)


def combine(paths: Sequence[str], reruns: bool = False) -> pd.DataFrame:
  """The exports of several sweeps as one table (a follow-up sweep beside the one it follows).

  Each file's run and configuration ids are prefixed with the name of the directory it is in
  (``reg/results.csv``: ``reg/c000000-hopper-s0``), which must differ between the files, so
  configurations of different sweeps stay apart; a choice column one sweep lacks is inactive
  ('') in its runs. With ``reruns``, a file reruns part of the files before it: its runs replace
  theirs of the same task, seed and values of the choice columns every file has (a rerun may
  bind a choice the first sweep left at its default, to keep it as that sweep ran).
  """
  paths = list(paths)
  names = [os.path.basename(os.path.dirname(os.path.abspath(p))) for p in paths]
  if len(set(names)) < len(names):
    raise ResultsError(f'Results files {paths} must lie in directories of different names: run '
                       f'ids are prefixed with them (here {names}).')
  tables = [read_results(p) for p in paths]
  for name, df in zip(names, tables):
    for column in ('run_id', 'config_id'):
      if column in df.columns:
        df[column] = name + '/' + df[column].astype(str)
  df = clean(pd.concat(tables, ignore_index=True), ' + '.join(paths))
  if reruns:
    shared = set.intersection(*(set(choice_columns(t)) for t in tables))
    key = [c for c in ('task', 'seed') if c in df.columns] + [
        c for c in choice_columns(df) if c in shared]
    file_index = pd.Series(np.repeat(np.arange(len(tables)), [len(t) for t in tables]))
    kept = file_index == file_index.groupby([df[c] for c in key], dropna=False).transform('max')
    df = df[kept].reset_index(drop=True)
    df.attrs['replaced'] = int((~kept).sum())  # The report says how many runs reruns replaced.
  return df


def clean(df: pd.DataFrame, source: str = 'the results table') -> pd.DataFrame:
  """Checks the columns and normalizes their types (choices as strings, scores as floats)."""
  missing = [c for c in ('task', 'status') + NORMALIZED_SCORES if c not in df.columns]
  if missing:
    raise ResultsError(f'{source} lacks the column(s) {missing}; an ailgin-sweep export has '
                       f'{[*schema.ID_COLUMNS, *schema.SCORE_COLUMNS, schema.STATUS]}, one '
                       'column per choice and eval_*/norm_eval_*.')
  if 'run_id' in df and df['run_id'].duplicated().any():
    dup = sorted(set(df.loc[df['run_id'].duplicated(), 'run_id'].astype(str)))
    raise ResultsError(f'{source}: run ids {dup[:5]} appear more than once (each run is one row).')
  df = df.copy()
  for c in choice_columns(df):
    col = df[c].astype(object)
    df[c] = col.where(col.notna(), '').astype(str)
  for c in [c for c in SCORES if c in df] + [c for c in df.columns if schema.is_eval_column(c)]:
    numbers = pd.to_numeric(df[c], errors='coerce')
    bad = numbers.isna() & df[c].notna() & (df[c].astype(str).str.strip() != '')
    if bad.any():
      raise ResultsError(f'{source}: column {c!r} holds {df.loc[bad, c].iloc[0]!r} (row '
                         f'{int(np.flatnonzero(bad)[0])}), not a number.')
    wild = numbers.notna() & ~(numbers.abs() <= MAX_SCORE)
    if wild.any():
      raise ResultsError(f'{source}: column {c!r} holds {float(numbers[wild].iloc[0])!r} (row '
                         f'{int(np.flatnonzero(wild)[0])}): a score must be finite and within '
                         f'+-{MAX_SCORE:g}.')
    df[c] = numbers
  df['task'] = df['task'].astype(str)
  df['status'] = df['status'].astype(str)
  raw = eval_columns(df, 'eval_')
  if 'raw_avg' not in df:
    df['raw_avg'] = df[raw].mean(axis=1) if raw else np.nan
  if 'raw_final' not in df:
    df['raw_final'] = df[raw].ffill(axis=1).iloc[:, -1] if raw else np.nan
  return df


def eval_columns(df: pd.DataFrame, prefix: str) -> List[str]:
  return sorted((c for c in df.columns if c.startswith(prefix) and c[len(prefix):].isdigit()),
                key=lambda c: int(c[len(prefix):]))


def choice_columns(df: pd.DataFrame) -> List[str]:
  return [c for c in df.columns if c not in RESERVED and not schema.is_eval_column(c)]
