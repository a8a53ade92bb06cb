"""The sweep runner behind ailgin-sweep (ailgin.commands.sweep, whose help shows its use).

Each (configuration, task, seed) run is its own process (gin state is global, see
ailgin.study.processes), launched by an executor (ailgin.study.executors). The driver alone
writes the index (ailgin.study.store); ``run_sweep`` skips finished runs (those whose directory
holds the run's result.json, so finished runs copied into a new sweep directory count) and
re-queues the others, which resume from their checkpoints; ailgin.study.monitor says how far
they are, ailgin.study.exports carries the results out.
"""
import concurrent.futures
import contextlib
import os
import re
import shlex
import sys
import time
from typing import Any, List, NamedTuple, Optional, Sequence, Tuple

from ailgin.run import checkpoints, stopping
from ailgin.study import executors, monitor, processes, store, sweeps


def run_id(config_id: int, task: str, seed: int) -> str:
  return f'c{config_id:06d}-{task}-s{seed}'


def train_args(workdir: str, rid: str, seed: int, files: Sequence[str],
               bindings: Sequence[str]) -> List[str]:
  """The ailgin.commands.train arguments of one run (its directory is DIR/runs/<run id>)."""
  return ([f'--workdir={os.path.join(workdir, "runs", rid)}', f'--seed={seed}', '--noprogress']
          + [f'--gin_files={f}' for f in files] + [f'--gin_bindings={b}' for b in bindings])


class RunSpec(NamedTuple):
  """One run of a sweep: where it goes and what it trains."""
  run_id: str  # Its directory under DIR/runs (run_id).
  config_id: int
  task: str
  seed: int
  files: Tuple[str, ...]  # Its gin files, in order.
  bindings: Tuple[str, ...]  # Its gin bindings, after the files.

  def train_args(self, workdir: str) -> List[str]:
    return train_args(workdir, self.run_id, self.seed, self.files, self.bindings)


def sweep_runs(sweep: sweeps.Sweep, max_runs: Optional[int] = None) -> List[RunSpec]:
  """The sweep's first ``max_runs`` runs (all by default), config-major."""
  out = []
  for k, task, seed, files, bindings in sweeps.runs(sweep):
    out.append(RunSpec(run_id(k, task, seed), k, task, seed, tuple(files), tuple(bindings)))
    if max_runs is not None and len(out) >= max_runs:
      break
  return out


def record(sweep: sweeps.Sweep, workdir: str, max_runs: Optional[int] = None) -> store.Index:
  """Records the sweep's runs in the index of ``workdir``: new ones pending, recorded ones
  checked against their configuration (RuntimeError where the directory holds another sweep),
  and as done the ones whose directory holds their result (copied in, or finished as their
  driver died). Returns the index."""
  index = store.Index(workdir)
  index.claim(sweep.path)
  for run in sweep_runs(sweep, max_runs):
    index.add(run.run_id, run.config_id, run.task, run.seed, sweeps.recorded(sweep, run.config_id),
              sweeps.spec(sweep, list(run.bindings)))
  index.commit()
  rows = index.rows()
  known = {r['run_id'] for r in rows}
  for rid in monitor.unrecorded_finished(workdir, rows):
    if rid in known:
      result = os.path.join(workdir, 'runs', rid, 'result.json')
      with open(result) as f:
        index.set(rid, status='done', ended=os.path.getmtime(result), result=f.read())
  return index


def pending_runs(sweep: sweeps.Sweep, workdir: str, rows: List[dict],
                 max_runs: Optional[int] = None) -> List[RunSpec]:
  """The runs of the sweep that are not done, in the order they run: started ones first (they
  resume from their checkpoints), then every configuration's first seed before any
  configuration's second, so that a sweep stopped early covers all its cells."""
  status = {r['run_id']: r['status'] for r in rows}
  finished = lambda rid: os.path.exists(os.path.join(workdir, 'runs', rid, 'result.json'))
  todo = [run for run in sweep_runs(sweep, max_runs)
          if status.get(run.run_id) != 'done' and not finished(run.run_id)]
  started = lambda rid: os.path.exists(os.path.join(workdir, 'runs', rid, checkpoints.CHECKPOINT))
  seed_rank = {seed: i for i, seed in enumerate(sweep.seeds)}
  return sorted(todo, key=lambda r: (not started(r.run_id), seed_rank[r.seed]))  # Stable within.


def print_commands(sweep: sweeps.Sweep, workdir: str, max_runs: Optional[int] = None,
                   out: Any = None) -> List[dict]:
  """Prints the command of every unfinished run of ``sweep``, in the order ``run_sweep`` would
  run them, writing nothing; returns the index rows (none for a new sweep directory)."""
  rows = store.read_index(workdir)
  for run in pending_runs(sweep, workdir, rows, max_runs):
    print(shlex.join([sys.executable, '-m', 'ailgin.commands.train', *run.train_args(workdir)]),
          file=out or sys.stdout)
  return rows


def run_sweep(sweep: sweeps.Sweep, workdir: str, workers: int = 1, max_runs: Optional[int] = None,
              out: Any = sys.stderr, executor: Any = None, progress_every: float = 60.0,
              cores_per_run: int = 1) -> List[dict]:
  """Queues every unfinished run of ``sweep`` and runs them with ``executor`` (a function
  index -> executor; default: a LocalExecutor of ``workers``, each run on ``cores_per_run``
  cores of its own); returns the index rows. Once a stop is requested (ailgin.run.stopping: the
  command's first SIGINT or SIGTERM) no run starts, the running ones are passed the signal and
  checkpoint, every run not done is pending again, and Stopped is raised when they have
  ended."""
  index = record(sweep, workdir, max_runs)
  todo = pending_runs(sweep, workdir, index.rows(), max_runs)
  os.makedirs(os.path.join(workdir, 'runs'), exist_ok=True)
  with contextlib.closing(store.claim_driver(workdir)):  # Released however the driver ends.
    for r in index.rows():  # Left 'running' by a driver that died: queued again below.
      if r['status'] == 'running':
        index.set(r['run_id'], status='pending')
    start, progress = time.time(), monitor.DriverProgress(workdir, [r.run_id for r in todo])
    runner = executor(index) if executor else executors.LocalExecutor(index, workers, cores_per_run)
    try:
      futures = {}
      submitted = time.time()
      for run in todo:
        os.makedirs(os.path.join(workdir, 'runs', run.run_id), exist_ok=True)
        log = os.path.join(workdir, 'runs', run.run_id, 'log.txt')
        futures[runner.submit(run.run_id, run.train_args(workdir), log)] = run.run_id
      pending, stop, printed = set(futures), None, time.time()
      while pending:  # A progress line at each finished run, and every ``progress_every`` s.
        finished, pending = concurrent.futures.wait(
            pending, timeout=1.0, return_when=concurrent.futures.FIRST_COMPLETED)
        requested = stopping.requested()
        if stop is None and requested is not None:
          stop = requested
          for future in pending:
            future.cancel()  # Not started yet: it never will.
          runner.stop(stop)
        for future in finished:
          _settle(index, workdir, futures[future], future, submitted, stop is not None)
          if stop is None:  # A run stopped by the signal is no measure of the pace.
            progress.finished.append(futures[future])
        if finished or time.time() - printed >= progress_every:
          print(progress.line(index.rows(), time.time() - start), file=out, flush=True)
          printed = time.time()
    finally:
      runner.shutdown()
  if stop is not None:
    raise stopping.Stopped(stop, 0)
  return index.rows()


def _settle(index, workdir, rid, future, submitted, stopped):
  """Records how run ``rid``'s future ended: done, failed, or (cancelled, stopped by a signal,
  or ended otherwise after a stop was asked for) pending again, to resume."""
  try:
    if future.cancelled():
      raise processes.RunStopped('not started')
    future.result()
    with open(os.path.join(workdir, 'runs', rid, 'result.json')) as f:
      index.set(rid, status='done', ended=time.time(), result=f.read())
    outcome = 'done'
  except Exception as e:  # A failed run is recorded and does not stop the sweep.
    if stopped or isinstance(e, processes.RunStopped):
      index.set(rid, status='pending', error=None)
      outcome = 'stopped'
    else:
      error = ' '.join(re.sub(r'\x1b\[[0-9;]*m', '', str(e)).split())  # One plain line.
      index.set(rid, status='failed', ended=time.time(), error=error)
      outcome = 'failed'
  if not future.cancelled():
    index.add_attempts(rid, os.path.join(workdir, 'runs', rid), submitted, outcome)
