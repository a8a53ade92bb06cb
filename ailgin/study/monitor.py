"""What a sweep's driver and --status say about it: the index's summary, what each running run is
doing (queued, waiting for a core, running; env steps, last evaluation), lost attempts, and the
driver's progress line with its rate and time left."""
import os
import re
import sqlite3
import time
from typing import Dict, List, Optional, Sequence, Tuple

from ailgin.run import metrics
from ailgin.study import processes, store


def unrecorded_finished(workdir: str, rows: List[dict]) -> List[str]:
  """The runs whose directory holds a result.json that ``rows`` (the index) does not record as
  done: copied in (a portable copy has no index) or finished as their driver died. The sweep's
  command records them (``run_sweep``)."""
  runs = os.path.join(workdir, 'runs')
  done = {r['run_id'] for r in rows if r['status'] == 'done'}
  return sorted(rid for rid in (os.listdir(runs) if os.path.isdir(runs) else ())
                if rid not in done and os.path.exists(os.path.join(runs, rid, 'result.json')))


def summary(rows: List[dict], workdir: Optional[str] = None) -> str:
  """'done: 3, pending: 12, running: 2': the runs per status in the index; with ``workdir``,
  the running ones split by what their logs say (``run_state``): queued, waiting for a core,
  running."""
  counts: Dict[str, int] = {}
  for r in rows:
    status = r['status']
    if status == 'running' and workdir is not None:
      status = run_state(os.path.join(workdir, 'runs', r['run_id']))
    counts[status] = counts.get(status, 0) + 1
  return ', '.join(f'{k}: {v}' for k, v in sorted(counts.items())) or 'no runs'


def run_state(rundir: str, marks: Optional[List[str]] = None) -> str:
  """What a run the index marks running is doing, from its log.txt's ``marks`` (``_log_marks``)
  and metrics: 'queued' (no attempt yet: Ray has not given it a worker), 'waiting for a core'
  or 'running'."""
  marks = _log_marks(rundir) if marks is None else marks
  if not marks and not run_steps(rundir)[0]:
    return 'queued'
  return 'waiting for a core' if marks and marks[-1].startswith(processes.WAITING) else 'running'


def run_steps(rundir: str) -> Tuple[int, Optional[int]]:
  """(env steps a run has logged, env steps it runs in all or None before it starts), from its
  own files (the total from the config.gin it writes at its start, which binds every macro)."""
  try:
    with open(os.path.join(rundir, 'config.gin')) as f:
      total = re.search(r'^num_env_steps = (\d+)$', f.read(), re.M)
  except FileNotFoundError:
    total = None
  train = metrics.MetricsWriter(rundir).read('train')
  return (train[-1]['step'] if train else 0), (int(total.group(1)) if total else None)


def _log_marks(rundir):
  """The driver's lines in a run's log.txt (ATTEMPT, WAITING, pinned) since its last attempt."""
  try:
    with open(os.path.join(rundir, 'log.txt'), errors='replace') as f:
      marks = [line.strip() for line in f if line.startswith('[ailgin-sweep] ')]
  except OSError:
    return []
  starts = [i for i, line in enumerate(marks) if line.startswith(processes.ATTEMPT)]
  return marks[starts[-1]:] if starts else []


def attempt_lines(workdir: str) -> List[str]:
  """A line per lost attempt the index records (a run retried after its worker or node died)."""
  path = os.path.join(workdir, store.INDEX)
  if not os.path.exists(path):
    return []
  try:
    rows = store.Index(workdir, read_only=True).attempt_rows()
  except sqlite3.Error:  # An index of an earlier version: no attempts table.
    return []
  return [f"{a['run_id']}: attempt on host {a['host']} (pid {a['pid']}) at "
          f"{time.strftime(processes.TIME_FORMAT, time.localtime(a['started']))} lost (its worker "
          'or node died), retried' for a in rows if a['outcome'] == 'lost']


def run_lines(workdir: str, rows: List[dict]) -> List[str]:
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
        lines.append(f"waiting {r['run_id']}: {marks[-2][len(processes.ATTEMPT):].strip()}; "
                     f"{marks[-1][len('[ailgin-sweep] '):]}")
        continue
      step, total = run_steps(rundir)
      line = f"running {r['run_id']}: {step:,}{f' of {total:,}' if total else ''} env steps"
      evals = metrics.MetricsWriter(rundir).read('eval')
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

  def __init__(self, workdir: str, run_ids: Sequence[str]):
    self.workdir, self.run_ids = workdir, set(run_ids)
    self.first: Dict[str, float] = {}  # Run id -> share done when this driver first saw it running.
    self.finished: List[str] = []

  def share(self, rid: str) -> float:
    step, total = run_steps(os.path.join(self.workdir, 'runs', rid))
    return min(step / total, 1.0) if total else 0.0

  def done_and_left(self, rows: List[dict]) -> Tuple[float, float]:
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

  def line(self, rows: List[dict], elapsed: float) -> str:
    return progress_line(rows, *self.done_and_left(rows), elapsed, self.workdir)


def progress_line(rows: List[dict], runs_done: float, runs_left: float, elapsed: float,
                  workdir: Optional[str] = None) -> str:
  """'[sweep] done: 3, running: 2, ... | 1.5 runs/h | ~80 min left': the index's summary (its
  running runs told apart where ``workdir`` is given), this driver's rate (``runs_done`` in
  ``elapsed`` seconds) and the time ``runs_left`` take at it."""
  rate = runs_done / elapsed * 3600 if elapsed > 0 else 0.0
  left = f'~{runs_left / rate * 60:.0f} min left' if rate else 'time left unknown yet'
  return f'[sweep] {summary(rows, workdir)} | {rate:.1f} runs/h | {left}'
