"""The sweep index, DIR/index.sqlite: one row per run (configuration, task, seed, status, error,
times, result), one per attempt of a run, and the sweep file the directory belongs to. Only the
driver writes it; the driver lock (DIR/driver.lock) makes one process the driver."""
import fcntl
import json
import os
import sqlite3
import threading
from typing import Any, List, Optional

from ailgin.study import processes


DRIVER_LOCK = 'driver.lock'  # In the sweep directory, held by its driver (claim_driver).


INDEX = 'index.sqlite'  # In the sweep directory, written by its driver only.


SCHEMA = """CREATE TABLE IF NOT EXISTS runs (
  run_id TEXT PRIMARY KEY, config_id INTEGER, task TEXT, seed INTEGER, config TEXT,
  status TEXT, error TEXT, started REAL, ended REAL, result TEXT, spec TEXT)"""


# spec: what else makes a run's configuration (the sweep's gin files and bindings, as JSON);
# meta: the sweep file the directory belongs to.
META = 'CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)'


# One row per attempt of a run (a Ray retry after its node died is another): where, when, how.
ATTEMPTS = """CREATE TABLE IF NOT EXISTS attempts (
  run_id TEXT, host TEXT, pid INTEGER, started REAL, ended REAL, outcome TEXT)"""


class Index:
  """The sweep index; only the driver process writes it (its threads through one lock).
  ``read_only``: opens an existing index without writing anything (--status, --dry_run)."""

  def __init__(self, workdir: str, read_only: bool = False):
    self.path = os.path.join(workdir, INDEX)
    self.lock = threading.Lock()
    try:
      if read_only:
        self.db = sqlite3.connect(f'file:{self.path}?mode=ro', uri=True, check_same_thread=False)
      else:
        os.makedirs(workdir, exist_ok=True)
        self.db = sqlite3.connect(self.path, check_same_thread=False)
        self.db.execute(SCHEMA)
        self.db.execute(META)
        self.db.execute(ATTEMPTS)
        columns = [r[1] for r in self.db.execute('PRAGMA table_info(runs)')]
        if 'spec' not in columns:  # An index of an earlier version: its runs' specs are taken.
          self.db.execute('ALTER TABLE runs ADD COLUMN spec TEXT')
        self.db.commit()
      self.db.execute('SELECT count(*) FROM runs').fetchone()
    except sqlite3.Error as e:
      raise RuntimeError(f'{self.path} is not a readable sweep index ({e}); move it away to '
                         'start the sweep\'s index afresh (finished runs are found again in '
                         'runs/).') from e

  def claim(self, sweep_path: str) -> None:
    """Records the sweep file this directory belongs to; RuntimeError naming both where it
    belongs to another."""
    name = os.path.basename(sweep_path)
    row = self.db.execute("SELECT value FROM meta WHERE key = 'sweep'").fetchone()
    if row is None:
      self.db.execute("INSERT INTO meta VALUES ('sweep', ?)", (name,))
    elif row[0] != name:
      raise RuntimeError(f'{os.path.dirname(self.path)} belongs to the sweep file {row[0]!r}, not '
                         f'{sweep_path!r}: use a new --workdir.')

  def add(self, run_id: str, config_id: int, task: str, seed: int, sampled: dict,
          spec: dict) -> None:
    """Adds a pending run, or checks that the one of this id has this configuration."""
    config = json.dumps(sampled)
    spec_json = json.dumps(spec)
    old = self.db.execute('SELECT config, spec FROM runs WHERE run_id = ?', (run_id,)).fetchone()
    if old is None:
      self.db.execute('INSERT INTO runs (run_id, config_id, task, seed, config, status, spec) '
                      "VALUES (?, ?, ?, ?, ?, 'pending', ?)",
                      (run_id, config_id, task, seed, config, spec_json))
    elif old[0] != config or old[1] not in (None, spec_json):
      raise RuntimeError(f'{os.path.dirname(self.path)}: its run {run_id} was {old[0]} '
                         f'{old[1] or ""}, this sweep\'s is {config} {spec_json}: the directory '
                         'holds another sweep; use a new --workdir.')
    elif old[1] is None:
      self.db.execute('UPDATE runs SET spec = ? WHERE run_id = ?', (spec_json, run_id))

  def add_attempts(self, run_id: str, rundir: str, since: float, outcome: Optional[str]) -> None:
    """Records the attempts of a run that ended with ``outcome`` ('done', 'failed' or 'stopped'
    by a signal), as its log.txt has them from ``since`` (this driver's submission) on: the last
    with ``outcome``, each earlier one 'lost' (its worker or node died; Ray retried the run)."""
    found = processes.attempts(rundir, since)
    with self.lock:
      for i, (host, pid, started, ended, _) in enumerate(found):
        self.db.execute('INSERT INTO attempts VALUES (?, ?, ?, ?, ?, ?)',
                        (run_id, host, pid, started, ended if ended else None,
                         outcome if i == len(found) - 1 else 'lost'))
      self.db.commit()

  def attempt_rows(self) -> List[dict]:
    with self.lock:
      cur = self.db.execute('SELECT run_id, host, pid, started, ended, outcome FROM attempts '
                            'ORDER BY run_id, started')
      keys = [d[0] for d in cur.description]
      return [dict(zip(keys, r)) for r in cur.fetchall()]

  def set(self, run_id: str, **fields: Any) -> None:
    cols = ', '.join(f'{k} = ?' for k in fields)
    with self.lock:
      self.db.execute(f'UPDATE runs SET {cols} WHERE run_id = ?', (*fields.values(), run_id))
      self.db.commit()

  def rows(self) -> List[dict]:
    with self.lock:
      try:
        cur = self.db.execute('SELECT run_id, config_id, task, seed, config, status, error, '
                              'started, ended, result FROM runs ORDER BY config_id, task, seed')
      except sqlite3.Error as e:
        raise RuntimeError(f'{self.path} is not a readable sweep index ({e}).') from e
      keys = [d[0] for d in cur.description]
      return [dict(zip(keys, r)) for r in cur.fetchall()]

  def commit(self) -> None:
    self.db.commit()


def claim_driver(workdir: str) -> Any:
  """The lock (an exclusive flock on DIR/driver.lock, released when the returned file is closed
  or the process dies) that makes this process the sweep directory's one driver; RuntimeError
  when another process holds it."""
  f = open(os.path.join(workdir, DRIVER_LOCK), 'a+')  # pylint: disable=consider-using-with
  try:
    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
  except BlockingIOError:
    f.seek(0)
    pid = f.read().strip() or 'unknown'
    f.close()
    raise RuntimeError(f'{workdir} is driven by another ailgin-sweep (pid {pid}): one driver per '
                       'sweep directory (--status, --export and --dry_run read it '
                       'safely)') from None
  f.truncate(0)
  f.write(str(os.getpid()))
  f.flush()
  return f


def driver_running(workdir: str) -> bool:
  """Whether a process drives the sweep in ``workdir`` now."""
  try:
    claim_driver(workdir).close()
  except RuntimeError:
    return True
  return False


def read_index(workdir: str) -> List[dict]:
  """The index rows of the sweep in ``workdir``, [] where it has no index yet (nothing written)."""
  if not os.path.exists(os.path.join(workdir, INDEX)):
    return []
  return Index(workdir, read_only=True).rows()
