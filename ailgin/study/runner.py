"""The sweep runner behind ailgin-sweep (ailgin.commands.sweep, whose help shows its use).

Each (configuration, task, seed) run is its own process (gin state is global), launched by an
executor: ``LocalExecutor`` (a pool of concurrent subprocesses) or ``RayExecutor`` (a Ray task
per run). Each run claims cores of its own (``claim_cores``) and dies with the process that
started it (``die_with_parent``). The driver alone writes the ``Index`` (DIR/index.sqlite);
``run_sweep`` skips finished runs (those whose directory holds the run's result.json, so
finished runs copied into a new sweep directory count) and re-queues the others, which resume
from their checkpoints; ``export`` writes the results table the analysis reads;
``portable_copy`` carries a sweep to another machine.
"""
import concurrent.futures
import contextlib
import ctypes
import fcntl
import json
import os
import re
import shlex
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time

from ailgin import config
from ailgin.run import runio
from ailgin.study import sweeps


PARENT_PID_ENV = 'AILGIN_PARENT_PID'
DRIVER_LOCK = 'driver.lock'  # In the sweep directory, held by its driver (claim_driver).
INDEX = 'index.sqlite'  # In the sweep directory, written by its driver only.


def die_with_parent():
  """Where the environment names a parent process (sweep runs): on Linux, ask for SIGTERM when
  it dies, so a killed sweep driver or worker leaves no orphan run behind to collide with its
  re-run; exit at once if it is already gone."""
  parent = os.environ.get(PARENT_PID_ENV)
  if parent is None or not sys.platform.startswith('linux'):
    return
  ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
  if os.getppid() != int(parent):
    sys.exit('ailgin-train: the sweep process that started this run is gone.')


# Shared by every sweep on the machine; AILGIN_CORE_LOCK_DIR gives a group of sweeps its own.
CORE_LOCK_DIR = os.environ.get('AILGIN_CORE_LOCK_DIR',
                               os.path.join(tempfile.gettempdir(), 'ailgin-cores'))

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

  def __init__(self, workdir, read_only=False):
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

  def claim(self, sweep_path):
    """Records the sweep file this directory belongs to; RuntimeError naming both where it
    belongs to another."""
    name = os.path.basename(sweep_path)
    row = self.db.execute("SELECT value FROM meta WHERE key = 'sweep'").fetchone()
    if row is None:
      self.db.execute("INSERT INTO meta VALUES ('sweep', ?)", (name,))
    elif row[0] != name:
      raise RuntimeError(f'{os.path.dirname(self.path)} belongs to the sweep file {row[0]!r}, not '
                         f'{sweep_path!r}: use a new --workdir.')

  def add(self, run_id, config_id, task, seed, sampled, spec):
    """Adds a pending run, or checks that the one of this id has this configuration."""
    config = json.dumps(sampled)
    spec = json.dumps(spec)
    old = self.db.execute('SELECT config, spec FROM runs WHERE run_id = ?', (run_id,)).fetchone()
    if old is None:
      self.db.execute('INSERT INTO runs (run_id, config_id, task, seed, config, status, spec) '
                      "VALUES (?, ?, ?, ?, ?, 'pending', ?)",
                      (run_id, config_id, task, seed, config, spec))
    elif old[0] != config or old[1] not in (None, spec):
      raise RuntimeError(f'{os.path.dirname(self.path)}: its run {run_id} was {old[0]} '
                         f'{old[1] or ""}, this sweep\'s is {config} {spec}: the directory holds '
                         'another sweep; use a new --workdir.')
    elif old[1] is None:
      self.db.execute('UPDATE runs SET spec = ? WHERE run_id = ?', (spec, run_id))

  def add_attempts(self, run_id, rundir, since, outcome):
    """Records the attempts of a run that ended with ``outcome`` ('done' or 'failed'), as its
    log.txt has them from ``since`` (this driver's submission) on: the last with ``outcome``,
    each earlier one 'lost' (its worker or node died; Ray retried the run)."""
    found = attempts(rundir, since)
    with self.lock:
      for i, (host, pid, started, ended, _) in enumerate(found):
        self.db.execute('INSERT INTO attempts VALUES (?, ?, ?, ?, ?, ?)',
                        (run_id, host, pid, started, ended if ended else None,
                         outcome if i == len(found) - 1 else 'lost'))
      self.db.commit()

  def attempt_rows(self):
    with self.lock:
      cur = self.db.execute('SELECT run_id, host, pid, started, ended, outcome FROM attempts '
                            'ORDER BY run_id, started')
      keys = [d[0] for d in cur.description]
      return [dict(zip(keys, r)) for r in cur.fetchall()]

  def set(self, run_id, **fields):
    cols = ', '.join(f'{k} = ?' for k in fields)
    with self.lock:
      self.db.execute(f'UPDATE runs SET {cols} WHERE run_id = ?', (*fields.values(), run_id))
      self.db.commit()

  def rows(self):
    with self.lock:
      try:
        cur = self.db.execute('SELECT run_id, config_id, task, seed, config, status, error, '
                              'started, ended, result FROM runs ORDER BY config_id, task, seed')
      except sqlite3.Error as e:
        raise RuntimeError(f'{self.path} is not a readable sweep index ({e}).') from e
      keys = [d[0] for d in cur.description]
      return [dict(zip(keys, r)) for r in cur.fetchall()]

  def commit(self):
    self.db.commit()


def run_id(config_id, task, seed):
  return f'c{config_id:06d}-{task}-s{seed}'


def train_args(workdir, rid, seed, files, bindings):
  """The ailgin.commands.train arguments of one run (its directory is DIR/runs/<run id>)."""
  return ([f'--workdir={os.path.join(workdir, "runs", rid)}', f'--seed={seed}', '--noprogress']
          + [f'--gin_files={f}' for f in files] + [f'--gin_bindings={b}' for b in bindings])


def claim_driver(workdir):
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


def driver_running(workdir):
  """Whether a process drives the sweep in ``workdir`` now."""
  try:
    claim_driver(workdir).close()
  except RuntimeError:
    return True
  return False


def claim_cores(count, poll_seconds=1.0, lock_dir=None, log=sys.stderr):
  """Claims ``count`` of this process's CPUs for one run; returns (cores, lock files).

  A core is claimed by an exclusive flock on ``<lock_dir>/cpu<N>.lock`` (default
  CORE_LOCK_DIR), held until the files are closed or the process dies, so the runs of every
  sweep on this machine, local workers and Ray tasks alike, never share a core. Waits until
  ``count`` cores are free, saying so once in ``log`` (the run's log.txt, which --status reads).
  """
  lock_dir = lock_dir or CORE_LOCK_DIR
  allowed = sorted(os.sched_getaffinity(0))
  if count > len(allowed):
    raise RuntimeError(f'--cores_per_run={count}, but this machine lets runs use '
                       f'{len(allowed)} cores.')
  os.makedirs(lock_dir, exist_ok=True)
  waiting = False
  while True:
    held = []
    for cpu in allowed:
      f = open(os.path.join(lock_dir, f'cpu{cpu}.lock'), 'w')  # pylint: disable=consider-using-with
      try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
      except BlockingIOError:
        f.close()
        continue
      held.append((cpu, f))
      if len(held) == count:
        return [c for c, _ in held], [f for _, f in held]
    for _, f in held:
      f.close()
    if not waiting:
      print(f'{WAITING} {count} free core(s) of {allowed}: the others are claimed by runs '
            f'holding locks in {lock_dir}', file=log, flush=True)
      waiting = True
    time.sleep(poll_seconds)


def pinned(cores):
  """(environment, Python command) that run ``python ARGS`` on ``cores`` only: the command sets
  its own affinity, then execs the real one, so the affinity holds from the start and sizes
  XLA's CPU thread pools; the BLAS / OpenMP pools are sized to match. (Setting it between fork
  and exec instead would run Python code in the child of a multithreaded parent.)"""
  n = str(len(cores))
  env = {'OMP_NUM_THREADS': n, 'OPENBLAS_NUM_THREADS': n, 'MKL_NUM_THREADS': n}
  code = (f'import os, sys; os.sched_setaffinity(0, {sorted(cores)}); '
          'os.execv(sys.executable, [sys.executable] + sys.argv[1:])')
  return env, [sys.executable, '-c', code]


def forward_import_paths(sweep_path):
  """Sets PYTHONPATH for the runs this driver starts: this ailgin's directory first (a run runs
  the driver's code, a worktree's included), the entries it had (made absolute), and the sweep
  file's directory (for the user modules its launch files name: a ``module:EnvId`` task, a gin
  import)."""
  entries = [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]
  paths = []
  own = [] if config.REPO_ROOT.endswith(('site-packages', 'dist-packages')) else [config.REPO_ROOT]
  for p in own + [os.path.abspath(p) for p in entries] + [
      os.path.dirname(os.path.abspath(sweep_path))]:
    if p not in paths:
      paths.append(p)
  os.environ['PYTHONPATH'] = os.pathsep.join(paths)


# What of the driver's environment its runs need, beside every AILGIN_* variable (the core lock
# directory, the score table): passed to each Ray task, whose worker has its node's environment
# (a local run inherits the driver's).
FORWARDED_ENV = ('PYTHONPATH', 'MINARI_DATASETS_PATH', 'XLA_FLAGS', 'JAX_PLATFORMS',
                 'JAX_ENABLE_X64', 'TF_CPP_MIN_LOG_LEVEL')
# The lines execute_run writes in a run's log.txt (--status and the index read them).
ATTEMPT, WAITING = '[ailgin-sweep] attempt on', '[ailgin-sweep] waiting for'
ENDED, TIME_FORMAT = '[ailgin-sweep] attempt ended', '%Y-%m-%d %H:%M:%S'
_ATTEMPT_LINE = re.compile(r'\[ailgin-sweep\] attempt on host (\S+) \(pid (\d+)\) at (.+)$')


def attempts(rundir, since=0.0):
  """The attempts a run's log.txt records from time ``since`` on: (host, pid, started, ended,
  exit code) each, ended and exit code None for one whose worker or node died before it ended."""
  out = []
  try:
    with open(os.path.join(rundir, 'log.txt'), errors='replace') as f:
      lines = [line.rstrip('\n') for line in f if line.startswith('[ailgin-sweep] attempt')]
  except OSError:
    return out
  for line in lines:
    m = _ATTEMPT_LINE.match(line)
    if m:
      started = time.mktime(time.strptime(m.group(3), TIME_FORMAT))
      if started >= int(since):
        out.append([m.group(1), int(m.group(2)), started, None, None])
    elif line.startswith(ENDED) and out and out[-1][3] is None:
      stamp, _, code = line[len(ENDED) + len(' at '):].partition(': exit code ')
      out[-1][3] = time.mktime(time.strptime(stamp, TIME_FORMAT))
      out[-1][4] = int(code)
  return [tuple(a) for a in out]


def run_environment(gpus_per_run=0):
  """The variables each run of this driver starts with on any node: FORWARDED_ENV and AILGIN_*
  as the driver has them (its core lock directory always), and where runs share GPUs, JAX told
  not to preallocate (its default takes 75% of a GPU) and, for a fraction of one, to keep to
  it."""
  env = {k: v for k, v in os.environ.items() if k in FORWARDED_ENV or k.startswith('AILGIN_')}
  env.pop(PARENT_PID_ENV, None)
  env['AILGIN_CORE_LOCK_DIR'] = CORE_LOCK_DIR
  if gpus_per_run:
    env['XLA_PYTHON_CLIENT_PREALLOCATE'] = 'false'
    if gpus_per_run < 1:
      env['XLA_PYTHON_CLIENT_MEM_FRACTION'] = f'{0.95 * gpus_per_run:.3f}'
  return env


def execute_run(args, log_path, cores_per_run=0, cwd=None, env=None, where=None):
  """Runs ``python -m ailgin.commands.train args`` with this process's Python, appending its
  output to ``log_path``, on ``cores_per_run`` claimed cores (0: unpinned); raises RuntimeError
  with the run's own error line when it fails. Every executor calls this (the Ray one on a
  cluster node, with that node's Python and checkout). The run starts in ``cwd`` (the driver's
  working directory, so that relative paths in its gin files mean what they mean there) where
  this machine has it, else in the repository, with ``env`` (``run_environment``) over this
  process's environment. Each attempt is a line of the run's log: ``where`` (default: the
  host), process, time; a wait for free cores is another."""
  python = [sys.executable]
  env = {**os.environ, **(env or {}), PARENT_PID_ENV: str(os.getpid())}  # Dies with this process.
  cores, locks = None, []
  with open(log_path, 'a') as log:
    log.write(f'{ATTEMPT} host {where or socket.gethostname()} (pid {os.getpid()}) at '
              f'{time.strftime(TIME_FORMAT)}\n')
    log.flush()
    try:
      if cores_per_run:
        cores, locks = claim_cores(cores_per_run, lock_dir=env.get('AILGIN_CORE_LOCK_DIR'),
                                   log=log)
        thread_env, python = pinned(cores)
        env.update(thread_env)
        log.write(f'[ailgin-sweep] pinned to cores {cores}\n')
        log.flush()
      cmd = python + ['-m', 'ailgin.commands.train', *args]
      proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            cwd=cwd if cwd and os.path.isdir(cwd) else config.REPO_ROOT)
    finally:
      for f in locks:
        f.close()
    log.write(f'{ENDED} at {time.strftime(TIME_FORMAT)}: exit code {proc.returncode}\n')
  if proc.returncode != 0:
    with open(log_path) as f:
      tail = f.read()[-2000:]
    lines = [line for line in tail.strip().splitlines() if not line.startswith(ENDED)] or ['']
    # The entry point's own one-line error if it printed one, else the last line.
    message = next((line for line in reversed(lines) if line.startswith('ailgin-train:')),
                   lines[-1])
    raise RuntimeError(f'exit code {proc.returncode}: {message}')


class LocalExecutor:
  """Up to ``workers`` runs at once, each a subprocess of this machine."""

  def __init__(self, index, workers, cores_per_run=1):
    self.index, self.cores_per_run, self.cwd = index, cores_per_run, os.getcwd()
    self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)

  def submit(self, rid, args, log_path):
    def job():
      self.index.set(rid, status='running', started=time.time(), error=None)
      execute_run(args, log_path, self.cores_per_run, self.cwd)
    return self.pool.submit(job)

  def shutdown(self):
    self.pool.shutdown()


# In the sweep directory: a token the Ray driver writes, which a node must read there, at the
# same path, before it takes a run (``ray_run``).
NODE_CHECK = 'ray-node-check'
NODE_ID_LABEL = 'ray.io/node-id'  # Ray's label of every node: its node id.


class SweepNotSeen(RuntimeError):
  """A Ray node that does not see what a run needs at the driver's paths: the sweep directory
  (its token) or a gin file."""

  def __init__(self, node, host, path):
    super().__init__(node, host, path)
    self.node, self.host, self.path = node, host, path

  def __str__(self):
    return f'node {self.node[:8]} on host {self.host} does not see {self.path}'


def ray_run(check, needed, args, log_path, cores_per_run, cwd, env):
  """A run as a Ray task: ``execute_run`` once this node reads the driver's token at ``check``
  (token path, token) and has every path of ``needed``; else SweepNotSeen, before anything is
  written."""
  import ray  # pylint: disable=import-outside-toplevel
  node, host = ray.get_runtime_context().get_node_id(), socket.gethostname()
  path, token = check
  try:
    with open(path) as f:
      seen = f.read() == token
  except OSError:
    seen = False
  if not seen:
    raise SweepNotSeen(node, host, os.path.dirname(path))
  for p in needed:
    if not os.path.exists(p):
      raise SweepNotSeen(node, host, p)
  execute_run(args, log_path, cores_per_run, cwd, env, where=f'{host}/{node[:8]}')


class RayExecutor:
  """Each run a Ray task (``ray_run``) with its own CPU/GPU request, retried up to
  ``max_retries`` times when its worker or node dies (a run that fails is not retried: it
  is recorded as failed). The sweep directory must be on storage every node sees, at the same
  path, and ailgin installed on every node: a node that does not see the directory or a run's
  gin files is reported once (a line to ``out``) and given no more runs; its run goes to
  another."""

  def __init__(self, index, address=None, cpus_per_run=1, gpus_per_run=0, max_retries=3,
               num_cpus=None, cores_per_run=0, out=None):
    try:
      import ray  # pylint: disable=import-outside-toplevel
    except ImportError as e:
      raise RuntimeError('--backend=ray needs Ray: pip install -e .[ray]') from e
    self.ray, self.index, self.cores_per_run, self.cwd = ray, index, cores_per_run, os.getcwd()
    self.env, self.out = run_environment(gpus_per_run), out or sys.stderr
    self.needs = {'CPU': cpus_per_run, 'GPU': gpus_per_run}
    self.check = (os.path.join(os.path.dirname(index.path), NODE_CHECK), os.urandom(16).hex())
    runio.atomic_write(*self.check)
    self.unseen, self.lock = set(), threading.Lock()  # Nodes given no more runs.
    if not ray.is_initialized():  # No address: a Ray of this process, not a cluster found.
      ray.init(address=address or 'local', num_cpus=num_cpus, include_dashboard=False,
               log_to_driver=False)
    self.task, self.options = ray.remote(ray_run), dict(
        num_cpus=cpus_per_run, num_gpus=gpus_per_run, max_retries=max_retries,
        retry_exceptions=False)

  def submit(self, rid, args, log_path):
    self.index.set(rid, status='running', started=time.time(), error=None)  # Queued or running.
    outer = concurrent.futures.Future()
    self._start(outer, args, log_path)
    return outer

  def _start(self, outer, args, log_path):
    options = dict(self.options)
    with self.lock:
      if self.unseen:
        options['label_selector'] = {NODE_ID_LABEL: f'!in({",".join(sorted(self.unseen))})'}
    needed = [a.split('=', 1)[1] for a in args if a.startswith('--gin_files=')]
    ref = self.task.options(**options).remote(self.check, needed, args, log_path,
                                              self.cores_per_run, self.cwd, self.env)
    ref.future().add_done_callback(lambda f: self._ended(f, outer, args, log_path))

  def _ended(self, future, outer, args, log_path):
    try:
      self._settle(future, outer, args, log_path)
    except Exception as e:  # pylint: disable=broad-except  # Never a future left unsettled.
      outer.set_exception(e)

  def _settle(self, future, outer, args, log_path):
    error = future.exception()
    error = getattr(error, 'cause', None) or error  # A task's own exception, not Ray's wrapper.
    if not isinstance(error, SweepNotSeen):
      if error is None:
        outer.set_result(None)
      else:
        outer.set_exception(error)
      return
    with self.lock:
      if error.node not in self.unseen:
        self.unseen.add(error.node)
        print(f'[sweep] {error}: it is given no more runs', file=self.out, flush=True)
      able = {n['NodeID'] for n in self.ray.nodes() if n['Alive'] and all(
          n['Resources'].get(k, 0) >= v for k, v in self.needs.items() if v)}
      if not able - self.unseen:
        outer.set_exception(RuntimeError(
            f'no node of the Ray cluster that can take a run sees {error.path} (the sweep '
            'directory and launch files must be at the same paths on every node)'))
        return
    self._start(outer, args, log_path)

  def shutdown(self):
    self.ray.shutdown()


def unrecorded_finished(workdir, rows):
  """The runs whose directory holds a result.json that ``rows`` (the index) does not record as
  done: copied in (a portable copy has no index) or finished as their driver died. The sweep's
  command records them (``run_sweep``)."""
  runs = os.path.join(workdir, 'runs')
  done = {r['run_id'] for r in rows if r['status'] == 'done'}
  return sorted(rid for rid in (os.listdir(runs) if os.path.isdir(runs) else ())
                if rid not in done and os.path.exists(os.path.join(runs, rid, 'result.json')))


def read_index(workdir):
  """The index rows of the sweep in ``workdir``, [] where it has no index yet (nothing written)."""
  if not os.path.exists(os.path.join(workdir, INDEX)):
    return []
  return Index(workdir, read_only=True).rows()


def summary(rows, workdir=None):
  """'done: 3, pending: 12, running: 2': the runs per status in the index; with ``workdir``,
  the running ones split by what their logs say (``run_state``): queued, waiting for a core,
  running."""
  counts = {}
  for r in rows:
    status = r['status']
    if status == 'running' and workdir is not None:
      status = run_state(os.path.join(workdir, 'runs', r['run_id']))
    counts[status] = counts.get(status, 0) + 1
  return ', '.join(f'{k}: {v}' for k, v in sorted(counts.items())) or 'no runs'


def run_state(rundir, marks=None):
  """What a run the index marks running is doing, from its log.txt's ``marks`` (``_log_marks``)
  and metrics: 'queued' (no attempt yet: Ray has not given it a worker), 'waiting for a core'
  or 'running'."""
  marks = _log_marks(rundir) if marks is None else marks
  if not marks and not run_steps(rundir)[0]:
    return 'queued'
  return 'waiting for a core' if marks and marks[-1].startswith(WAITING) else 'running'


def run_steps(rundir):
  """(env steps a run has logged, env steps it runs in all or None before it starts), from its
  own files (the total from the config.gin it writes at its start, which binds every macro)."""
  try:
    with open(os.path.join(rundir, 'config.gin')) as f:
      total = re.search(r'^num_env_steps = (\d+)$', f.read(), re.M)
  except FileNotFoundError:
    total = None
  train = runio.MetricsWriter(rundir).read('train')
  return (train[-1]['step'] if train else 0), (int(total.group(1)) if total else None)


def _log_marks(rundir):
  """The driver's lines in a run's log.txt (ATTEMPT, WAITING, pinned) since its last attempt."""
  try:
    with open(os.path.join(rundir, 'log.txt'), errors='replace') as f:
      marks = [line.strip() for line in f if line.startswith('[ailgin-sweep] ')]
  except OSError:
    return []
  starts = [i for i, line in enumerate(marks) if line.startswith(ATTEMPT)]
  return marks[starts[-1]:] if starts else []


def attempt_lines(workdir):
  """A line per lost attempt the index records (a run retried after its worker or node died)."""
  path = os.path.join(workdir, INDEX)
  if not os.path.exists(path):
    return []
  try:
    rows = Index(workdir, read_only=True).attempt_rows()
  except sqlite3.Error:  # An index of an earlier version: no attempts table.
    return []
  return [f"{a['run_id']}: attempt on host {a['host']} (pid {a['pid']}) at "
          f"{time.strftime(TIME_FORMAT, time.localtime(a['started']))} lost (its worker or node "
          'died), retried' for a in rows if a['outcome'] == 'lost']


def run_lines(workdir, rows):
  """One line per running or failed run: how far it got (env steps of its total, its last
  evaluation) or its error."""
  lines = []
  for r in rows:
    if r['status'] == 'failed':
      lines.append(f"failed {r['run_id']}: {r['error']}")
    elif r['status'] == 'running':
      rundir = os.path.join(workdir, 'runs', r['run_id'])
      marks = _log_marks(rundir)
      state = run_state(rundir, marks)
      if state == 'queued':
        lines.append(f"queued {r['run_id']}: not started on any node yet")
        continue
      if state == 'waiting for a core':
        lines.append(f"waiting {r['run_id']}: {marks[-2][len(ATTEMPT):].strip()}; "
                     f"{marks[-1][len('[ailgin-sweep] '):]}")
        continue
      step, total = run_steps(rundir)
      line = f"running {r['run_id']}: {step:,}{f' of {total:,}' if total else ''} env steps"
      evals = runio.MetricsWriter(rundir).read('eval')
      if evals:
        e = evals[-1]
        score = e.get('normalized_return')
        line += (f"; evaluation {e['eval_index'] + 1} at {e['step']:,}: "
                 + (f'{score:.2f} normalized' if score is not None
                    else f"return {e['return']:.0f}"))
      lines.append(line)
  return lines


class DriverProgress:
  """A driver's work in runs, a started run counting the share of its env steps logged: so the
  rate and the time left are known within minutes of the start, not at the first finished run,
  and a run resumed half-way counts half."""

  def __init__(self, workdir, run_ids):
    self.workdir, self.run_ids = workdir, set(run_ids)
    self.first = {}  # Run id -> share done when this driver first saw it running.
    self.finished = []

  def share(self, rid):
    step, total = run_steps(os.path.join(self.workdir, 'runs', rid))
    return min(step / total, 1.0) if total else 0.0

  def done_and_left(self, rows):
    """(runs' worth done by this driver, runs' worth left) given the index ``rows``."""
    done = sum(1.0 - self.first.get(rid, 0.0) for rid in self.finished)
    left = 0.0
    for r in rows:
      rid = r['run_id']
      if rid not in self.run_ids:
        continue
      if r['status'] == 'running':
        share = self.share(rid)
        done += share - self.first.setdefault(rid, share)
        left += 1.0 - share
      elif r['status'] == 'pending':
        left += 1.0
    return done, left

  def line(self, rows, elapsed):
    return progress_line(rows, *self.done_and_left(rows), elapsed, self.workdir)


def progress_line(rows, runs_done, runs_left, elapsed, workdir=None):
  """'[sweep] done: 3, running: 2, ... | 1.5 runs/h | ~80 min left': the index's summary (its
  running runs told apart where ``workdir`` is given), this driver's rate (``runs_done`` in
  ``elapsed`` seconds) and the time ``runs_left`` take at it."""
  rate = runs_done / elapsed * 3600 if elapsed > 0 else 0.0
  left = f'~{runs_left / rate * 60:.0f} min left' if rate else 'time left unknown yet'
  return f'[sweep] {summary(rows, workdir)} | {rate:.1f} runs/h | {left}'


def _sweep_runs(sweep, max_runs=None):
  """(run id, config id, task, seed, gin files, gin bindings) of the sweep's first ``max_runs``
  runs (all by default), config-major."""
  out = []
  for k, task, seed, files, bindings in sweeps.runs(sweep):
    out.append((run_id(k, task, seed), k, task, seed, files, bindings))
    if max_runs is not None and len(out) >= max_runs:
      break
  return out


def record(sweep, workdir, max_runs=None):
  """Records the sweep's runs in the index of ``workdir``: new ones pending, recorded ones
  checked against their configuration (RuntimeError where the directory holds another sweep),
  and as done the ones whose directory holds their result (copied in, or finished as their
  driver died). Returns the index."""
  index = Index(workdir)
  index.claim(sweep.path)
  for rid, k, task, seed, _, bindings in _sweep_runs(sweep, max_runs):
    index.add(rid, k, task, seed, sweeps.recorded(sweep, k), sweeps.spec(sweep, bindings))
  index.commit()
  rows = index.rows()
  known = {r['run_id'] for r in rows}
  for rid in unrecorded_finished(workdir, rows):
    if rid in known:
      result = os.path.join(workdir, 'runs', rid, 'result.json')
      with open(result) as f:
        index.set(rid, status='done', ended=os.path.getmtime(result), result=f.read())
  return index


def pending_runs(sweep, workdir, rows, max_runs=None):
  """The runs of the sweep that are not done, as (run id, seed, gin files, gin bindings), in the
  order they run: started ones first (they resume from their checkpoints), then every
  configuration's first seed before any configuration's second, so that a sweep stopped early
  covers all its cells."""
  status = {r['run_id']: r['status'] for r in rows}
  finished = lambda rid: os.path.exists(os.path.join(workdir, 'runs', rid, 'result.json'))
  todo = [(rid, seed, files, bindings) for rid, _, _, seed, files, bindings
          in _sweep_runs(sweep, max_runs) if status.get(rid) != 'done' and not finished(rid)]
  started = lambda rid: os.path.exists(os.path.join(workdir, 'runs', rid, runio.CHECKPOINT))
  seed_rank = {seed: i for i, seed in enumerate(sweep.seeds)}
  return sorted(todo, key=lambda t: (not started(t[0]), seed_rank[t[1]]))  # Stable within.


def run_sweep(sweep, workdir, workers=1, max_runs=None, dry_run=False, out=sys.stderr,
              executor=None, progress_every=60.0, cores_per_run=1):
  """Queues every unfinished run of ``sweep`` and runs them with ``executor`` (a function
  index -> executor; default: a LocalExecutor of ``workers``, each run on ``cores_per_run``
  cores of its own); returns the index rows. ``dry_run`` prints their commands instead,
  writing nothing."""
  if dry_run:
    rows = read_index(workdir)
    for rid, seed, files, bindings in pending_runs(sweep, workdir, rows, max_runs):
      print(shlex.join([sys.executable, '-m', 'ailgin.commands.train',
                        *train_args(workdir, rid, seed, files, bindings)]))
    return rows
  index = record(sweep, workdir, max_runs)
  todo = pending_runs(sweep, workdir, index.rows(), max_runs)
  os.makedirs(os.path.join(workdir, 'runs'), exist_ok=True)
  with contextlib.closing(claim_driver(workdir)):  # Released however the driver ends.
    for r in index.rows():  # Left 'running' by a driver that died: queued again below.
      if r['status'] == 'running':
        index.set(r['run_id'], status='pending')
    start, progress = time.time(), DriverProgress(workdir, [t[0] for t in todo])
    runner = executor(index) if executor else LocalExecutor(index, workers, cores_per_run)
    try:
      futures = {}
      submitted = time.time()
      for rid, seed, files, bindings in todo:
        os.makedirs(os.path.join(workdir, 'runs', rid), exist_ok=True)
        log = os.path.join(workdir, 'runs', rid, 'log.txt')
        futures[runner.submit(rid, train_args(workdir, rid, seed, files, bindings), log)] = rid
      pending = set(futures)
      while pending:  # A progress line at each finished run, and every ``progress_every`` s.
        finished, pending = concurrent.futures.wait(
            pending, timeout=progress_every, return_when=concurrent.futures.FIRST_COMPLETED)
        for future in finished:
          rid = futures[future]
          try:
            future.result()
            with open(os.path.join(workdir, 'runs', rid, 'result.json')) as f:
              index.set(rid, status='done', ended=time.time(), result=f.read())
            outcome = 'done'
          except Exception as e:  # A failed run is recorded and does not stop the sweep.
            error = ' '.join(re.sub(r'\x1b\[[0-9;]*m', '', str(e)).split())  # One plain line.
            index.set(rid, status='failed', ended=time.time(), error=error)
            outcome = 'failed'
          index.add_attempts(rid, os.path.join(workdir, 'runs', rid), submitted, outcome)
          progress.finished.append(rid)
        print(progress.line(index.rows(), time.time() - start), file=out, flush=True)
    finally:
      runner.shutdown()
  return index.rows()


def portable_copy(workdir, dst):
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
                      ignore=shutil.ignore_patterns(runio.CHECKPOINT))
      finished += 1
    elif os.path.exists(os.path.join(src, runio.CHECKPOINT)):
      left_out += 1
  os.makedirs(os.path.join(dst, 'runs'), exist_ok=True)
  return finished, left_out


# The export's per-evaluation columns (<name>_<i>) and the result.json lists they come from.
EVAL_COLUMNS = (('eval', 'evals'), ('norm_eval', 'normalized_evals'),
                ('ep_len', 'train_episode_lengths'), ('step', 'eval_steps'))


def export(rows, path):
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
  choice_names.sort(key=order.get)
  records = []
  for r in rows:
    sampled = json.loads(r['config'])
    res = json.loads(r['result']) if r['result'] else {}
    pad = lambda xs: list(xs or []) + [None] * (num_evals - len(xs or []))
    records.append({'run_id': r['run_id'], 'config_id': r['config_id'], 'task': r['task'],
                    'seed': r['seed'],
                    **{n: str(sampled[n]) if n in sampled else '' for n in choice_names},
                    **{f'{column}_{i}': v for column, key in EVAL_COLUMNS
                       for i, v in enumerate(pad(res.get(key)))},
                    'avg': res.get('normalized_avg'), 'final': res.get('normalized_final'),
                    'status': r['status']})
  import pandas as pd  # pylint: disable=import-outside-toplevel
  df = pd.DataFrame.from_records(records, columns=(
      ['run_id', 'config_id', 'task', 'seed'] + choice_names
      + [f'{column}_{i}' for column, _ in EVAL_COLUMNS for i in range(num_evals)]
      + ['avg', 'final', 'status']))
  for c in df.columns[4 + len(choice_names):-1]:
    df[c] = pd.to_numeric(df[c])
  if path.endswith('.csv'):
    data = df.to_csv(index=False)
  else:
    try:
      data = df.to_parquet(None, engine='pyarrow', index=False)
    except ImportError as e:
      raise ValueError('Parquet export needs pyarrow: pip install -e .[parquet]') from e
  runio.atomic_write(path, data)
