"""A run's progress display on stderr, phase by phase (BC pretraining, filling the replay,
training, evaluation): a tqdm bar with its rate and ETA where stderr is a terminal, else a plain
line every PLAIN_EVERY seconds and at each phase's start, so that a log file stays readable."""
import sys
import time
from typing import Any, Optional

PLAIN_EVERY = 30.0  # Seconds between plain lines.


class Progress:
  """Shows how far a run's phases have come; ``enabled`` False shows nothing."""

  def __init__(self, enabled: bool, task: str, stream: Any = None):
    self.enabled, self.task = enabled, task
    self.stream = stream if stream is not None else sys.stderr
    self.terminal = bool(getattr(self.stream, 'isatty', lambda: False)())
    self.phase: Optional[str] = None
    self.total, self.done, self._bar, self._printed = 0, 0, None, 0.0
    self._unit, self._note = 'steps', ''

  def start(self, phase: str, total: int, done: int = 0, unit: str = 'env steps') -> None:
    """A new phase of ``total`` ``unit``, ``done`` of them done already (a resumed run)."""
    if not self.enabled:
      return
    self.close()
    self.phase, self.total, self.done, self._unit = phase, total, done, unit
    if self.terminal:
      from tqdm import tqdm  # pylint: disable=import-outside-toplevel
      self._bar = tqdm(total=total, initial=done, desc=f'[{self.task}] {phase}', unit=unit,
                       file=self.stream, dynamic_ncols=True, leave=False)
    else:
      self._line()

  def advance(self, done: int, note: str = '') -> None:
    """The phase is at ``done`` of its total; ``note`` (the last evaluation, the signs of an AIL
    failure) goes beside it."""
    if not self.enabled or self.phase is None:
      return
    step, self.done = done - self.done, done
    if note:
      self._note = note
    if self._bar is not None:
      if note:
        self._bar.set_postfix_str(note, refresh=False)
      self._bar.update(step)
    elif time.time() - self._printed >= PLAIN_EVERY:
      self._line()

  def rename(self, phase: str) -> None:
    """The same count under another phase's name (filling the replay -> training)."""
    if not self.enabled or self.phase == phase:
      return
    self.phase = phase
    if self._bar is not None:
      self._bar.set_description_str(f'[{self.task}] {phase}')
    else:
      self._line()

  def _line(self) -> None:
    share = f' ({100 * self.done / self.total:.0f}%)' if self.total else ''
    note = f' | {self._note}' if self._note else ''
    print(f'[{self.task}] {self.phase}: {self.done}/{self.total} {self._unit}{share}{note}',
          file=self.stream, flush=True)
    self._printed = time.time()

  def close(self) -> None:
    if self._bar is not None:
      self._bar.close()
      self._bar = None
    self.phase = None
