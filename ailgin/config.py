"""Gin composition for ailgin: choice macros, wiring, validation and resolution.

Every choice of the registry is a gin macro named after it (``regularizer``, ``gp_coef``...),
bound to its default first; the wiring then points each consuming parameter at its macro
(``Discriminator.gp_coef = %gp_coef``). A run parses, in order: defaults, wiring, the user's gin
files, then ``--gin_bindings``. So ``gp_coef = 10.0`` and ``Discriminator.gp_coef = 10.0`` both
work, and a later binding wins.
"""
import difflib
import importlib.resources
import logging
import os
import sys
from typing import Any, List, Optional, Sequence


import gin
from gin import config as gin_config
from gin import config_parser

from ailgin import registry, rl

# The checkout (or, installed, the site-packages directory) that holds the package.
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Where gin/ and launch/ are: the checkout's, or in an installed wheel the copies its build puts
# in the package (setup.py), found through importlib.resources.
CONFIG_ROOT = (REPO_ROOT if os.path.isdir(os.path.join(REPO_ROOT, 'launch')) else
               str(importlib.resources.files('ailgin').joinpath('configs')))
SEARCH_PATHS = (os.path.join(CONFIG_ROOT, 'gin'), os.path.join(CONFIG_ROOT, 'launch'),
                CONFIG_ROOT)

# Run settings that are not paper choices: plain gin macros -> (consumer, default, meaning).
RUN_SETTINGS = {
    'task': ('RunConfig.task', None, 'Gymnasium id of the task, or "module:EnvId" (see '
             'ailgin.tasks.envs); set by gin/env/*.gin or a launch file.'),
    'demonstrations': ('ImitationConfig.demonstrations', None, 'Demonstrations: an ailgin or '
                       'D4RL HDF5 file, or a Minari dataset id or directory.'),
    'score_key': ('RunConfig.score_key', None, 'Row of the score tables (the shipped '
                  'ailgin/data/scores.json and the user\'s, $AILGIN_SCORES) that normalizes '
                  'returns: the task\'s gymnasium id by default; "<task>/<dataset>" where '
                  'datasets of one task have different experts (Adroit).'),
    'imitation': ('ImitationConfig.imitation', True,
                  'False trains on the environment reward (experts).'),
    'num_env_steps': ('RunConfig.num_env_steps', 1000000, 'Environment steps of the run.'),
    'num_evaluations': ('RunConfig.num_evaluations', 10, 'Evaluations spread over training.'),
    'eval_episodes': ('RunConfig.eval_episodes', 50, 'Episodes per evaluation.'),
    'min_replay_size': ('ReplayConfig.min_replay_size', 10000,
                        'Transitions before training starts.'),
    'bc_steps': ('ImitationConfig.bc_steps', 100000,
                 'Behavior-cloning pretraining steps (C34).'),
    'num_demonstrations': ('select.num_demonstrations', 11, 'Demonstration trajectories used.'),
    'subsampling': ('select.subsampling', 20, 'Keep every n-th demonstration transition.'),
}

# The smallest value of each integer run setting (a macro bound directly, e.g. num_env_steps).
RUN_SETTING_MINIMUM = {'num_env_steps': 1, 'num_evaluations': 1, 'eval_episodes': 1,
                       'min_replay_size': 0, 'bc_steps': 0, 'num_demonstrations': 1,
                       'subsampling': 1}


def check_run_settings() -> None:
  """Each integer run setting an integer at or above its minimum, and no more evaluations than
  env steps; a ConfigError naming the setting otherwise."""
  values = {}
  for name, minimum in RUN_SETTING_MINIMUM.items():
    value = values[name] = query(RUN_SETTINGS[name][0])
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
      raise ConfigError(f'{name} must be an integer >= {minimum}, got {value!r}.')
  if values['num_evaluations'] > values['num_env_steps']:
    raise ConfigError(f'num_evaluations ({values["num_evaluations"]}) cannot exceed num_env_steps '
                      f'({values["num_env_steps"]}).')


# The modules whose gin configurables the wiring binds.
CONFIGURABLE_MODULES = tuple(entry.module for entry in rl.LEARNERS.values()) + (
    'ailgin.discriminator.learner', 'ailgin.discriminator.rewards',
                        'ailgin.run.configs', 'ailgin.tasks.envs', 'ailgin.tasks.demos')


class _DropNoise(logging.Filter):
  """Hides gin's per-candidate 'Path not found' lines while it searches include paths, and
  JAX's notice that this machine has no TPU."""

  def filter(self, record: logging.LogRecord) -> bool:
    return not (record.pathname.endswith('resource_reader.py')
                or 'Unable to initialize backend' in str(record.msg))


for _logger in ('', 'jax._src.xla_bridge'):
  logging.getLogger(_logger).addFilter(_DropNoise())


class ConfigError(ValueError):
  """A configuration that cannot run; raised before any training."""


def import_configurables() -> None:
  import importlib  # pylint: disable=import-outside-toplevel
  for module in CONFIGURABLE_MODULES:
    importlib.import_module(module)


def gin_literal(value: Any) -> str:
  if isinstance(value, float) and value == float('inf'):
    return "'inf'"
  return repr(value)


def _registered(target):
  configurable = target.split('.')[0]
  try:
    gin_config._REGISTRY.get_match(configurable)  # pylint: disable=protected-access
  except KeyError:
    return False
  return gin_config._REGISTRY.get_match(configurable) is not None  # pylint: disable=protected-access


def _macros():
  """(macro name, consumer parameters, default) of every choice and run setting."""
  rows = [(c.name, c.gin, c.default) for c in registry.CHOICES]
  return rows + [(name, (target,), default) for name, (target, default, _) in RUN_SETTINGS.items()]


def defaults_str() -> str:
  """Gin text binding every choice and run-setting macro to its default."""
  return '\n'.join(f'{name} = {gin_literal(default)}' for name, _, default in _macros())


def wiring_str() -> str:
  """Gin text pointing each registered consumer parameter at its macro."""
  return '\n'.join(f'{t} = %{name}' for name, targets, _ in _macros() for t in targets
                   if _registered(t))


def find_data_file(path: str) -> str:
  """``path`` as given if it exists, else relative to the repository root (shipped data)."""
  if os.path.exists(path) or os.path.isabs(path):
    return path
  candidate = os.path.join(REPO_ROOT, path)
  return candidate if os.path.exists(candidate) else path


def find_config_file(path: str, beside: Optional[str] = None, suffix: str = '.gin',
                     what: str = 'Gin file') -> str:
  """A gin, sweep or claims file: beside the file that names it (``beside``, a directory)
  first, then as given (absolute, or relative to the working directory), then under the shipped
  gin/, launch/ and their parent (CONFIG_ROOT); ``path`` without ``suffix`` also as
  ``path + suffix`` (``--gin_files=hopper``)."""
  names = (path,) if path.endswith(suffix) else (path, path + suffix)
  for root in ((beside,) if beside else ()) + ('',) + SEARCH_PATHS:
    for name in names:
      candidate = os.path.join(root, name)
      if os.path.isfile(candidate):
        return os.path.abspath(candidate)
  searched = ', '.join(((beside,) if beside else ()) + ('the working directory',) + SEARCH_PATHS)
  raise ConfigError(f'{what} {path!r} does not exist (searched {searched}).')


def find_gin_file(path: str, beside: Optional[str] = None) -> str:
  """A gin file (``find_config_file``)."""
  return find_config_file(path, beside)


def _statements(text, filename):
  parser = config_parser.ConfigParser(text, gin_config.ParserDelegate(skip_unknown=True))
  try:
    for statement in parser:
      yield statement
  except SyntaxError as e:
    raise ConfigError(f'Cannot parse gin {filename}: {e}') from e


def expand(path: str, stack: tuple = (), allow_dynamic_registration: bool = False) -> str:
  """The text of gin file ``path`` with each ``include`` replaced by the text of the file it
  names (found beside the including file first, see ``find_gin_file``), recursively; an include
  cycle is a ConfigError naming it. Macro names are checked on the way (``_check_macro_names``).
  """
  if path in stack:
    cycle = ' -> '.join(os.path.basename(p) for p in stack + (path,))
    raise ConfigError(f'Gin include cycle: {cycle}.')
  with open(path) as f:
    lines = f.read().splitlines(keepends=True)
  _check_macro_names(''.join(lines), path, allow_dynamic_registration)
  for st in reversed(list(_statements(''.join(lines), path))):
    if isinstance(st, config_parser.IncludeStatement):
      nested = find_gin_file(st.filename, beside=os.path.dirname(path))
      text = expand(nested, stack + (path,), allow_dynamic_registration)
      lines[st.location.line_num - 1] = text if text.endswith('\n') else text + '\n'
  return ''.join(lines)


# The modules the gin files and bindings of the last ``parse`` import (a run records them).
GIN_IMPORTS: List[str] = []


def _check_macro_names(text, filename, allow_dynamic_registration=False):
  """Rejects macros that are neither choices nor run settings (gin accepts any macro name) and,
  unless allowed, gin's dynamic registration; notes the modules the text imports
  (GIN_IMPORTS)."""
  known = set(registry.BY_NAME) | set(RUN_SETTINGS)
  for st in _statements(text, filename):
    if isinstance(st, config_parser.ImportStatement):
      if st.module.startswith('__gin__') and not allow_dynamic_registration:
        raise ConfigError(
            f'{filename}: `{st.location.line_content.strip()}` lets gin bindings call any Python '
            'function (os.system included); ailgin refuses it unless the command is given '
            '--gin_dynamic_registration. Import your module and bind its gin.configurable '
            'functions instead.')
      if st.module not in GIN_IMPORTS:
        GIN_IMPORTS.append(st.module)
    if (isinstance(st, config_parser.BindingStatement) and st.arg_name
        and st.selector.split('.')[-1] == 'Experiment'):
      from ailgin.run import configs  # pylint: disable=import-outside-toplevel
      new = configs.MOVED.get(st.arg_name)
      now = (f'; it is now {new} (or the macro {st.arg_name})' if new else
             f'; its fields are now {", ".join(c.__name__ for c in configs.CLASSES)}')
      raise ConfigError(f'{filename}: Experiment.{st.arg_name} is no longer a binding{now}.')
    if isinstance(st, config_parser.BindingStatement) and not st.arg_name and not st.scope:
      if st.selector not in known:
        close = difflib.get_close_matches(st.selector, known, n=1)
        hint = f' Did you mean {close[0]!r}?' if close else ''
        raise ConfigError(f'Unknown choice or setting {st.selector!r} in {filename}.{hint} '
                          'Run `ailgin-choices` for the choices; run settings are: '
                          f'{", ".join(sorted(RUN_SETTINGS))}.')


def parse(gin_files: Sequence[str] = (), gin_bindings: Sequence[str] = (), finalize: bool = True,
          allow_dynamic_registration: bool = False) -> dict:
  """Clears gin and parses defaults, wiring, ``gin_files`` and ``gin_bindings``, then validates.

  With ``finalize`` (a run) it also checks the configuration can run and locks gin. Gin files
  are code: they may import modules (a user's env), but gin's dynamic registration, which lets
  a binding call any function, is refused unless ``allow_dynamic_registration``. Returns the
  resolved choices (see ``resolve``).
  """
  import_configurables()
  gin.clear_config()
  GIN_IMPORTS.clear()
  gin.parse_config(defaults_str())
  gin.parse_config(wiring_str())
  texts = [expand(find_gin_file(f), allow_dynamic_registration=allow_dynamic_registration)
           for f in gin_files]
  for i, binding in enumerate(gin_bindings):
    _check_macro_names(binding, f'--gin_bindings[{i}] ({binding!r})', allow_dynamic_registration)
  for text in texts + ['\n'.join(gin_bindings)]:
    _parse_gin(text, 'A gin import')
  choices = resolve()
  validate(choices)
  if finalize:
    check_runnable(choices)
    check_run_settings()
    gin.finalize()
  return choices


def _new_code(statement) -> Optional[str]:
  """What a recorded gin statement would run that this process has not: gin's dynamic
  registration, an ``import`` of a module not yet imported, or a ``module:EnvId`` task whose
  module is not; None otherwise."""
  if isinstance(statement, config_parser.ImportStatement):
    module, what = statement.module, f'`{statement.location.line_content.strip()}`'
    if module.startswith('__gin__'):
      return f'{what} lets a binding call any Python function'
  elif (isinstance(statement, config_parser.BindingStatement) and statement.selector == 'task'
        and not statement.arg_name and isinstance(statement.value, str)):
    module, what = statement.value.rpartition(':')[0], f'its task {statement.value!r}'
  else:
    return None
  if not module or module in sys.modules:
    return None
  return f'{what} would import module {module!r}, which this command did not'


def parse_recorded(path: str, trust: bool = False, trust_flag: str = '',
                   defaults: bool = False) -> None:
  """Parses a run folder's recorded gin file ``path`` (its config.gin) as data, gin cleared first
  (with ``defaults``, the defaults and wiring then parsed first: an expert policy's .gin records
  only what builds its network).

  Run folders travel (a colleague's expert, a downloaded study), so reading one runs no code the
  user's own command did not: an ``import`` of a module this process has not imported, the
  module of a ``module:EnvId`` task likewise, and gin's dynamic registration are a ConfigError
  naming the module and ``trust_flag``, unless ``trust``. Importing a module already imported
  runs nothing, so a run of the user's env works once the command has imported it.
  """
  import_configurables()
  gin.clear_config()
  if defaults:
    gin.parse_config(defaults_str())
    gin.parse_config(wiring_str())
  with open(path) as f:
    text = f.read()
  if not trust:
    for statement in _statements(text, path):
      found = _new_code(statement)
      if found:
        raise ConfigError(f'{path}: {found}: reading a run folder runs no code of its own. Pass '
                          f'{trust_flag} if you trust the folder.')
  _parse_gin(text, f'{path}: an import')


def _parse_gin(text: str, what: str) -> None:
  """Hands ``text`` to gin's parser (the one place that does); its errors as ConfigError, an
  import's named as ``what``."""
  try:
    gin.parse_config(text, skip_unknown=False)
  except ImportError as e:
    raise ConfigError(f'{what} failed: {e}; run from the directory that holds the module, put '
                      'it on PYTHONPATH, or pip install it.') from e
  except (ValueError, SyntaxError, KeyError) as e:
    raise ConfigError(f'Invalid gin configuration: {e}') from e


def query(selector: str) -> Any:
  """The value gin gives ``selector`` (a parameter or "%macro"), macros followed."""
  value = gin.query_parameter(selector)
  while (isinstance(value, gin_config.ConfigurableReference)
         and value.configurable.selector == 'gin.macro'):
    value = gin.query_parameter(str(value))  # '%name'
  return value


def resolve() -> dict:
  """Choice name -> value its consumer receives (macros resolved; None where not bound)."""
  out = {}
  for c in registry.CHOICES:
    targets = [t for t in c.gin if _registered(t)]
    selector = targets[0] if targets else f'%{c.name}'
    try:
      out[c.name] = query(selector)
    except ValueError:
      out[c.name] = None
  return out


def coerce(choice: registry.Choice, value: Any) -> Any:
  """Checks ``value`` against the choice's type and options; returns the canonical value."""
  where = f'C{choice.cnum} {choice.name}'
  if value is None and choice.default is None:
    return None
  if choice.allows_inf and value in ('inf', float('inf')):
    return float('inf')
  if choice.type is bool:
    if not isinstance(value, bool):
      raise ConfigError(f'{where} must be True or False, got {value!r}.')
  elif choice.type is int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
      raise ConfigError(f'{where} must be a positive integer, got {value!r}.')
  elif choice.type is float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
      extra = " or 'inf'" if choice.allows_inf else ''
      raise ConfigError(f'{where} must be a number{extra}, got {value!r}.')
    if value == float('inf') and not choice.allows_inf:
      raise ConfigError(f'{where} cannot be infinite.')
    value = float(value)
    swept = choice.swept_range
    if swept and ((swept[0] > 0 and value <= 0) or (swept[0] == 0 and value < 0)):
      sign = 'positive' if swept[0] > 0 else 'zero or more'
      raise ConfigError(f'{where} must be {sign} (the paper sweeps {swept[0]:g} to '
                        f'{swept[1]:g}), got {value!r}.')
  elif choice.type is str:
    options = choice.options or ()
    if value not in options:
      close = difflib.get_close_matches(str(value), options, n=1)
      hint = f' Did you mean {close[0]!r}?' if close else ''
      raise ConfigError(f'{where} got {value!r}.{hint} Allowed: '
                        f'{", ".join(repr(o) for o in options)}.')
  return value


def validate(values: dict) -> None:
  """Checks every choice value and the incompatible combinations."""
  for c in registry.CHOICES:
    values[c.name] = coerce(c, values[c.name])
  algo = values['direct_rl_algorithm']
  if values['subtract_logp'] and not rl.entry(algo).stochastic:
    raise ConfigError(f"C40 subtract_logp=True needs a stochastic policy "
                      f"({' or '.join(registry.STOCHASTIC)}); "
                      f"direct_rl_algorithm={algo!r} has a deterministic one.")
  for c in registry.CHOICES:
    if values[c.name] is None and c.default_by is not None:
      values[c.name] = c.conditional_default(values)


def check_runnable(values: dict) -> None:
  """What a run needs beyond valid values: a known task and a normalization mode (task
  dependent, C55)."""
  from ailgin.tasks import envs  # pylint: disable=import-outside-toplevel
  task = query('%task')
  if task is None:
    raise ConfigError('No task: include a gin/env/<task>.gin fragment or bind task.')
  envs.check_task(task)
  if values['obs_normalization'] is None:
    raise ConfigError('C55 obs_normalization is task dependent and no gin file set it: include '
                      "a gin/env/<task>.gin fragment or bind obs_normalization='none'|'fixed'|"
                      "'online'.")
