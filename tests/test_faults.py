"""Bad input and faults: each ends in one clear line, nothing is lost, no input runs code.

Each test names the case of issue 36 it covers: non-finite env output, the sweep index,
checkpoint contents, gin code, write failures, demonstrations, run settings, analysis input, and
the guarantee that a console command never shows a traceback without --verbose.
"""
import json
import os
import re
import shutil
import subprocess
import sys

import gin
import numpy as np
import pandas as pd
import pytest

from ailgin import config
from ailgin.commands import cli, train
from ailgin.run import checkpoints, runio
from ailgin.study import results, runner, store, sweeps
from ailgin.tasks import demos, envs
from test_train import FILES, TINY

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


def _command(args, cwd=None, **kwargs):
  return subprocess.run([sys.executable, '-m', *args], cwd=cwd or config.REPO_ROOT,
                        capture_output=True, text=True, **kwargs)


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
  runner.run_sweep(sweep, str(tmp_path / 'dir'), dry_run=True)
  assert len(capsys.readouterr().out.splitlines()) == 2 and not (tmp_path / 'dir').exists()
  runner.record(sweep, str(tmp_path / 'dir'))
  before = (tmp_path / 'dir' / store.INDEX).read_bytes()
  runner.run_sweep(sweep, str(tmp_path / 'dir'), dry_run=True)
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
  its checksum recomputed unless ``keep_checksum``."""
  shutil.copytree(src, dst)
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
