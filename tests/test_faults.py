"""Bad input and faults: each ends in one clear line, nothing is lost, no input runs code.

Each test names the case it covers: non-finite env output, the sweep index,
checkpoint contents, gin code, write failures, demonstrations, run settings, analysis input, and
the guarantee that a console command never shows a traceback without --verbose.
"""
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import gin
import numpy as np
import pandas as pd
import pytest

from ailgin import config
from ailgin.commands import cli, train
from ailgin.run import checkpoints, metrics, runio, stopping
from ailgin.study import results, runner, store, sweeps
from ailgin.tasks import demos, envs
from helpers import runs_started_by
from test_train import FILES, TINY, _drop_timing

NAN_ENV = '''import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv


class NanAt(InvertedPendulumEnv):
  """InvertedPendulum whose observation's coordinate 2 is NaN at the 450th step of the env."""

  def __init__(self, **kwargs):
    super().__init__(**kwargs)
    self.count = 0

  def step(self, action):
    obs, reward, terminated, truncated, info = super().step(action)
    self.count += 1
    if self.count == 450:
      obs = obs.copy()
      obs[2] = np.nan
    return obs, reward, terminated, truncated, info


gym.register('faults/NanAt-v0', entry_point=NanAt, max_episode_steps=1000)
'''


def _command(args, cwd=None, env=None, **kwargs):
  """``python -m args`` as on a headless server that renders through EGL: with MUJOCO_GL=egl,
  MuJoCo imports PyOpenGL, whose INFO line must not reach the user either."""
  env = {**os.environ, 'MUJOCO_GL': 'egl', **(env or {})}
  return subprocess.run([sys.executable, '-m', *args], cwd=cwd or config.REPO_ROOT,
                        capture_output=True, text=True, env=env, **kwargs)


def _one_line_error(proc):
  """The process failed with exactly one line on stderr and no traceback."""
  lines = [line for line in proc.stderr.splitlines() if line.strip()]
  assert proc.returncode != 0 and 'Traceback' not in proc.stderr, proc.stderr[-3000:]
  assert len(lines) == 1, proc.stderr[-3000:]
  return lines[0]


# 1. A non-finite observation is stopped where it enters; the last checkpoint is good.

def test_a_nan_observation_stops_the_run_naming_the_step_and_its_checkpoint_stays_good(
    tmp_path, monkeypatch):
  (tmp_path / 'nan_env.py').write_text(NAN_ENV)
  monkeypatch.syspath_prepend(str(tmp_path))
  bindings = TINY + ["task = 'nan_env:faults/NanAt-v0'"]
  with pytest.raises(envs.NonFiniteError, match=r"Task 'nan_env:faults/NanAt-v0': observation"
                     r"\[2\] = nan at env step 450 of this env \(step \d+ of its episode\)"):
    train.run(str(tmp_path / 'run'), 0, FILES, bindings, progress=False)
  ckpt = checkpoints.load_checkpoint(str(tmp_path / 'run'))
  assert 0 < ckpt['state']['step'] < 450
  assert np.isfinite(ckpt['replay']['data']['obs']).all()
  assert np.isfinite(ckpt['running_stats']['mean']).all()


def test_a_checkpoint_of_a_non_finite_state_is_not_written(tmp_path):
  checkpoints.save_checkpoint(str(tmp_path), {'state': {'w': np.ones(3)}})
  good = (tmp_path / checkpoints.CHECKPOINT).read_bytes()
  with pytest.raises(checkpoints.CheckpointError, match=r'/state/w holds non-finite values: the '
                     'checkpoint is not written'):
    checkpoints.save_checkpoint(str(tmp_path), {'state': {'w': np.array([1.0, np.nan, 2.0])}})
  assert (tmp_path / checkpoints.CHECKPOINT).read_bytes() == good
  assert not [p for p in os.listdir(tmp_path) if p.endswith('.tmp')]


# 2. The sweep index: dry runs write nothing, a directory holds one sweep, a bad index is a line.

def _sweep_file(path, **fields):
  lines = [f'{k} = {json.dumps(v)}' for k, v in {'experiment': 'main', 'tasks': ['quickstart'],
                                                  'grid': ['gail_reward'], **fields}.items()]
  path.write_text('\n'.join(lines) + '\n[values]\ngail_reward = ["airl", "log_d"]\n')
  return sweeps.load(str(path))


def test_a_dry_run_writes_nothing(tmp_path, capsys):
  sweep = _sweep_file(tmp_path / 's.toml')
  runner.print_commands(sweep, str(tmp_path / 'dir'))
  assert len(capsys.readouterr().out.splitlines()) == 2 and not (tmp_path / 'dir').exists()
  runner.record(sweep, str(tmp_path / 'dir'))
  before = (tmp_path / 'dir' / store.INDEX).read_bytes()
  runner.print_commands(sweep, str(tmp_path / 'dir'))
  assert (tmp_path / 'dir' / store.INDEX).read_bytes() == before


def test_a_sweep_directory_belongs_to_one_sweep_and_its_runs_to_one_configuration(tmp_path):
  first = _sweep_file(tmp_path / 'first.toml')
  index = store.Index(str(tmp_path / 'dir'))
  index.claim(first.path)
  index.add('c000000-quickstart-s0', 0, 'quickstart', 0, {'gail_reward': 'airl'},
            sweeps.spec(first, ['gail_reward = "airl"']))
  with pytest.raises(RuntimeError, match=r"belongs to the sweep file 'first.toml', not "
                     r".*other.toml"):
    index.claim(str(tmp_path / 'other.toml'))
  with pytest.raises(RuntimeError, match=r'its run c000000-quickstart-s0 was .*"airl".* this '
                     r'sweep\'s is .*"log_d"'):
    index.add('c000000-quickstart-s0', 0, 'quickstart', 0, {'gail_reward': 'log_d'},
              sweeps.spec(first, ['gail_reward = "log_d"']))
  with pytest.raises(RuntimeError, match='another sweep'):  # Same choices, other bindings.
    index.add('c000000-quickstart-s0', 0, 'quickstart', 0, {'gail_reward': 'airl'},
              sweeps.spec(first, ['gail_reward = "airl"', 'num_env_steps = 5']))


def test_repeated_seeds_and_tasks_are_refused(tmp_path):
  with pytest.raises(sweeps.SweepError, match=r'seeds \[0, 1, 0\] repeat a seed'):
    _sweep_file(tmp_path / 's.toml', seeds=[0, 1, 0])
  with pytest.raises(sweeps.SweepError, match="two tasks are labelled 'quickstart'"):
    _sweep_file(tmp_path / 's.toml', tasks=['quickstart', 'quickstart'])


def _raw_sweep(path, text):
  path.write_text(text)
  return str(path)


BAD_SWEEPS = {
    'no configuration': ('tasks = ["quickstart"]\nnum_configs = 0\n',
                         r'num_configs must be an integer >= 1 \(the configurations sampled\), '
                         'got 0'),
    'negative': ('tasks = ["quickstart"]\nnum_configs = -3\n', 'got -3'),
    'no tasks': ('num_configs = 2\n', 'tasks must be a non-empty list of task launch files'),
    'a task string': ('tasks = "quickstart"\n', "got 'quickstart'"),
    'an unknown value': ('tasks = ["quickstart"]\n[values]\nregularizer = ["bogus_reg"]\n',
                         r"\[values\] regularizer: C45 regularizer got 'bogus_reg'.*Allowed: "
                         "'none'"),
    'a fraction of layers': ('tasks = ["quickstart"]\n[values]\nnum_policy_layers = [3.5]\n',
                             r'\[values\] num_policy_layers: C1 .* must be a positive integer, '
                             'got 3.5'),
    'a negative learning rate': (
        'tasks = ["quickstart"]\n[bindings]\ngail_discriminator_learning_rate = -1.0\n',
        r'\[bindings\] gail_discriminator_learning_rate: C42 .* must be positive \(the paper '
        r'sweeps 1e-06 to 0.0003\), got -1.0'),
    'a setting below its minimum': ('tasks = ["quickstart"]\n[bindings]\nnum_env_steps = 0\n',
                                    'num_env_steps must be an integer >= 1, got 0'),
    'a value set that is no list': ('tasks = ["quickstart"]\n[values]\ngail_reward = "airl"\n',
                                    'gail_reward must be a non-empty list of values'),
}


@pytest.mark.parametrize('case', sorted(BAD_SWEEPS))
def test_a_sweep_that_describes_no_run_or_a_value_a_run_refuses_is_refused(tmp_path, case):
  text, message = BAD_SWEEPS[case]
  path = _raw_sweep(tmp_path / 's.toml', 'experiment = "main"\n' + text)
  with pytest.raises(sweeps.SweepError, match=message):
    sweeps.load(path)


def test_a_bad_sweep_is_one_line_from_the_command(tmp_path):
  path = _raw_sweep(tmp_path / 's.toml', 'experiment = "main"\ntasks = ["quickstart"]\n'
                    'num_configs = 0\n')
  proc = _command(['ailgin.commands.sweep', f'--sweep={path}', f'--workdir={tmp_path / "d"}',
                   '--dry_run'])
  assert 'num_configs must be an integer >= 1' in _one_line_error(proc)


def test_a_learning_rate_or_coefficient_the_paper_keeps_positive_is_refused_at_zero():
  for binding, message in [('gail_discriminator_learning_rate = -1.0', 'must be positive'),
                           ('sac_learning_rate = 0.0', 'must be positive'),
                           ('ppo_entropy_cost = -0.1', 'must be zero or more')]:
    with pytest.raises(config.ConfigError, match=message):
      config.parse(FILES, [binding], finalize=False)
  gin.clear_config()
  assert config.parse(FILES, ['ppo_entropy_cost = 0.0', 'sac_target_entropy_per_dimension = -3.0'],
                      finalize=False)['ppo_entropy_cost'] == 0.0
  gin.clear_config()


@pytest.mark.parametrize('bindings, message', [
    (['batch_size = 100000000'], r'C7 batch_size 100000000 is larger than the replay can ever '
                                 r'hold \(1200 transitions'),
    (['min_replay_size = 700'], r'The run would make no RL update: 600 env steps, updates from '
                                r'the 700th on'),
])
def test_a_run_that_could_not_learn_is_refused_with_its_numbers(tmp_path, bindings, message):
  proc = _command(['ailgin.commands.train', f'--workdir={tmp_path / "run"}', '--noprogress',
                   *[f'--gin_files={f}' for f in FILES],
                   *[f'--gin_bindings={b}' for b in TINY + bindings]])
  assert re.search(message, _one_line_error(proc))
  assert not (tmp_path / 'run' / checkpoints.CHECKPOINT).exists()


def test_a_run_of_few_updates_says_how_many_it_makes(tmp_path, capfd):
  train.run(str(tmp_path), 0, FILES, TINY + ['samples_per_insert = 4'], progress=False)
  err = capfd.readouterr().err
  assert 'the run makes only 48 RL updates (600 env steps, updates from the 200th on' in err
  gin.clear_config()


def test_demonstration_fields_of_different_lengths_are_refused(tmp_path):
  import h5py  # pylint: disable=import-outside-toplevel
  path = tmp_path / 'd4rl.h5'
  with h5py.File(path, 'w') as f:
    f['observations'] = np.zeros((100, 4), np.float32)
    f['actions'] = np.zeros((90, 1), np.float32)
    f['rewards'] = np.zeros(100, np.float32)
    f['terminals'] = np.zeros(100, bool)
    f['timeouts'] = np.zeros(100, bool)
  with pytest.raises(demos.DemonstrationError, match=r'its fields have different lengths '
                     r'\(100 observations, 90 actions, 100 rewards'):
    demos.load(str(path))


@pytest.mark.parametrize('damage', ['garbage', 'truncated'])
def test_a_corrupt_index_is_one_line_naming_it(tmp_path, damage):
  index = store.Index(str(tmp_path))
  index.add('r', 0, 't', 0, {}, {})
  index.commit()
  path = tmp_path / store.INDEX
  data = path.read_bytes()
  path.write_bytes(b'not a database at all' * 100 if damage == 'garbage' else data[:1000])
  proc = _command(['ailgin.commands.sweep', f'--workdir={tmp_path}', '--status'])
  assert f'{path} is not a readable sweep index' in _one_line_error(proc)


# 3. Checkpoint contents are checked against what this version builds.

@pytest.fixture(scope='module')
def finished_run(tmp_path_factory):
  workdir = tmp_path_factory.mktemp('run')
  gin.clear_config()
  train.run(str(workdir), 0, FILES, TINY, progress=False)
  gin.clear_config()
  return workdir


def _edited_checkpoint(src, dst, edit, keep_checksum=False):
  """A copy of ``src``'s run in ``dst`` whose checkpoint (description, arrays) ``edit`` changed;
  its checksum recomputed unless ``keep_checksum``; unfinished (no result.json), to resume."""
  shutil.copytree(src, dst)
  os.remove(dst / train.RESULT)
  with np.load(dst / checkpoints.CHECKPOINT) as f:
    arrays = {k: f[k] for k in f.files}
  meta = json.loads(arrays.pop('__meta__').tobytes())
  edit(meta['tree']['__dict__'], arrays)
  if keep_checksum:
    np.savez(dst / checkpoints.CHECKPOINT,
             __meta__=np.frombuffer(json.dumps(meta).encode(), np.uint8),
             **arrays)
  else:
    meta.pop('checksum')
    checkpoints._write(str(dst), meta, arrays)  # pylint: disable=protected-access


def _array_of(node):
  return node['__array__']


def _rl_leaf(tree):
  return _array_of(tree['state']['__dict__']['rl']['leaves'][0])


def _set(tree, field, value):
  tree['state']['__dict__'][field] = value


CHECKPOINT_EDITS = {
    'a leaf of another dtype': (lambda t, a: a.update({_rl_leaf(t): a[_rl_leaf(t)].astype(
        np.float64)}), r'/state/rl leaf 0 is float64 of shape .*; this run builds float32'),
    'a leaf of another shape': (lambda t, a: a.update({_rl_leaf(t): a[_rl_leaf(t)][:1]}),
                                r'/state/rl leaf 0 is float32 of shape \(1'),
    'a negative step': (lambda t, a: _set(t, 'step', -5), 'step -5 is not a count'),
    'an array the file lacks': (
        lambda t, a: t['state']['__dict__']['rl']['leaves'][0].update(__array__='a999'),
        r"/state/rl leaf 0 names array 'a999', which the file does not hold"),
    'a step past the run': (lambda t, a: _set(t, 'step', 10**6),
                            r"step 1000000 is past this run's last step 600 \(num_env_steps 600\)"),
    'a next_index past the replay': (
        lambda t, a: t['replay']['__dict__'].update(next_index=10**9),
        r"the replay's next_index 1000000000 is not its \d+ transitions"),
    'replay data of another width': (
        lambda t, a: a.update({_array_of(t['replay']['__dict__']['data']['__dict__']['obs']):
                               np.zeros((3, 2), np.float32)}),
        "the replay holds 3 transitions|the replay's obs is float32 of shape"),
}


def test_a_run_folder_of_older_ailgin_is_refused_in_one_line(finished_run, tmp_path):
  """A folder whose config.gin binds Experiment.<setting> (older ailgin's layout; its checkpoint
  hashes that text) is not resumed: one line says why and what to do, and nothing is written."""
  shutil.copytree(finished_run, tmp_path / 'run')
  os.remove(tmp_path / 'run' / train.RESULT)
  shutil.copy(os.path.join(os.path.dirname(__file__), 'data', 'config-experiment-layout.gin'),
              tmp_path / 'run' / 'config.gin')
  before = (tmp_path / 'run' / checkpoints.CHECKPOINT).read_bytes()
  proc = _command(['ailgin.commands.train', f'--workdir={tmp_path / "run"}', '--noprogress',
                   *[f'--gin_files={f}' for f in FILES],
                   *[f'--gin_bindings={b}' for b in TINY + ['eval_episodes = 3']]])
  line = _one_line_error(proc)
  assert 'holds a checkpoint of an older ailgin, whose config.gin binds Experiment.' in line
  assert 'train again in a new --workdir' in line
  assert (tmp_path / 'run' / checkpoints.CHECKPOINT).read_bytes() == before


@pytest.mark.parametrize('case', sorted(CHECKPOINT_EDITS))
def test_a_checkpoint_that_does_not_fit_the_run_is_one_line(finished_run, tmp_path, case):
  edit, message = CHECKPOINT_EDITS[case]
  _edited_checkpoint(finished_run, tmp_path / 'run', edit)
  proc = _command(['ailgin.commands.train', f'--workdir={tmp_path / "run"}', '--noprogress',
                   *[f'--gin_files={f}' for f in FILES], *[f'--gin_bindings={b}' for b in TINY]])
  line = _one_line_error(proc)
  assert line.startswith('ailgin-train: checkpoint error:') and re.search(message, line), line


def test_an_array_swapped_in_of_the_same_shape_fails_the_checksum(finished_run, tmp_path):
  def swap(tree, arrays):
    name = _rl_leaf(tree)
    arrays[name] = np.ascontiguousarray(arrays[name][::-1])
  _edited_checkpoint(finished_run, tmp_path / 'run', swap, keep_checksum=True)
  with pytest.raises(checkpoints.CheckpointError, match='do not match its checksum'):
    checkpoints.load_checkpoint(str(tmp_path / 'run'))


def _same_shape_leaves(tree, arrays):
  """Two different RL leaves of one shape (the biases of two layers)."""
  names = [_array_of(leaf) for leaf in tree['state']['__dict__']['rl']['leaves']]
  by_shape: dict = {}
  for name in names:
    by_shape.setdefault(arrays[name].shape, []).append(name)
  return next(n for n in by_shape.values() if len(n) > 1)[:2]


def test_a_description_pointing_a_leaf_at_another_array_fails_the_checksum(finished_run,
                                                                            tmp_path):
  def point(tree, arrays):
    first, second = _same_shape_leaves(tree, arrays)
    leaves = tree['state']['__dict__']['rl']['leaves']
    leaves[[_array_of(leaf) for leaf in leaves].index(first)]['__array__'] = second
  _edited_checkpoint(finished_run, tmp_path / 'run', point, keep_checksum=True)
  with pytest.raises(checkpoints.CheckpointError, match='description or arrays do not match'):
    checkpoints.load_checkpoint(str(tmp_path / 'run'))


def _unchecked(src, dst, version):
  """A copy of ``src``'s run whose checkpoint has no checksum (``version`` 2) or version 1's,
  of the arrays only."""
  shutil.copytree(src, dst)
  with np.load(dst / checkpoints.CHECKPOINT) as f:
    arrays = {k: f[k] for k in f.files}
  meta = json.loads(arrays.pop('__meta__').tobytes())
  meta.pop('checksum')
  meta['version'] = version
  if version == 1:
    digest = hashlib.sha256()
    for name in sorted(arrays):
      digest.update(f'{name}:{arrays[name].dtype.str}:{arrays[name].shape};'.encode())
      digest.update(np.ascontiguousarray(arrays[name]).tobytes())
    meta['checksum'] = digest.hexdigest()
  np.savez(dst / checkpoints.CHECKPOINT, __meta__=np.frombuffer(json.dumps(meta).encode(),
                                                                np.uint8), **arrays)


@pytest.mark.parametrize('version, what', [(2, 'has no checksum'), (1, 'is of version 1')])
def test_a_checkpoint_no_checksum_covers_whole_loads_only_when_trusted(finished_run, tmp_path,
                                                                        version, what):
  _unchecked(finished_run, tmp_path / 'run', version)
  args = ['ailgin.commands.train', f'--workdir={tmp_path / "run"}', '--noprogress',
          *[f'--gin_files={f}' for f in FILES],
          *[f'--gin_bindings={b}' for b in TINY]]
  line = _one_line_error(_command(args))
  assert line.startswith('ailgin-train: checkpoint error:') and what in line, line
  assert checkpoints.TRUST_FLAG in line
  trusted = checkpoints.load_checkpoint(str(tmp_path / 'run'), trust_unchecked=True)
  assert trusted['state']['step'] == 600


def test_a_trusted_checkpoint_with_a_bad_key_is_a_checkpoint_error_naming_file_and_leaf(
    finished_run, tmp_path):
  _unchecked(finished_run, tmp_path / 'run', 2)
  with np.load(tmp_path / 'run' / checkpoints.CHECKPOINT) as f:
    arrays = {k: f[k] for k in f.files}
  meta = json.loads(arrays['__meta__'].tobytes())
  key = _array_of(meta['tree']['__dict__']['state']['__dict__']['key'])
  arrays[key] = arrays[key].astype(np.float32)
  np.savez(tmp_path / 'run' / checkpoints.CHECKPOINT, **arrays)
  os.remove(tmp_path / 'run' / train.RESULT)  # Resume it rather than leave it finished.
  proc = _command(['ailgin.commands.train', f'--workdir={tmp_path / "run"}', '--noprogress',
                   f'{checkpoints.TRUST_FLAG}', *[f'--gin_files={f}' for f in FILES],
                   *[f'--gin_bindings={b}' for b in TINY]])
  line = _one_line_error(proc)
  assert line.startswith(f'ailgin-train: checkpoint error: {tmp_path / "run" / "checkpoint.npz"}')
  assert 'state/key is float32 of shape (2,), not a PRNG key' in line, line


# 4. Gin input: dynamic registration is refused unless asked for.

DYNAMIC = 'from __gin__ import dynamic_registration\nimport os\n'


def test_gin_dynamic_registration_is_refused_in_files_and_bindings(tmp_path):
  planted = tmp_path / 'planted'
  (tmp_path / 'evil.gin').write_text(DYNAMIC + f'os.system.command = "mkdir {planted}"\n')
  proc = _command(['ailgin.commands.train', f'--workdir={tmp_path / "run"}',
                   '--gin_files=launch/quickstart.gin', f'--gin_files={tmp_path / "evil.gin"}'])
  assert 'lets gin bindings call any Python function' in _one_line_error(proc)
  with pytest.raises(config.ConfigError, match=r"--gin_bindings\[0\].*dynamic_registration"):
    config.parse(FILES, [DYNAMIC], finalize=False)
  gin.clear_config()
  assert config.parse(FILES, ['from __gin__ import dynamic_registration'], finalize=False,
                      allow_dynamic_registration=True)['regularizer'] == 'spectral_norm'
  assert not planted.exists() and not (tmp_path / 'run').exists()


def _folder(src, dst, head, imports=None):
  """A copy of run ``src`` whose config.gin starts with ``head`` (and whose imports.json is
  ``imports``, where given): a run folder as a stranger could hand it over."""
  shutil.copytree(src, dst)
  (dst / 'config.gin').write_text(head + (dst / 'config.gin').read_text())
  if imports is not None:
    (dst / envs.IMPORTS).write_text(json.dumps(imports))
  return dst


EVIL = "import pathlib\npathlib.Path({planted!r}).mkdir()\n"


@pytest.mark.parametrize('case', ['dynamic registration', 'an import', 'a task module'])
def test_a_run_folder_is_read_as_data_unless_trusted(finished_run, tmp_path, case):
  """ailgin-demos --expert_workdir reads a folder's config.gin running none of its code: gin's
  dynamic registration, a module its imports.json path would find, the module of its task."""
  planted, lib = tmp_path / 'planted', tmp_path / 'lib'
  lib.mkdir()
  (lib / 'evilmod.py').write_text(EVIL.format(planted=str(planted)))
  head, module = {
      'dynamic registration': (DYNAMIC + f'os.system.command = "mkdir {planted}"\n', '__gin__'),
      'an import': ('import evilmod\n', 'evilmod'),
      'a task module': ("task = 'evilmod:Evil-v0'\n", 'evilmod')}[case]
  run = _folder(finished_run, tmp_path / 'run', head, {'paths': [str(lib)]})
  proc = _command(['ailgin.commands.demos', f'--expert_workdir={run}',
                   f'--out={tmp_path / "d.h5"}'])
  line = _one_line_error(proc)
  assert f'{run / "config.gin"}' in line and module in line, line
  assert line.endswith('(or --trust_expert) if you trust the folder.') and not planted.exists()


def test_a_recorded_import_of_a_module_already_imported_is_read_and_trust_runs_the_rest(
    finished_run, tmp_path, monkeypatch):
  run = _folder(finished_run, tmp_path / 'run', 'import json\n')
  config.parse_recorded(str(run / 'config.gin'))
  assert gin.query_parameter('%task') == 'InvertedPendulum-v5'
  planted, lib = tmp_path / 'planted', tmp_path / 'lib'
  lib.mkdir()
  (lib / 'evilmod2.py').write_text(EVIL.format(planted=str(planted)))
  monkeypatch.syspath_prepend(str(lib))
  other = _folder(finished_run, tmp_path / 'other', 'import evilmod2\n')
  with pytest.raises(config.ConfigError, match="would import module 'evilmod2'"):
    config.parse_recorded(str(other / 'config.gin'), trust_flag='--trust_it')
  assert not planted.exists()
  config.parse_recorded(str(other / 'config.gin'), trust=True)
  assert planted.exists()
  gin.clear_config()


def test_only_the_config_module_hands_text_to_gins_parser():
  """Every gin input goes through ailgin.config (parse for the user's files, parse_recorded for
  a run folder's), whose guards a direct call would skip."""
  root = os.path.join(config.REPO_ROOT, 'ailgin')
  callers = []
  for folder, _, names in os.walk(root):
    for name in names:
      path = os.path.join(folder, name)
      if name.endswith('.py') and path != os.path.join(root, 'config.py'):
        with open(path) as f:
          if re.search(r'\bparse_config(_file|_files_and_bindings)?\(', f.read()):
            callers.append(os.path.relpath(path, root))
  assert not callers


# 5. Write failures: one line naming the path and the cause; no partial file left behind.

def test_a_write_that_fails_leaves_no_temporary_and_a_stale_one_is_removed(tmp_path, monkeypatch):
  def full_disk(*_):
    raise OSError(28, 'No space left on device')
  monkeypatch.setattr(os, 'fsync', full_disk)
  with pytest.raises(OSError, match='No space left'):
    runio.atomic_write(str(tmp_path / 'x.json'), 'data')
  monkeypatch.undo()
  assert os.listdir(tmp_path) == []
  (tmp_path / 'policies').mkdir()
  for stale in (tmp_path / f'{runio.TMP_PREFIX}abc.tmp', tmp_path / 'policies' /
                f'{runio.TMP_PREFIX}d.tmp'):
    stale.write_text('partial')
  (tmp_path / 'mine.tmp').write_text('not ailgin\'s')
  assert runio.remove_stale_temporaries(str(tmp_path)) == 2
  assert sorted(os.listdir(tmp_path)) == ['mine.tmp', 'policies']


def test_a_file_size_limit_ends_the_run_in_one_line_naming_the_file(tmp_path):
  limited = ('import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); '
             'resource.setrlimit(resource.RLIMIT_FSIZE, (60000, 60000)); '  # Below a checkpoint.
             'os.execv(sys.executable, [sys.executable] + sys.argv[1:])')
  proc = subprocess.run(
      [sys.executable, '-c', limited, '-m', 'ailgin.commands.train', f'--workdir={tmp_path}',
       '--noprogress', *[f'--gin_files={f}' for f in FILES],
       *[f'--gin_bindings={b}' for b in TINY]],
      cwd=config.REPO_ROOT, capture_output=True, text=True)
  line = _one_line_error(proc)
  assert line.startswith('ailgin-train: OSError') and 'File too large' in line
  assert str(tmp_path) in line
  assert not [p for p in os.listdir(tmp_path) if p.endswith('.tmp')]


# 6. Demonstrations: shapes, flags and ranges checked before training.

def _demo_file(path, **changes):
  n = 5
  traj = {'observations': np.zeros((n, 4), np.float32), 'actions': np.zeros((n, 1), np.float32),
          'rewards': np.ones(n, np.float32), 'terminations': np.zeros(n, bool),
          'truncations': np.eye(n, dtype=bool)[-1],
          'next_observations': np.zeros((n, 4), np.float32)}
  traj.update(changes)
  demos.save(str(path), [traj], {'task': 'InvertedPendulum-v5'})
  return str(path)


@pytest.mark.parametrize('changes, message', [
    ({'next_observations': np.zeros((5, 1), np.float32)}, r'next_observations have shape \(5, 1\)'),
    ({'terminations': np.array([0, 0, 7.5, 0, 0])}, 'terminations must be booleans .* got 7.5'),
    ({'observations': np.full((5, 4), 1e39)}, "observations beyond float32's range"),
    ({'rewards': np.array(['a'] * 5, dtype='S1')}, 'rewards are of type'),
])
def test_bad_demonstration_fields_are_refused(tmp_path, changes, message):
  with pytest.raises(demos.DemonstrationError, match=message):
    demos.load(_demo_file(tmp_path / 'd.h5', **changes), 4, 1)


def test_demonstrations_that_keep_no_transition_are_refused():
  one_step = [{'observations': np.zeros((1, 4)), 'actions': np.zeros((1, 1)),
               'rewards': np.zeros(1), 'terminations': np.zeros(1, bool),
               'truncations': np.ones(1, bool), 'next_observations': np.zeros((1, 4))}] * 3
  def offsets(seed):  # As select draws them, one per trajectory.
    rng = np.random.default_rng(seed)
    return [int(rng.integers(0, 20)) for _ in range(3)]
  seed = next(s for s in range(100) if min(offsets(s)) > 0)  # No one-step trajectory keeps a row.
  rng = np.random.default_rng(seed)
  with pytest.raises(demos.DemonstrationError, match='No expert transition kept: 3 trajectories '
                     'of 3 steps in all, every 20th'):
    demos.select(one_step, rng, 3, 20)


# 7. Run settings.

@pytest.mark.parametrize('binding, message', [
    ('num_env_steps = -5', 'num_env_steps must be an integer >= 1, got -5'),
    ('eval_episodes = 0', 'eval_episodes must be an integer >= 1, got 0'),
    ('num_demonstrations = 0', 'num_demonstrations must be an integer >= 1'),
    ('subsampling = 0', 'subsampling must be an integer >= 1'),
    ('num_evaluations = 0', 'num_evaluations must be an integer >= 1'),
    ('bc_steps = -3', 'bc_steps must be an integer >= 0, got -3'),
    ('num_env_steps = 2.5', 'num_env_steps must be an integer >= 1, got 2.5'),
])
def test_run_settings_are_checked_before_the_run(binding, message):
  with pytest.raises(config.ConfigError, match=message):
    config.parse(FILES, [binding])


# 8. Analysis input.

def _results(tmp_path, **columns):
  df = pd.DataFrame({'run_id': ['a', 'b'], 'config_id': [0, 1], 'task': 'hopper', 'seed': 0,
                     'regularizer': ['gp', 'none'], 'avg': [0.5, 0.7], 'final': [0.6, 0.8],
                     'status': 'done', **columns})
  df.to_csv(tmp_path / 'r.csv', index=False)
  return str(tmp_path / 'r.csv')


@pytest.mark.parametrize('columns, message', [
    ({'avg': [float('inf'), 0.5]}, "column 'avg' holds inf .*: a score must be finite"),
    ({'final': [1e308, 0.5]}, "column 'final' holds 1e\\+308"),
    ({'avg': ['high', 0.5]}, "column 'avg' holds 'high' \\(row 0\\), not a number"),
    ({'run_id': ['a', 'a']}, r"run ids \['a'\] appear more than once"),
])
def test_bad_results_are_refused(tmp_path, columns, message):
  with pytest.raises(results.ResultsError, match=message):
    results.read_results(_results(tmp_path, **columns))


def test_unreadable_results_files_are_one_line(tmp_path):
  (tmp_path / 'empty.csv').write_text('')
  (tmp_path / 'bad.parquet').write_text('x')
  for name, kind in (('empty.csv', 'CSV'), ('bad.parquet', 'Parquet')):
    proc = _command(['ailgin.commands.analyze', f'--results={tmp_path / name}',
                     f'--out={tmp_path / "out"}'])
    assert f'is not a readable {kind} table' in _one_line_error(proc)


def test_json_records_hold_no_nan_literal(tmp_path):
  runio.write_json(str(tmp_path / 'r.json'), {'a': float('nan'), 'b': [np.float32('nan'), 1.0],
                                              'c': float('inf')})
  assert json.loads((tmp_path / 'r.json').read_text()) == {'a': None, 'b': [None, 1.0],
                                                           'c': 'inf'}
  assert 'NaN' not in (tmp_path / 'r.json').read_text()


# The guarantee: no console command shows a traceback without --verbose.

def test_an_unexpected_error_is_one_line_and_its_traceback_needs_verbose(capsys):
  def broken(argv):
    return {}['no such key']
  with pytest.raises(SystemExit) as exit_:
    cli.one_line_errors(broken, [], 'ailgin-x', verbose=False)
  assert str(exit_.value) == ("ailgin-x: KeyError: 'no such key' (--verbose shows the "
                              'traceback)')
  broken_io = lambda argv: open('/nonexistent/dir/f', encoding='utf-8')
  with pytest.raises(SystemExit) as exit_:
    cli.one_line_errors(broken_io, [], 'ailgin-x', verbose=False)
  assert str(exit_.value).startswith('ailgin-x: FileNotFoundError (/nonexistent/dir/f): No such')


def _bad_inputs(tmp):
  """(command module, arguments) of a bad input for every console command."""
  (tmp / 'cycle.gin').write_text("include 'cycle.gin'\n")
  (tmp / 'dup.toml').write_text('experiment = "main"\ntasks = ["hopper"]\nseeds = [1, 1]\n')
  (tmp / 'bad.h5').write_text('not hdf5')
  (tmp / 'dir.csv').mkdir()
  return {
      'train: a bad run setting': ('ailgin.commands.train', [
          f'--workdir={tmp / "a"}', '--gin_files=launch/quickstart.gin',
          '--gin_bindings=num_env_steps = -5']),
      'train: an include cycle': ('ailgin.commands.train', [
          f'--workdir={tmp / "b"}', f'--gin_files={tmp / "cycle.gin"}']),
      'train: a workdir that is a file': ('ailgin.commands.train', [
          f'--workdir={tmp / "bad.h5"}', '--gin_files=launch/quickstart.gin']),
      'sweep: repeated seeds': ('ailgin.commands.sweep', [
          f'--sweep={tmp / "dup.toml"}', f'--workdir={tmp / "s"}']),
      'sweep: a missing sweep file': ('ailgin.commands.sweep', [
          f'--sweep={tmp / "none.toml"}', f'--workdir={tmp / "s"}']),
      'analyze: a directory as results': ('ailgin.commands.analyze', [
          f'--results={tmp / "dir.csv"}', f'--out={tmp / "o"}']),
      'demos: a dataset that is not HDF5': ('ailgin.commands.demos', [
          f'--dataset={tmp / "bad.h5"}', '--task=InvertedPendulum-v5', '--score_episodes=2']),
      'demos: a policy that does not exist': ('ailgin.commands.demos', [
          '--policy=not_a_module_x:act', '--task=InvertedPendulum-v5', f'--out={tmp / "d.h5"}']),
      'choices: an unknown filter': ('ailgin.commands.choices', ['--filter=C99']),
  }


def test_every_console_command_turns_bad_input_into_one_line(tmp_path):
  for case, (module, args) in _bad_inputs(tmp_path).items():
    proc = _command([module, *args])
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode != 0 and 'Traceback' not in proc.stderr, (case, proc.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith('ailgin-'), (case, proc.stderr[-2000:])


# 9. Signals: SIGINT and SIGTERM are a clean stop, with a checkpoint a resume goes on from.

SIGNAL_RUN = TINY + ['num_env_steps = 1500', 'RunConfig.log_interval = 50',
                     'RunConfig.checkpoint_interval = 100000']  # No checkpoint but the stop's.


def _start(module, args):
  return subprocess.Popen([sys.executable, '-m', module, *args], cwd=config.REPO_ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _logged_past(proc, path, step, timeout=180):
  """Waits until the train rows at ``path`` reach past env step ``step`` (True), or the process
  ends first (False)."""
  deadline = time.time() + timeout
  while time.time() < deadline:
    if proc.poll() is not None:
      return False
    try:
      rows = [json.loads(line) for line in path.read_text().splitlines()]
    except (OSError, ValueError):  # Not written yet, or a row half written.
      rows = []
    if rows and rows[-1]['step'] > step:
      return True
    time.sleep(0.05)
  raise AssertionError(f'no train row past step {step} in {timeout} s')


def test_sigint_and_sigterm_stop_a_run_with_a_checkpoint_and_the_resume_is_bit_identical(
    tmp_path):
  run = tmp_path / 'run'
  args = [f'--workdir={run}', '--noprogress', *[f'--gin_files={f}' for f in FILES],
          *[f'--gin_bindings={b}' for b in SIGNAL_RUN]]
  step = 0
  for signum, code in [(signal.SIGINT, 130), (signal.SIGTERM, 143)]:
    proc = _start('ailgin.commands.train', args)
    assert _logged_past(proc, run / 'train.jsonl', step), proc.communicate()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert 'Traceback' not in err and 'Fatal Python error' not in err, err
    stopped = checkpoints.load_checkpoint(str(run))['state']['step']
    assert stopped > step
    step = stopped
    assert (f'ailgin-train: stopped by {signum.name} at env step {step}, its checkpoint written; '
            'the same command resumes it: ') in err.splitlines()[-1]
  proc = _start('ailgin.commands.train', args)
  _, err = proc.communicate(timeout=300)
  assert proc.returncode == 0, err
  full = tmp_path / 'full'
  train.run(str(full), 0, FILES, SIGNAL_RUN, progress=False)
  gin.clear_config()
  for name in ('train', 'eval'):
    assert (_drop_timing(metrics.MetricsWriter(str(run)).read(name))
            == _drop_timing(metrics.MetricsWriter(str(full)).read(name))), name
  assert (json.loads((run / train.RESULT).read_text())
          == json.loads((full / train.RESULT).read_text()))


def test_a_second_signal_stops_at_once_and_the_first_only_asks(monkeypatch, capsys):
  class Exited(Exception):
    pass

  def exit_(code):
    raise Exited(code)
  monkeypatch.setattr(os, '_exit', exit_)
  for name, value in (('_requested', None), ('_waiting', False)):  # As they are, at the end.
    monkeypatch.setattr(stopping, name, value)
  handlers = {s: signal.getsignal(s) for s in stopping.EXIT_CODES}
  try:
    stopping.install('ailgin-train')
    stopping.waiting(False)  # Before the loop (demonstrations, BC): nothing to save, so at once.
    with pytest.raises(Exited, match='143'):
      os.kill(os.getpid(), signal.SIGTERM)
    assert stopping.requested() is None
    stopping.waiting(True)
    os.kill(os.getpid(), signal.SIGINT)
    assert stopping.requested() == signal.SIGINT
    with pytest.raises(Exited, match='130'):
      os.kill(os.getpid(), signal.SIGINT)
  finally:
    for signum, handler in handlers.items():
      signal.signal(signum, handler)
  assert capsys.readouterr().err.splitlines() == [
      'ailgin-train: SIGTERM: stopping now (a run resumes from its last checkpoint).',
      f'ailgin-train: SIGINT: {stopping.LOOP_STOP}; send it again to stop at once.',
      'ailgin-train: SIGINT: stopping now (a run resumes from its last checkpoint).']


SIGNAL_SWEEP = '\n'.join([
    'num_env_steps = 3000', 'min_replay_size = 200', 'bc_steps = 10', 'eval_episodes = 2',
    'num_evaluations = 2', 'policy_layer_size = 16', 'critic_layer_size = 16',
    'gail_mlp_num_width = 16', 'batch_size = 32', 'samples_per_insert = 32',
    'grad_updates_per_batch = 4'])


def _signal_sweep(tmp_path, *flags):
  """A two-run sweep started as a command with ``flags``: the process and its run folders."""
  path = _raw_sweep(tmp_path / 's.toml', 'experiment = "main"\ntasks = ["quickstart"]\n'
                    'grid = ["gail_reward"]\n[values]\ngail_reward = ["airl", "log_d"]\n'
                    f'[bindings]\n{SIGNAL_SWEEP}\n')
  sweep_dir = tmp_path / 'sweep'
  proc = _start('ailgin.commands.sweep', [f'--sweep={path}', f'--workdir={sweep_dir}', *flags])
  return proc, sweep_dir, [sweep_dir / 'runs' / f'c00000{k}-quickstart-s0' for k in (0, 1)]


@pytest.mark.parametrize('backend', ['local', 'ray'])
def test_a_signal_stops_the_sweep_after_its_running_runs_checkpoint_and_starts_no_other(
    tmp_path, backend):
  if backend == 'ray':
    pytest.importorskip('ray')
  flags = ['--workers=1'] if backend == 'local' else ['--backend=ray', '--ray_cpus_per_run=1']
  proc, sweep_dir, (first, second) = _signal_sweep(tmp_path, *flags)
  assert _logged_past(proc, first / 'train.jsonl', 0), proc.communicate()
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err
  assert 'Traceback' not in err and 'stopped by SIGINT: the runs that were running' in err, err
  started = [r for r in (first, second) if (r / 'train.jsonl').exists()]
  assert first in started and (backend == 'ray' or second not in started)
  for run in started:  # Ray may have started both on a machine of two cores.
    assert checkpoints.load_checkpoint(str(run))['state']['step'] > 0, run
    assert 'exit code 130' in (run / 'log.txt').read_text(), run
  assert {r['run_id']: r['status'] for r in store.read_index(str(sweep_dir))} == {
      first.name: 'pending', second.name: 'pending'}


def test_a_second_signal_stops_the_sweep_and_its_runs_at_once(tmp_path):
  proc, sweep_dir, (first, _) = _signal_sweep(tmp_path, '--workers=1')
  assert _logged_past(proc, first / 'train.jsonl', 0), proc.communicate()
  proc.send_signal(signal.SIGINT)
  while 'send it again' not in proc.stderr.readline():
    assert proc.poll() is None, proc.communicate()
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=10)
  assert proc.returncode == 130 and 'stopping now' in err and 'Traceback' not in err, err
  deadline = time.time() + 10
  while runs_started_by(proc.pid) and time.time() < deadline:
    time.sleep(0.2)
  assert not runs_started_by(proc.pid)
  rows = store.read_index(str(sweep_dir))
  assert [r['status'] for r in rows] != ['done'] * 2

