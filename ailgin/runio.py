"""Run directory I/O: atomic files, checkpoints and metric writers (JSONL, CSV, TensorBoard)."""
import csv
import io
import json
import math
import os
import pickle
import shlex
import tempfile

import jax
import numpy as np

CHECKPOINT = 'checkpoint.pkl'


def atomic_write(path, data):
  """Writes ``data`` (str or bytes) to ``path`` through a temporary file and ``os.replace``."""
  directory = os.path.dirname(os.path.abspath(path))
  os.makedirs(directory, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=directory, suffix='.tmp')
  os.chmod(tmp, 0o644)
  with os.fdopen(fd, 'wb') as f:
    f.write(data.encode() if isinstance(data, str) else data)
    f.flush()
    os.fsync(f.fileno())
  os.replace(tmp, path)


def command_line(argv):
  """The command as a user would type it: console-script or ``python -m`` form, then the args."""
  program = os.path.basename(argv[0])
  if program.endswith('.py'):
    program = f'python -m ailgin.{program[:-3]}'
  return ' '.join([program] + [shlex.quote(a) for a in argv[1:]])


def jsonable(value):
  if isinstance(value, float) and math.isinf(value):
    return 'inf' if value > 0 else '-inf'
  if isinstance(value, (np.floating, np.integer)):
    return jsonable(value.item())
  if isinstance(value, dict):
    return {k: jsonable(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [jsonable(v) for v in value]
  return value


def write_json(path, obj):
  atomic_write(path, json.dumps(jsonable(obj), indent=2, sort_keys=False) + '\n')


def save_checkpoint(workdir, state):
  """Pickles a pytree of numpy arrays and Python values (jax arrays fetched to the host)."""
  atomic_write(os.path.join(workdir, CHECKPOINT), pickle.dumps(jax.device_get(state), protocol=4))


def load_checkpoint(workdir):
  path = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(path):
    return None
  with open(path, 'rb') as f:
    return pickle.load(f)


def end_episode(state, episode_return, length):
  """Records an ended training episode in a run's ``state`` (its return and length are logged
  with the next train row)."""
  state['last_return'] = float(episode_return)
  state['episodes'].append((float(episode_return), int(length)))
  state['episode'] += 1


class MetricsWriter:
  """Appends rows to ``<name>.jsonl`` and ``<name>.csv`` and scalars to TensorBoard.

  On resume, ``truncate(step)`` drops rows written after the checkpoint's step, so a resumed run
  ends with the same files as an uninterrupted one.
  """

  def __init__(self, workdir, names=('train', 'eval')):
    self.workdir = workdir
    self.names = names
    self._tb = None

  def _paths(self, name):
    return (os.path.join(self.workdir, f'{name}.jsonl'), os.path.join(self.workdir, f'{name}.csv'))

  def truncate(self, step):
    for name in self.names:
      jsonl, csv_path = self._paths(name)
      rows = self.read(name)
      kept = [r for r in rows if r['step'] <= step]
      if os.path.exists(jsonl):
        atomic_write(jsonl, ''.join(json.dumps(r) + '\n' for r in kept))
      if os.path.exists(csv_path):
        atomic_write(csv_path, _csv_text(kept))

  def read(self, name):
    jsonl, _ = self._paths(name)
    if not os.path.exists(jsonl):
      return []
    with open(jsonl) as f:
      return [json.loads(line) for line in f if line.strip()]

  def tensorboard(self, purge_step=None):
    if self._tb is None:
      from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
      self._tb = SummaryWriter(os.path.join(self.workdir, 'tb'), purge_step=purge_step)
    return self._tb

  def write(self, name, row):
    row = jsonable({k: (float(v) if hasattr(v, 'dtype') else v) for k, v in row.items()})
    jsonl, csv_path = self._paths(name)
    with open(jsonl, 'a') as f:
      f.write(json.dumps(row) + '\n')
    rows = self.read(name)
    atomic_write(csv_path, _csv_text(rows))
    tb = self.tensorboard()
    for k, v in row.items():
      if k != 'step' and isinstance(v, (int, float)) and not isinstance(v, bool):
        tb.add_scalar(f'{name}/{k}', v, row['step'])
    tb.flush()

  def close(self):
    if self._tb is not None:
      self._tb.close()


def _csv_text(rows):
  if not rows:
    return ''
  keys = []
  for r in rows:
    keys += [k for k in r if k not in keys]
  out = io.StringIO()
  writer = csv.DictWriter(out, keys)
  writer.writeheader()
  writer.writerows(rows)
  return out.getvalue()
