"""What leaves a sweep directory: the results table the analysis reads (``export``, in the
columns of ailgin.study.schema) and the portable copy that carries a sweep to another machine (a
directory, or one archive: ``ARCHIVE``, which ``unpack`` reads back; a long sweep can be kept as
several archives, each holding the runs the earlier ones do not)."""
import gzip
import json
import os
import shutil
import tarfile
from typing import Dict, List, Sequence, Set, Tuple, Union

from ailgin.run import checkpoints, runio
from ailgin.study import schema, sweeps


ARCHIVE = '.tar.gz'
# Left out of an archive: the checkpoints (a copy's runs are finished) and the TensorBoard
# events, whose scalars train.jsonl and eval.jsonl hold too.
ARCHIVE_LEAVES_OUT = (checkpoints.CHECKPOINT, 'tb')


def _finished_runs(workdir: str) -> Tuple[List[str], int]:
  """(the finished runs' directories, the number of started ones) of the sweep in ``workdir``."""
  runs = os.path.join(workdir, 'runs')
  if not os.path.isdir(runs):
    raise FileNotFoundError(f'{workdir} is not a sweep directory (it has no runs/).')
  finished, left_out = [], 0
  for rid in sorted(os.listdir(runs)):
    src = os.path.join(runs, rid)
    if os.path.exists(os.path.join(src, 'result.json')):
      finished.append(src)
    elif os.path.exists(os.path.join(src, checkpoints.CHECKPOINT)):
      left_out += 1
  return finished, left_out


def archived_runs(paths: Sequence[str]) -> Set[str]:
  """The run ids that the portable copy archives ``paths`` hold."""
  held: Set[str] = set()
  for path in paths:
    held.update(_run_id(m.name) for m in _members(path))
  return held


def _run_id(name: str) -> str:
  return os.path.normpath(name).split(os.sep)[1]


def _members(path: str) -> List[tarfile.TarInfo]:
  """The members of the archive ``path``, each a plain file or directory under runs/<run id>/,
  or a ValueError naming the first that is not."""
  try:
    with tarfile.open(path, 'r:gz') as tar:
      members = tar.getmembers()
  except (tarfile.TarError, EOFError, gzip.BadGzipFile) as e:
    raise ValueError(f'{path} is not a readable portable copy ({e}).') from e
  for m in members:
    parts = os.path.normpath(m.name).split(os.sep)
    if not (m.isfile() or m.isdir()) or len(parts) < 2 or parts[0] != 'runs':
      raise ValueError(f'{path}: {m.name!r} is not a run file of a portable copy.')
  return members


def portable_copy(workdir: str, dst: str, since: Sequence[str] = ()) -> Tuple[int, int]:
  """Copies the sweep in ``workdir`` to ``dst`` in a few MB: each finished run's files without its
  checkpoint (its result.json marks it finished); returns (finished, left out) counts. A started
  run is left out and starts again from the beginning, so that it ends as an uninterrupted run of
  its configuration and seed would: resumed without its replay it would not (it refills the
  replay with its current policy first; docs/runs.md). The copy has no
  index: the sweep's command with ``--workdir=dst`` writes one, skips the finished runs and runs
  the others. A ``dst`` ending in ARCHIVE is one compressed archive of the same runs (without
  their TensorBoard events either), the same bytes for the same runs, for ``unpack``. With
  ``since`` (earlier archives of the same sweep) only the finished runs they do not hold are
  written: the next part of a sweep kept in parts, so that each part adds only its new runs."""
  finished, left_out = _finished_runs(workdir)
  if since:
    held = archived_runs(since)
    finished = [src for src in finished if os.path.basename(src) not in held]
  if dst.endswith(ARCHIVE):
    _archive(finished, dst)
    return len(finished), left_out
  runio.require_new_directory(dst)
  for src in finished:
    shutil.copytree(src, os.path.join(dst, 'runs', os.path.basename(src)),
                    ignore=shutil.ignore_patterns(checkpoints.CHECKPOINT))
  os.makedirs(os.path.join(dst, 'runs'), exist_ok=True)
  return len(finished), left_out


def _archive(rundirs: List[str], path: str) -> None:
  """``rundirs`` as runs/<run id>/... in a gzip tar at ``path`` (a new file, written atomically),
  its members in name order with no owner and no time, so that the same runs give the same
  bytes."""
  if os.path.exists(path):
    raise FileExistsError(f'{path} exists: a portable copy goes to a new file.')
  with runio.atomic_path(path, ARCHIVE) as tmp, open(tmp, 'wb') as f:
    with gzip.GzipFile(filename='', fileobj=f, mode='wb', mtime=0) as zipped, \
        tarfile.open(fileobj=zipped, mode='w', format=tarfile.PAX_FORMAT) as tar:
      for src in rundirs:
        for root, dirs, files in os.walk(src):
          dirs[:] = sorted(d for d in dirs if d not in ARCHIVE_LEAVES_OUT)
          for name in sorted(f for f in files if f not in ARCHIVE_LEAVES_OUT):
            full = os.path.join(root, name)
            info = tarfile.TarInfo(os.path.join('runs', os.path.relpath(full,
                                                                        os.path.dirname(src))))
            info.size, info.mode = os.path.getsize(full), 0o644
            with open(full, 'rb') as data:
              tar.addfile(info, data)


def unpack(paths: Sequence[str], dst: str) -> int:
  """Unpacks the archives ``paths`` (a portable copy, or the parts of one) into the new sweep
  directory ``dst``; returns its runs. Only plain files under runs/<run id>/ are taken (tarfile's
  'data' filter as well: no link, device or path outside ``dst``), and a run held by two parts is
  refused: anything else is refused before a file is written."""
  runio.require_new_directory(dst)
  held: Dict[str, str] = {}
  for path in paths:
    for rid in sorted({_run_id(m.name) for m in _members(path)}):
      if rid in held:
        raise ValueError(f'{path} and {held[rid]} both hold run {rid}: the parts of a portable '
                         'copy hold different runs.')
      held[rid] = path
  for path in paths:
    with tarfile.open(path, 'r:gz') as tar:
      tar.extractall(dst, filter='data')
  return len(held)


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
  data: Union[str, bytes]
  if path.endswith('.csv'):
    data = df.to_csv(index=False)
  else:
    try:
      data = df.to_parquet(None, engine='pyarrow', index=False)
    except ImportError as e:
      raise ValueError('Parquet export needs pyarrow: pip install -e .[parquet]') from e
  runio.atomic_write(path, data)
