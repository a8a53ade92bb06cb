"""Sweeps as data: the paper's experiment designs sampled from the C1-C56 registry.

A sweep file (TOML, under ``launch/sweeps/``) holds:

  experiment = "main"      # the registry's value sets to sample (wide, main or tradeoffs)
  tasks = ["hopper", ...]  # launch/<task>.gin of each env-dataset pair, or a launch file's path
                           # ("mine.gin", "../tasks/mine.gin": beside the sweep file first);
                           # a run's id and task column hold the file's name without .gin
  num_configs = 25334      # configurations, each trained on every task (paired comparisons)
  seeds = [0]              # training seeds per (configuration, task)
  sampler_seed = 0         # which configurations are drawn
  gin_files = []           # gin files bound after each task's launch file (beside it first)
  exclude = []             # choices of the experiment not to sample (they keep their defaults)
  grid = []                # if given: only these choices vary, over every combination
  [values]                 # value sets that replace the experiment's, e.g. expert_replay = [...]
  [bindings]               # fixed overrides, e.g. num_env_steps = 1000000
  [configs]                # if given: per task, the only configuration ids it runs, e.g.
                           # hopper = [3, 17] (the configurations of another sweep, rerun)

Every choice with a value set is drawn independently and uniformly; a sub-choice only where its
condition holds (given the sampled or fixed value of its parent), from the set of that parent
value where the appendix lists sets per parent, and it is absent otherwise. Configuration k of a
sweep depends only on (sampler_seed, k): the draw of a choice hashes (sampler_seed, k, name), so
it is the same on every machine, numpy version and re-run.

A ``grid`` sweep varies only the listed choices, over their full factorial (configuration k is
the k-th combination, the last choice varying fastest; ``num_configs`` defaults to the number
of combinations); every other choice keeps its default or binding.
"""
import dataclasses
import hashlib
import math
import os
import tomllib
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

from ailgin import config, registry


class SweepError(ValueError):
  """A sweep file that cannot be sampled."""


@dataclasses.dataclass(frozen=True)
class Sweep:
  path: str
  experiment: str
  tasks: tuple  # Task labels: the launch file's name without .gin.
  num_configs: int
  seeds: tuple
  sampler_seed: int
  gin_files: tuple
  value_sets: dict  # choice name -> list | {parent value: list}, the choices sampled.
  bindings: dict    # fixed overrides: name -> value.
  grid: tuple = ()  # choices enumerated in full factorial (then nothing is sampled).
  task_files: dict = dataclasses.field(default_factory=dict)  # label -> launch file path.
  configs: Optional[dict] = None  # task label -> the configuration ids it runs (None: all).


def _depth(choice):
  return 0 if choice.parent is None else 1 + _depth(registry.BY_NAME[choice.parent])


def read_toml(path: str, what: str, error: type) -> Tuple[str, dict]:
  """(its path, its contents) of the TOML file ``path`` (a sweep or claims file, ``what`` in the
  message), found as config.find_config_file finds it (the working directory, then the shipped
  launch/); ``error`` (a ValueError class) in one line where it is missing or not TOML."""
  try:
    path = config.find_config_file(path, suffix='.toml', what=what)
    with open(path, 'rb') as f:
      return path, tomllib.load(f)
  except config.ConfigError as e:
    raise error(str(e)) from e
  except tomllib.TOMLDecodeError as e:
    raise error(f'{what} {path!r} is not valid TOML: {e}') from e


def _task_files(path: str, tasks: Any, here: str) -> Dict[str, str]:
  """Task label -> its launch file, found beside the sweep file ``path`` (in ``here``) first."""
  if (not isinstance(tasks, list) or not tasks
      or not all(isinstance(t, str) and t for t in tasks)):
    raise SweepError(f'{path!r}: tasks must be a non-empty list of task launch files (e.g. '
                     f'tasks = ["hopper", "walker2d"]), got {tasks!r}.')
  task_files = {}
  for task in tasks:
    file = task if task.endswith('.gin') else f'{task}.gin'
    label = os.path.basename(file)[:-len('.gin')]
    if label in task_files:
      raise SweepError(f'{path!r}: two tasks are labelled {label!r} (tasks {tasks}); '
                       'each task needs a launch file of its own name.')
    task_files[label] = config.find_gin_file(file, beside=here)
  return task_files


def _seeds(path: str, seeds: Any) -> Tuple[int, ...]:
  if (not isinstance(seeds, list) or not seeds
      or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
    raise SweepError(f'{path!r}: seeds must be a non-empty list of integers >= 0, got {seeds!r}.')
  if len(set(seeds)) != len(seeds):
    raise SweepError(f'{path!r}: seeds {seeds} repeat a seed (two runs would share a directory).')
  return tuple(seeds)


def _configs(path: str, configs: Any, tasks: Sequence[str],
             num_configs: int) -> Dict[str, Tuple[int, ...]]:
  """[configs]: every task's configuration ids, each an integer in [0, num_configs) once."""
  if not isinstance(configs, dict) or set(configs) != set(tasks):
    raise SweepError(f'{path!r}: [configs] must list the configuration ids of every task '
                     f'({", ".join(tasks)}), got {configs!r}.')
  out = {}
  for task, ids in configs.items():
    if (not isinstance(ids, list) or len(set(ids)) != len(ids) or not all(
        isinstance(k, int) and not isinstance(k, bool) and 0 <= k < num_configs for k in ids)):
      raise SweepError(f'{path!r}: [configs] {task} must be a list of distinct configuration ids '
                       f'in 0-{num_configs - 1} (num_configs = {num_configs}), got {ids!r}.')
    out[task] = tuple(sorted(ids))
  return out


def load(path: str) -> 'Sweep':
  """Reads and checks a sweep file."""
  path, data = read_toml(path, 'Sweep file', SweepError)
  known = {'experiment', 'tasks', 'num_configs', 'seeds', 'sampler_seed', 'gin_files', 'exclude',
           'values', 'bindings', 'grid', 'configs'}
  unknown = set(data) - known
  if unknown:
    raise SweepError(f'{path!r}: unknown keys {sorted(unknown)}; allowed: {sorted(known)}.')
  experiment = data.get('experiment')
  if experiment not in registry.EXPERIMENTS:
    raise SweepError(f'{path!r}: experiment must be one of {registry.EXPERIMENTS}, '
                     f'got {experiment!r}.')
  here = os.path.dirname(os.path.abspath(path))
  task_files = _task_files(path, data.get('tasks'), here)
  gin_files = tuple(config.find_gin_file(f, beside=here) for f in data.get('gin_files', []))
  grid = tuple(data.get('grid', []))
  names = [n for n in list(data.get('exclude', [])) + list(data.get('values', {}))
           + list(data.get('bindings', {})) + list(grid)
           if n not in registry.BY_NAME and n not in config.RUN_SETTINGS]
  if names:
    raise SweepError(f'{path!r}: unknown choices {names}; see ailgin-choices.')
  value_sets = {c.name: c.values[experiment] for c in registry.CHOICES
                if experiment in c.values and c.name not in data.get('exclude', [])}
  for name, values in data.get('values', {}).items():
    if not isinstance(values, list) or not values:
      raise SweepError(f'{path!r}: [values] {name} must be a non-empty list of values, got '
                       f'{values!r}.')
    value_sets[name] = [_checked(path, f'[values] {name}', name, _from_toml(v)) for v in values]
  bindings = {k: _checked(path, f'[bindings] {k}', k, _from_toml(v))
              for k, v in data.get('bindings', {}).items()}
  for name in bindings:
    value_sets.pop(name, None)
  seeds = _seeds(path, data.get('seeds', [0]))
  num_configs = data.get('num_configs', 1)
  if isinstance(num_configs, bool) or not isinstance(num_configs, int) or num_configs < 1:
    raise SweepError(f'{path!r}: num_configs must be an integer >= 1 (the configurations '
                     f'sampled), got {num_configs!r}.')
  if grid:
    bad = [n for n in grid if not isinstance(value_sets.get(n), list)]
    if bad:
      raise SweepError(f'{path!r}: grid choices {bad} need one value list each (a [values] '
                       'entry or an experiment set that is not per parent).')
    value_sets = {n: value_sets[n] for n in grid}
    size = math.prod(len(value_sets[n]) for n in grid)
    num_configs = data.get('num_configs', size)
    if num_configs != size:
      raise SweepError(f'{path!r}: the grid has {size} combinations, num_configs says '
                       f'{num_configs}.')
  sampler_seed = data.get('sampler_seed', 0)
  if isinstance(sampler_seed, bool) or not isinstance(sampler_seed, int):
    raise SweepError(f'{path!r}: sampler_seed must be an integer, got {sampler_seed!r}.')
  configs = (_configs(path, data['configs'], tuple(task_files), num_configs) if 'configs' in data
             else None)
  return Sweep(path, experiment, tuple(task_files), num_configs, seeds, sampler_seed,
               gin_files, value_sets, bindings, grid, task_files, configs)


def _from_toml(value):
  return float('inf') if value == 'inf' else value


def _checked(path, where, name, value):
  """``value``, where a run takes it as choice or run setting ``name`` (config.coerce, or a run
  setting's minimum); SweepError naming ``where`` and what is allowed otherwise."""
  if name in config.RUN_SETTING_MINIMUM:
    minimum = config.RUN_SETTING_MINIMUM[name]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
      raise SweepError(f'{path!r}: {where}: {name} must be an integer >= {minimum}, got '
                       f'{value!r}.')
    return value
  if name not in registry.BY_NAME:
    return value
  try:
    config.coerce(registry.BY_NAME[name], value)
  except config.ConfigError as e:
    raise SweepError(f'{path!r}: {where}: {e}') from e
  return value


def _draw(sampler_seed, k, name, n):
  digest = hashlib.sha256(f'{sampler_seed}/{k}/{name}'.encode()).digest()
  return int.from_bytes(digest[:8], 'big') % n


def sample(sweep: 'Sweep', k: int) -> dict:
  """Configuration ``k``: choice name -> value for every sampled choice active in it."""
  if sweep.grid:
    out = {}
    for name in reversed(sweep.grid):
      k, i = divmod(k, len(sweep.value_sets[name]))
      out[name] = sweep.value_sets[name][i]
    return {n: out[n] for n in sweep.grid}
  context = {c.name: c.default for c in registry.CHOICES}
  context.update(sweep.bindings)
  out = {}
  order = sorted((registry.BY_NAME[n] for n in sweep.value_sets), key=lambda c: (_depth(c), c.cnum))
  for c in order:
    if not registry.is_active(c, context):
      continue
    spec = sweep.value_sets[c.name]
    if isinstance(spec, dict):
      assert c.parent is not None  # A value set by parent value has a parent.
      spec = spec.get(context[c.parent])
      if spec is None:  # Not sampled under this parent value.
        continue
    value = spec[_draw(sweep.sampler_seed, k, c.name, len(spec))]
    out[c.name] = context[c.name] = value
  return out


def recorded(sweep: 'Sweep', k: int) -> dict:
  """What the index records of configuration ``k``: its sampled choices, and the value of each
  choice whose default depends on one of them (C42's learning rate where only C45 is swept: App.
  D's per-regularizer value, or the sweep's binding), so the analysis sees every value that
  differs between configurations, and between sweeps analysed together."""
  sampled = sample(sweep, k)
  context = {**{c.name: c.default for c in registry.CHOICES}, **sweep.bindings, **sampled}
  extra = {c.name: context[c.name] if context[c.name] is not None
           else c.conditional_default(context)
           for c in registry.CHOICES if c.default_by and c.default_by[0] in sampled}
  return {**sampled, **extra}


def gin_bindings(sweep: 'Sweep', sampled: dict) -> List[str]:
  """The gin bindings of one configuration: fixed overrides, then the sampled choices."""
  return [f'{n} = {config.gin_literal(v)}' for n, v in {**sweep.bindings, **sampled}.items()]


def spec(sweep: 'Sweep', bindings: Sequence[str]) -> dict:
  """What a run's index row keeps of its configuration beyond its sampled choices: the names of
  the gin files after its launch file and its gin bindings (fixed overrides included)."""
  return {'gin_files': [os.path.basename(f) for f in sweep.gin_files], 'bindings': bindings}


def runs(sweep: 'Sweep') -> Iterator[tuple]:
  """Every (config id, task, seed, gin files, gin bindings) of the sweep, config-major."""
  for k in range(sweep.num_configs):
    tasks = [t for t in sweep.tasks if sweep.configs is None or k in sweep.configs[t]]
    if not tasks:
      continue
    bindings = gin_bindings(sweep, sample(sweep, k))
    for task in tasks:
      for seed in sweep.seeds:
        yield k, task, seed, [sweep.task_files[task], *sweep.gin_files], bindings

