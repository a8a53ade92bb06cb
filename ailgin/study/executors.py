"""The executors that launch a sweep's runs: ``LocalExecutor`` (a pool of concurrent subprocesses)
and ``RayExecutor`` (a Ray task per run, on this machine or a cluster, a node that cannot see the
sweep directory given no runs). ``submit(run id, arguments, log path)`` returns a future;
``stop(signum)`` passes a stop signal on to the running runs, which checkpoint and end."""
import concurrent.futures
import os
import socket
import sys
import threading
import time
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple

from ailgin.run import runio
from ailgin.study import processes

if TYPE_CHECKING:
  from ailgin.study import store


class LocalExecutor:
  """Up to ``workers`` runs at once, each a subprocess of this machine."""

  def __init__(self, index: 'store.Index', workers: int, cores_per_run: int = 1):
    self.index, self.cores_per_run, self.cwd = index, cores_per_run, os.getcwd()
    self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)

  def submit(self, rid: str, args: List[str], log_path: str) -> concurrent.futures.Future:
    def job():
      self.index.set(rid, status='running', started=time.time(), error=None)
      processes.execute_run(args, log_path, self.cores_per_run, self.cwd)
    return self.pool.submit(job)

  def stop(self, signum: int) -> None:
    processes.forward(signum)

  def shutdown(self) -> None:
    self.pool.shutdown()


# In the sweep directory: a token the Ray driver writes, which a node must read there, at the
# same path, before it takes a run (``ray_run``).
NODE_CHECK = 'ray-node-check'


NODE_ID_LABEL = 'ray.io/node-id'  # Ray's label of every node: its node id.


class SweepNotSeen(RuntimeError):
  """A Ray node that does not see what a run needs at the driver's paths: the sweep directory
  (its token) or a gin file."""

  def __init__(self, node: str, host: str, path: str):
    super().__init__(node, host, path)
    self.node, self.host, self.path = node, host, path

  def __str__(self):
    return f'node {self.node[:8]} on host {self.host} does not see {self.path}'


def ray_run(check: Tuple[str, str], needed: Sequence[str], args: List[str], log_path: str,
            cores_per_run: int, cwd: str, env: Dict[str, str]) -> None:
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
  processes.execute_run(args, log_path, cores_per_run, cwd, env, where=f'{host}/{node[:8]}')


class RayExecutor:
  """Each run a Ray task (``ray_run``) with its own CPU/GPU request, retried up to
  ``max_retries`` times when its worker or node dies (a run that fails is not retried: it
  is recorded as failed). The sweep directory must be on storage every node sees, at the same
  path, and ailgin installed on every node: a node that does not see the directory or a run's
  gin files is reported once (a line to ``out``) and given no more runs; its run goes to
  another."""

  def __init__(self, index: 'store.Index', address: Optional[str] = None, cpus_per_run: float = 1,
               gpus_per_run: float = 0, max_retries: int = 3, num_cpus: Optional[int] = None,
               cores_per_run: int = 0, out: Any = None):
    try:
      import ray  # pylint: disable=import-outside-toplevel
    except ImportError as e:
      raise RuntimeError('--backend=ray needs Ray: pip install -e .[ray]') from e
    self.ray, self.index, self.cores_per_run, self.cwd = ray, index, cores_per_run, os.getcwd()
    self.env, self.out = processes.run_environment(gpus_per_run), out or sys.stderr
    self.needs = {'CPU': cpus_per_run, 'GPU': gpus_per_run}
    self.check = (os.path.join(os.path.dirname(index.path), NODE_CHECK), os.urandom(16).hex())
    runio.atomic_write(*self.check)
    self.unseen: set = set()
    self.lock = threading.Lock()  # Nodes given no more runs.
    self.refs: set = set()  # The tasks in flight.
    self.stopping = False
    if not ray.is_initialized():  # No address: a Ray of this process, not a cluster found.
      ray.init(address=address or 'local', num_cpus=num_cpus, include_dashboard=False,
               log_to_driver=False)
    self.task, self.options = ray.remote(ray_run), dict(
        num_cpus=cpus_per_run, num_gpus=gpus_per_run, max_retries=max_retries,
        retry_exceptions=False)

  def submit(self, rid: str, args: List[str], log_path: str) -> concurrent.futures.Future:
    self.index.set(rid, status='running', started=time.time(), error=None)  # Queued or running.
    outer: concurrent.futures.Future = concurrent.futures.Future()
    outer.set_running_or_notify_cancel()  # Queued in Ray: only ``stop`` can cancel it now.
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
    with self.lock:
      self.refs.add(ref)
    ref.future().add_done_callback(lambda f: self._ended(f, outer, args, log_path, ref))

  def stop(self, signum: int) -> None:
    """Cancels every task in flight: a running one gets a KeyboardInterrupt, which
    ``processes.execute_run`` passes on to its run as SIGINT and waits for its checkpoint; a
    queued one never starts. (Ray delivers one kind of interrupt, whatever ``signum``.)"""
    del signum
    with self.lock:
      self.stopping = True
      refs = list(self.refs)
    for ref in refs:
      self.ray.cancel(ref, force=False)

  def _ended(self, future, outer, args, log_path, ref):
    with self.lock:
      self.refs.discard(ref)
    try:
      self._settle(future, outer, args, log_path)
    except Exception as e:  # pylint: disable=broad-except  # Never a future left unsettled.
      outer.set_exception(e)

  def _settle(self, future, outer, args, log_path):
    error = future.exception()
    error = getattr(error, 'cause', None) or error  # A task's own exception, not Ray's wrapper.
    if not isinstance(error, SweepNotSeen) or self.stopping:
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

  def shutdown(self) -> None:
    self.ray.shutdown()
