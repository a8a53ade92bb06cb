"""What a run logs as it trains: train and eval rows to JSONL, CSV and TensorBoard
(``MetricsWriter``), the progress line and update counts (``Recorder``), and the check that
stops a run at a non-finite loss."""
import csv
import io
import json
import math
import os
from typing import Any, List, Optional, Sequence

import gin
import numpy as np

from ailgin.run import progress, runio


class MetricsWriter:
  """Appends rows to ``<name>.jsonl`` and ``<name>.csv`` and scalars to TensorBoard (and to a
  tracker, W&B's, where the run has one).

  On resume, ``truncate(step)`` drops rows written after the checkpoint's step, so a resumed run
  ends with the same files as an uninterrupted one.
  """

  def __init__(self, workdir: str, names: Sequence[str] = ('train', 'eval'),
               tracker: Optional[Any] = None):
    self.workdir = workdir
    self.names = names
    self.tracker = tracker  # A run.tracking tracker, sent every row too.
    self._tb = None

  def _paths(self, name):
    return (os.path.join(self.workdir, f'{name}.jsonl'), os.path.join(self.workdir, f'{name}.csv'))

  def truncate(self, step: int) -> None:
    for name in self.names:
      jsonl, csv_path = self._paths(name)
      rows = self.read(name)
      kept = [r for r in rows if r['step'] <= step]
      if os.path.exists(jsonl):
        runio.atomic_write(jsonl, ''.join(json.dumps(r) + '\n' for r in kept))
      if os.path.exists(csv_path):
        runio.atomic_write(csv_path, _csv_text(kept))

  def read(self, name: str) -> List[dict]:
    jsonl, _ = self._paths(name)
    if not os.path.exists(jsonl):
      return []
    with open(jsonl) as f:
      lines = f.read().split('\n')
    # Each row is written whole with its newline: a last line without one is being written (read
    # by ailgin-sweep while the run goes on) or was cut off by a kill (dropped on resume).
    return [json.loads(line) for line in lines[:-1] if line.strip()]

  def tensorboard(self, purge_step: Optional[int] = None) -> Any:
    if self._tb is None:
      from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
      self._tb = SummaryWriter(os.path.join(self.workdir, 'tb'), purge_step=purge_step)
    return self._tb

  def write(self, name: str, row: dict) -> None:
    row = runio.jsonable({k: (float(v) if hasattr(v, 'dtype') else v) for k, v in row.items()})
    jsonl, csv_path = self._paths(name)
    with open(jsonl, 'a') as f:
      f.write(json.dumps(row) + '\n')
    rows = self.read(name)
    runio.atomic_write(csv_path, _csv_text(rows))
    tb = self.tensorboard()
    for k, v in row.items():
      if k != 'step' and isinstance(v, (int, float)) and not isinstance(v, bool):
        tb.add_scalar(f'{name}/{k}', v, row['step'])
    tb.flush()
    if self.tracker is not None:
      self.tracker.log(name, row)

  def close(self) -> None:
    if self._tb is not None:
      tb, self._tb = self._tb, None
      tb.close()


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


class Recorder:
  """What a run writes as it trains: train and eval rows (``MetricsWriter``), the progress line,
  the update counts, and the operative gin config once every configurable has been called.

  Args: ``discriminator_ratio`` is C44 (discriminator steps per RL step), 0 without imitation.
  """

  def __init__(self, writer: MetricsWriter, task: str, num_env_steps: int, discriminator_ratio: int,
               display: progress.Progress):
    self.writer, self.task, self.num_env_steps = writer, task, num_env_steps
    self.discriminator_ratio, self.display = discriminator_ratio, display

  def update(self, state: Any, info: dict, rl_updates: int) -> None:
    """Keeps an update's logged values and counts its RL and discriminator gradient steps."""
    first_update = not state.last_info
    state.last_info = info
    state.rl_updates += rl_updates
    state.discriminator_updates += rl_updates * self.discriminator_ratio
    if first_update:  # Every configurable has been called by now (the per-run record).
      runio.atomic_write(os.path.join(self.writer.workdir, 'operative_config.gin'),
                   gin.operative_config_str())

  def env_steps(self, step: int, training: bool) -> None:
    """The run is at env step ``step``: filling the replay (no update yet) or ``training``."""
    self.display.rename('training' if training else 'filling the replay')
    self.display.advance(step)

  def evaluation_starts(self) -> None:
    self.display.rename('evaluation')

  def evaluation(self, result: dict) -> None:
    self.writer.write('eval', result)

  def train_row(self, state: Any, steps_per_sec: float) -> None:
    """Writes a train row (the episodes ended since the last one) and puts its signs beside the
    progress display."""
    ended, state.episodes = state.episodes, []
    row = {'step': state.step, 'episode': state.episode, 'episode_return': state.last_return,
           'mean_episode_return': float(np.mean([r for r, _ in ended])) if ended else None,
           'mean_episode_length': float(np.mean([n for _, n in ended])) if ended else None,
           'steps_per_sec': steps_per_sec, 'rl_updates': state.rl_updates,
           'discriminator_updates': state.discriminator_updates, **state.last_info}
    self.writer.write('train', row)
    self.display.advance(state.step, note(row, state.evals[-1] if state.evals else None))


def note(row: dict, last: Optional[dict]) -> str:
  """What goes beside the progress display: speed, the last evaluation, and the signs of an AIL
  failure (episode length, the absorbing self-loop's reward against the ordinary ones', the
  logits)."""
  parts = [f'{row["steps_per_sec"]:.0f} steps/s']
  if last:
    norm = last['normalized_return']
    parts.append(f'last eval {last["return"]:.1f}'
                 + (f' ({norm:.2f} normalized)' if norm is not None else ''))
  else:
    parts.append('no evaluation yet')
  if row['mean_episode_length'] is not None:
    parts.append(f'episode length {row["mean_episode_length"]:.0f}')
  fmt = {'reward_ordinary': 'reward {:.2f}', 'reward_absorbing': 'absorbing {:.2f}',
         'disc_expert_logit': 'logit expert {:.2f}', 'disc_policy_logit': 'policy {:.2f}'}
  parts += [f.format(row[k]) for k, f in fmt.items() if k in row]
  return ' | '.join(parts)


class NonFiniteLossError(RuntimeError):
  """A loss became NaN or infinite; the last good checkpoint is kept."""


def check_finite(info: dict, step: int, workdir: str) -> None:
  """Raises NonFiniteLossError naming the non-finite logged values of an update."""
  bad = [k for k, v in info.items() if not math.isfinite(v)]
  if bad:
    raise NonFiniteLossError(f'Non-finite {", ".join(bad)} at env step {step}; the last good '
                             f'checkpoint in {workdir} is kept.')
