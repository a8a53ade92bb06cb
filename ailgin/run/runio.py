"""Run directory files: atomic writes (and the temporaries a killed one leaves), JSON records, the
command line a run was started with."""
import contextlib
import glob
import json
import math
import os
import shlex
import tempfile
from typing import Any, Iterator, Sequence, Union

import numpy as np


def atomic_write(path: str, data: Union[str, bytes]) -> None:
  """Writes ``data`` (str or bytes) to ``path`` through a temporary file and ``os.replace``."""
  with atomic_path(path) as tmp:
    with open(tmp, 'wb') as f:
      f.write(data.encode() if isinstance(data, str) else data)
      f.flush()
      os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = '') -> Iterator[str]:
  """A temporary file's name beside ``path`` (ending in ``.tmp`` + ``suffix``, for a writer
  that reads the format off the name) for the caller to write; it replaces ``path`` when the
  block ends, and is removed when the block raises."""
  directory = os.path.dirname(os.path.abspath(path))
  os.makedirs(directory, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=directory, prefix=TMP_PREFIX, suffix='.tmp' + suffix)
  os.close(fd)
  try:
    os.chmod(tmp, 0o644)
    yield tmp
    os.replace(tmp, path)
  except BaseException as e:  # A full disk, a size limit: leave no partial file behind.
    with contextlib.suppress(OSError):
      os.unlink(tmp)
    if isinstance(e, OSError) and not e.filename:  # Name the file it was writing.
      raise OSError(e.errno, e.strerror, path) from e
    raise


TMP_PREFIX = '.ailgin-'  # Of atomic_write's temporary files.


def remove_stale_temporaries(directory: str) -> int:
  """Removes what interrupted atomic writes (a kill between write and rename) left in
  ``directory`` and its subdirectories (policies/); returns how many. Only a run's own process
  writes its directory, so at its start every such file is stale."""
  stale = (glob.glob(os.path.join(glob.escape(directory), f'{TMP_PREFIX}*.tmp*'))
           + glob.glob(os.path.join(glob.escape(directory), '*', f'{TMP_PREFIX}*.tmp*')))
  for path in stale:
    with contextlib.suppress(OSError):
      os.unlink(path)
  return len(stale)


def command_line(argv: Sequence[str]) -> str:
  """The command as a user would type it: console-script or ``python -m`` form, then the args."""
  program = os.path.basename(argv[0])
  if program.endswith('.py'):
    parts = os.path.abspath(argv[0])[:-len('.py')].split(os.sep)
    if 'ailgin' in parts:  # python -m ailgin.commands.train ...
      program = 'python -m ' + '.'.join(parts[len(parts) - 1 - parts[::-1].index('ailgin'):])
    else:  # A script: python bench/learning.py ...
      program = f'python {argv[0]}'
  return ' '.join([program] + [shlex.quote(a) for a in argv[1:]])


def jsonable(value: Any) -> Any:
  """``value`` as standard JSON: infinities as 'inf' / '-inf', NaN as null (JSON has neither)."""
  if isinstance(value, float) and math.isinf(value):
    return 'inf' if value > 0 else '-inf'
  if isinstance(value, float) and math.isnan(value):
    return None
  if isinstance(value, (np.floating, np.integer)):
    return jsonable(value.item())
  if isinstance(value, dict):
    return {k: jsonable(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [jsonable(v) for v in value]
  return value


def write_json(path: str, obj: Any) -> None:
  atomic_write(path, json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + '\n')


def require_new_directory(path: str) -> None:
  """Raises FileExistsError where ``path`` is a directory with something in it."""
  if os.path.exists(path) and os.listdir(path):
    raise FileExistsError(f'{path} exists and is not empty; name a new directory.')
