"""A sweep run as a process: started with the driver's Python and environment, pinned to cores of
its own (claimed through lock files shared by every sweep on the machine), dying with the process
that started it, and its attempts written to its log.txt (host, process, times, the wait for a
core), where --status and the index read them."""
import contextlib
import ctypes
import fcntl
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ailgin import config


PARENT_PID_ENV = 'AILGIN_PARENT_PID'
STOPPED_CODES = (130, 143)  # ailgin-train's exits on SIGINT and SIGTERM (ailgin.run.stopping).


def die_with_parent() -> None:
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


def claim_cores(count: int, poll_seconds: float = 1.0, lock_dir: Optional[str] = None,
                log: Any = sys.stderr) -> Tuple[List[int], List[Any]]:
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


def pinned(cores: Sequence[int]) -> Tuple[Dict[str, str], List[str]]:
  """(environment, Python command) that run ``python ARGS`` on ``cores`` only: the command sets
  its own affinity, then execs the real one, so the affinity holds from the start and sizes
  XLA's CPU thread pools; the BLAS / OpenMP pools are sized to match. (Setting it between fork
  and exec instead would run Python code in the child of a multithreaded parent.)"""
  n = str(len(cores))
  env = {'OMP_NUM_THREADS': n, 'OPENBLAS_NUM_THREADS': n, 'MKL_NUM_THREADS': n}
  code = (f'import os, sys; os.sched_setaffinity(0, {sorted(cores)}); '
          'os.execv(sys.executable, [sys.executable] + sys.argv[1:])')
  return env, [sys.executable, '-c', code]


def forward_import_paths(sweep_path: str) -> None:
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


def attempts(rundir: str, since: float = 0.0) -> List[tuple]:
  """The attempts a run's log.txt records from time ``since`` on: (host, pid, started, ended,
  exit code) each, ended and exit code None for one whose worker or node died before it ended."""
  out: list = []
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


def run_environment(gpus_per_run: float = 0) -> Dict[str, str]:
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


class RunStopped(RuntimeError):
  """A run that stopped on a signal forwarded to it (exit 130 or 143), its checkpoint written:
  it is pending again, not failed."""


_LIVE: set = set()  # The run processes this process started that are running.
_LIVE_LOCK = threading.Lock()


def forward(signum: int) -> None:
  """Sends ``signum`` to every run process this process started that is running (each stops at
  its next point of rest with a checkpoint, ailgin.run.stopping)."""
  with _LIVE_LOCK:
    for proc in _LIVE:
      with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signum)


def _wait(proc: subprocess.Popen) -> int:
  """``proc``'s exit code; a KeyboardInterrupt while waiting (a cancelled Ray task) is passed on
  to it as SIGINT, and the wait goes on until it has checkpointed and exited. The wait polls:
  Ray raises its interrupt between two bytecodes, which a blocking wait would never reach."""
  with _LIVE_LOCK:
    _LIVE.add(proc)
  try:
    while True:
      try:
        return proc.wait(timeout=0.2)
      except subprocess.TimeoutExpired:
        continue
      except KeyboardInterrupt:
        with contextlib.suppress(ProcessLookupError):
          proc.send_signal(signal.SIGINT)
  finally:
    with _LIVE_LOCK:
      _LIVE.discard(proc)


def execute_run(args: List[str], log_path: str, cores_per_run: int = 0, cwd: Optional[str] = None,
                env: Optional[Dict[str, str]] = None, where: Optional[str] = None) -> None:
  """Runs ``python -m ailgin.commands.train args`` with this process's Python, appending its
  output to ``log_path``, on ``cores_per_run`` claimed cores (0: unpinned); raises RuntimeError
  with the run's own error line when it fails. Every executor calls this (the Ray one on a
  cluster node, with that node's Python and checkout). The run starts in ``cwd`` (the driver's
  working directory, so that relative paths in its gin files mean what they mean there) where
  this machine has it, else in the repository, with ``env`` (``run_environment``) over this
  process's environment. Each attempt is a line of the run's log: ``where`` (default: the
  host), process, time; a wait for free cores is another. The run has a session of its own, so
  that a terminal's Ctrl-C reaches the driver alone, which forwards it (``forward``)."""
  python = [sys.executable]
  env = {**os.environ, **(env or {}), PARENT_PID_ENV: str(os.getpid())}  # Dies with this process.
  cores: Optional[List[int]] = None
  locks: list = []
  with open(log_path, 'a') as log:
    log.write(f'{ATTEMPT} host {where or socket.gethostname()} (pid {os.getpid()}) at '
              f'{time.strftime(TIME_FORMAT)}\n')
    log.flush()
    try:
      if cores_per_run:
        try:
          cores, locks = claim_cores(cores_per_run, lock_dir=env.get('AILGIN_CORE_LOCK_DIR'),
                                     log=log)
        except KeyboardInterrupt:  # A Ray task cancelled while it waits: the run never began.
          log.write(f'{ENDED} at {time.strftime(TIME_FORMAT)}: exit code {STOPPED_CODES[0]}\n')
          raise RunStopped('stopped while waiting for a core; it has not started') from None
        thread_env, python = pinned(cores)
        env.update(thread_env)
        log.write(f'[ailgin-sweep] pinned to cores {cores}\n')
        log.flush()
      cmd = python + ['-m', 'ailgin.commands.train', *args]
      proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                              cwd=cwd if cwd and os.path.isdir(cwd) else config.REPO_ROOT,
                              start_new_session=True)
      code = _wait(proc)
    finally:
      for f in locks:
        f.close()
    log.write(f'{ENDED} at {time.strftime(TIME_FORMAT)}: exit code {code}\n')
  if code in STOPPED_CODES:
    raise RunStopped(f'stopped by a signal (exit code {code}); it resumes from its checkpoint')
  if code != 0:
    with open(log_path) as f:
      tail = f.read()[-2000:]
    lines = [line for line in tail.strip().splitlines() if not line.startswith(ENDED)] or ['']
    # The entry point's own one-line error if it printed one, else the last line.
    message = next((line for line in reversed(lines) if line.startswith('ailgin-train:')),
                   lines[-1])
    raise RuntimeError(f'exit code {code}: {message}')
