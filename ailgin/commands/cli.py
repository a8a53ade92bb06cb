"""What the command-line entry points share: flags and --help."""
import os
import sys
from typing import Callable, Optional, Sequence, Tuple

from absl import app
from absl import flags

GIN_FILES = flags.DEFINE_multi_string(
    'gin_files', [], 'Gin files to compose, in order: a path, or one under the shipped gin/ or '
    'launch/, with or without .gin (launch/hopper.gin, hopper).')
WORKDIR = flags.DEFINE_string(
    'workdir', None, 'ailgin-train / ailgin-expert: the run directory (config, metrics, '
    'checkpoints); ailgin-sweep: the sweep directory (index.sqlite, runs/).')
GIN_BINDINGS = flags.DEFINE_multi_string(
    'gin_bindings', [], 'Gin bindings applied after the files, e.g. "regularizer=\'gp\'" or '
    '"SAC.learning_rate=1e-3"; repeatable.')
OUT = flags.DEFINE_string(
    'out', None, 'ailgin-demos: the demonstration file to write; ailgin-analyze: the directory '
    'of the tables, figures and report.')
PORTABLE_COPY = flags.DEFINE_string(
    'portable_copy', None, 'ailgin-train / ailgin-expert / ailgin-sweep: instead of training, copy '
    'the run (sweep) in --workdir to this new directory in a few MB and exit: a run without its '
    'replay (every other file and checkpoint array as they are), a sweep\'s finished runs without '
    'their checkpoints. Resuming from the copy, on any machine, refills the replay first.')
EXPERT = flags.DEFINE_string(
    'expert', None, 'ailgin-demos / ailgin-render: an expert policy, the path of its .npz / .gin '
    'pair without the extension, or a shipped expert\'s name (Hopper-v5: '
    'ailgin/data/experts/Hopper-v5 from any directory).')
TASK = flags.DEFINE_string(
    'task', None, 'ailgin-demos: the task of --dataset or --policy; ailgin-render: the task of '
    '--demonstrations (default: the one an ailgin file records).')
TRUST_EXPERT = flags.DEFINE_boolean(
    'trust_expert', False, 'ailgin-demos / ailgin-render: read the run folder or --expert as code '
    "you trust: the modules its gin file imports (or its task's module:EnvId names; with the "
    "directories the run's imports.json records), gin's dynamic registration, and a checkpoint "
    'no checksum covers whole. Without it, it is read as data: one that would import a module '
    'this command did not is refused.')
VERBOSE = flags.DEFINE_boolean(
    'verbose', False, 'On an error, show its Python traceback instead of one line.')
VERSION = flags.DEFINE_boolean('version', False, "Print ailgin's version and exit.")
GIN_FLAGS = ('gin_files', 'gin_bindings', 'workdir')
HELP_FLAGS = {'--help', '-h', '-?', '--helpshort', '--helpfull'}


def require_workdir() -> str:
  if not WORKDIR.value:
    raise app.UsageError('--workdir is required.')
  return WORKDIR.value


def require_out() -> str:
  if not OUT.value:
    raise app.UsageError('--out is required.')
  return OUT.value


def run(main: Callable, doc: Optional[str], module: str,
        shared: Tuple[str, ...] = GIN_FLAGS) -> None:
  """``app.run(main)`` for a console script: ``--help`` shows ``doc``, the flags defined in
  ``module`` (absl lists only the main module's, which is pip's wrapper here) and the ``shared``
  flags of this module it uses."""
  # A user's modules (their env's, named by a "module:EnvId" task or a gin import) are found in
  # the working directory, as with `python -m`; after the installed packages, never before.
  if os.getcwd() not in sys.path:
    sys.path.append(os.getcwd())
  sys.modules['__main__'].__doc__ = doc
  own = flags.FLAGS.get_flags_for_module(module)
  common = [f for f in flags.FLAGS.get_flags_for_module(__name__)
            if f.name in shared + ('verbose', 'version')]
  for flag in own + common:
    flags.FLAGS.register_key_flag_for_module(sys.argv[0], flag)
  program = program_name(module)
  try:
    app.run(lambda argv: print_version(program) if VERSION.value else
            one_line_errors(main, argv, program))
  except SystemExit as e:  # absl ends --help with exit code 1: asking for help is no error.
    if e.code == 1 and HELP_FLAGS & set(sys.argv[1:]):
      sys.exit(0)
    raise


def print_version(program: str) -> None:
  from ailgin import __version__  # pylint: disable=import-outside-toplevel
  print(f'{program} {__version__}')


def program_name(module: str) -> str:
  """The command's name in its messages: the console script's, or ailgin-<name> for ``python -m
  ailgin.commands.<name>`` (``module``: the command's module)."""
  program = os.path.basename(sys.argv[0])
  if not program.startswith('ailgin-'):
    spec = getattr(sys.modules['__main__'], '__spec__', None)
    program = 'ailgin-' + (spec.name if spec else module).rsplit('.', 1)[-1]
  return program


def one_line_errors(main: Callable, argv: Sequence[str], program: str,
                    verbose: Optional[bool] = None) -> None:
  """Runs ``main(argv)``; an error it did not turn into a message itself ends the command with
  one line naming it and a non-zero exit, its traceback only with --verbose."""
  try:
    return main(argv)
  except (SystemExit, app.UsageError):
    raise
  except KeyboardInterrupt:
    sys.exit(f'{program}: interrupted (a run keeps its last checkpoint and resumes from it).')
  except Exception as e:  # pylint: disable=broad-except
    if VERBOSE.value if verbose is None else verbose:
      raise
    where = f' ({e.filename})' if isinstance(e, OSError) and e.filename else ''
    message = (e.strerror if isinstance(e, OSError) and e.strerror else one_line(e)) or ''
    message = ' '.join(message.split())
    sys.exit(f'{program}: {type(e).__name__}{where}: {message} (--verbose shows the traceback)')


def one_line(error: BaseException) -> str:
  """An error's message without the context lines gin appends ("In call to configurable ...")."""
  lines = str(error).splitlines()
  return '\n'.join(line for line in lines if not line.strip().startswith('In call to configurable'))
