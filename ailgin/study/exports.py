"""What leaves a sweep directory: the results table the analysis reads (``export``, in the
columns of ailgin.study.schema) and the portable copy that carries a sweep to another machine."""
import json
import os
import shutil
from typing import List, Tuple

from ailgin.run import checkpoints, runio
from ailgin.study import schema, sweeps


def portable_copy(workdir: str, dst: str) -> Tuple[int, int]:
  """Copies the sweep in ``workdir`` to ``dst`` in a few MB: each finished run's files without its
  checkpoint (its result.json marks it finished); returns (finished, left out) counts. A started
  run is left out and starts again from the beginning, so that it ends as an uninterrupted run of
  its configuration and seed would: resumed without its replay it would not (it refills the
  replay with its current policy first; docs/runs.md). The copy has no
  index: the sweep's command with ``--workdir=dst`` writes one, skips the finished runs and runs
  the others."""
  runio.require_new_directory(dst)
  runs = os.path.join(workdir, 'runs')
  if not os.path.isdir(runs):
    raise FileNotFoundError(f'{workdir} is not a sweep directory (it has no runs/).')
  finished = left_out = 0
  for rid in sorted(os.listdir(runs)):
    src = os.path.join(runs, rid)
    if os.path.exists(os.path.join(src, 'result.json')):
      shutil.copytree(src, os.path.join(dst, 'runs', rid),
                      ignore=shutil.ignore_patterns(checkpoints.CHECKPOINT))
      finished += 1
    elif os.path.exists(os.path.join(src, checkpoints.CHECKPOINT)):
      left_out += 1
  os.makedirs(os.path.join(dst, 'runs'), exist_ok=True)
  return finished, left_out


def export(rows: List[dict], path: str) -> None:
  """The analysis table (CSV or Parquet by extension): one row per run, one column per sampled
  choice (its value as text, empty where inactive), evaluations, normalized scores, the mean
  training-episode length before each evaluation (``ep_len_<i>``), status."""
  if not path.endswith(('.csv', '.parquet')):
    raise ValueError(f'Export to {path!r}: the extension must be .csv or .parquet.')
  choice_names = []
  num_evals = 0
  for r in rows:
    choice_names += [n for n in json.loads(r['config']) if n not in choice_names]
    if r['result']:
      num_evals = max(num_evals, len(json.loads(r['result'])['evals']))
  order = {c.name: c.cnum for c in sweeps.registry.CHOICES}
  choice_names.sort(key=lambda name: order[name])
  records = []
  for r in rows:
    sampled = json.loads(r['config'])
    res = json.loads(r['result']) if r['result'] else {}
    pad = lambda xs: list(xs or []) + [None] * (num_evals - len(xs or []))
    records.append({**{c: r[c] for c in schema.ID_COLUMNS},
                    **{n: str(sampled[n]) if n in sampled else '' for n in choice_names},
                    **{f'{column}_{i}': v for column, key in schema.EVAL_COLUMNS
                       for i, v in enumerate(pad(res.get(key)))},
                    **{c: res.get(f'normalized_{c}') for c in schema.SCORE_COLUMNS},
                    schema.STATUS: r['status']})
  import pandas as pd  # pylint: disable=import-outside-toplevel
  numeric = ([f'{column}_{i}' for column, _ in schema.EVAL_COLUMNS for i in range(num_evals)]
             + list(schema.SCORE_COLUMNS))
  df = pd.DataFrame.from_records(records, columns=(
      list(schema.ID_COLUMNS) + choice_names + numeric + [schema.STATUS]))
  for c in numeric:
    df[c] = pd.to_numeric(df[c])
  if path.endswith('.csv'):
    data = df.to_csv(index=False)
  else:
    try:
      data = df.to_parquet(None, engine='pyarrow', index=False)
    except ImportError as e:
      raise ValueError('Parquet export needs pyarrow: pip install -e .[parquet]') from e
  runio.atomic_write(path, data)
