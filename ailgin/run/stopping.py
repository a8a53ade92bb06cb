"""A clean stop on SIGINT (Ctrl-C) or SIGTERM (Slurm, Kubernetes, ``timeout``).

``install()`` (the commands call it; a library user's process keeps its own handlers) makes the
first signal a request: the training loop stops at its next point of rest (off-policy: the end
of the episode in flight; PPO: the end of the iteration), writes its checkpoint there and
raises ``Stopped``, so a resume goes on exactly as the uninterrupted run would have. Before the
loop starts (demonstrations, BC pretraining) there is nothing to save: the process exits at
once, as it does on a second signal, keeping the checkpoint it last wrote. A sweep driver
installs it with its own message and acts on ``requested()`` itself.
"""
import os
import signal
import sys
from typing import Any, Callable, Optional

EXIT_CODES = {int(signal.SIGINT): 130, int(signal.SIGTERM): 143}  # 128 + the signal's number.


class Stopped(Exception):
  """The run stopped on signal ``signum`` after checkpointing at env step ``step``."""

  def __init__(self, signum: int, step: int):
    super().__init__(f'stopped by {signal.Signals(signum).name} at env step {step}')
    self.signum, self.step = signum, step


_requested: Optional[int] = None  # The signal received, once one was.
_waiting = False  # A loop is running that stops at its next point of rest.


LOOP_STOP = ('stopping at the next point of rest with a checkpoint (the end of the episode or '
             'iteration in flight)')


def install(program: str, first: str = LOOP_STOP) -> None:
  """Handles SIGINT and SIGTERM as described above; messages start with ``program``, and the
  first signal's says ``first`` (what the process does now)."""

  def handle(signum, _frame):
    global _requested
    name = signal.Signals(signum).name
    if _requested is not None or not _waiting:
      print(f'{program}: {name}: stopping now (a run resumes from its last checkpoint).',
            file=sys.stderr, flush=True)
      os._exit(EXIT_CODES.get(signum, 1))  # pylint: disable=protected-access
    _requested = signum
    print(f'{program}: {name}: {first}; send it again to stop at once.', file=sys.stderr,
          flush=True)

  for signum in EXIT_CODES:
    signal.signal(signum, handle)
  # A process inherits its parent's blocked signals: a Ray worker blocks SIGINT, so a run it
  # started would never see the SIGINT its cancelled task forwards.
  signal.pthread_sigmask(signal.SIG_UNBLOCK, list(EXIT_CODES))


def requested() -> Optional[int]:
  """The signal that asked for a stop, None while none did."""
  return _requested


def waiting(value: bool) -> None:
  """Marks whether a training loop is running (one that calls ``check``)."""
  global _waiting
  _waiting = value


def check(state: Any, save: Callable[[Any], None]) -> None:
  """At a loop's point of rest: where a stop was requested, ``save(state)`` and raise Stopped."""
  if _requested is not None:
    save(state)
    raise Stopped(_requested, state.step)
