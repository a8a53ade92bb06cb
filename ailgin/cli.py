"""The gin flags shared by the command-line entry points."""
import ctypes
import os
import signal
import sys

from absl import app
from absl import flags

GIN_FILES = flags.DEFINE_multi_string(
    'gin_files', [], 'Gin files to compose, in order (a path, or relative to gin/ or launch/).')
WORKDIR = flags.DEFINE_string(
    'workdir', None, 'ailgin-train / ailgin-expert: the run directory (config, metrics, '
    'checkpoints); ailgin-sweep: the sweep directory (index.sqlite, runs/).')
GIN_BINDINGS = flags.DEFINE_multi_string(
    'gin_bindings', [], 'Gin bindings applied after the files, e.g. "regularizer=\'gp\'" or '
    '"SAC.learning_rate=1e-3"; repeatable.')


PARENT_PID_ENV = 'AILGIN_PARENT_PID'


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


def require_workdir():
  if not WORKDIR.value:
    raise app.UsageError('--workdir is required.')
  return WORKDIR.value


def run(main, doc, *flag_modules, gin_flags=True):
  """``app.run(main)`` for a console script: ``--help`` shows ``doc`` and the flags defined in
  ``flag_modules`` (absl lists only the main module's, which is pip's wrapper here), and the
  shared gin/workdir flags with ``gin_flags``."""
  sys.modules['__main__'].__doc__ = doc
  for module in ((__name__,) if gin_flags else ()) + flag_modules:
    for flag in flags.FLAGS.get_flags_for_module(module):
      flags.FLAGS.register_key_flag_for_module(sys.argv[0], flag)
  app.run(main)
