import numpy as np
import jax.numpy as jnp
import pytest

from ailgin import absorbing, normalization
from ailgin.run import replay
from ailgin.tasks import demos
from helpers import transition


def test_absorbing_state_replaces_terminal_transitions():
  obs = np.array([[1.0, 2.0], [3.0, 4.0]])
  nxt = np.array([[3.0, 4.0], [5.0, 6.0]])
  act = np.array([[0.5], [-0.5]])
  out = absorbing.process(obs, act, nxt, [False, True], explicit_absorbing_state=True)
  np.testing.assert_array_equal(out['obs'], [[1, 2, 0], [3, 4, 0], [0, 0, 1]])
  np.testing.assert_array_equal(out['next_obs'], [[3, 4, 0], [0, 0, 1], [0, 0, 1]])
  np.testing.assert_array_equal(out['action'], [[0.5], [-0.5], [0.0]])
  np.testing.assert_array_equal(out['terminal'], [0, 0, 0])


def test_without_absorbing_state_terminals_stay_terminal():
  out = absorbing.process(np.ones((2, 2)), np.ones((2, 1)), np.ones((2, 2)), [False, True], False)
  np.testing.assert_array_equal(out['terminal'], [0, 1])
  np.testing.assert_array_equal(out['obs'][:, -1], [0, 0])
  assert len(out['obs']) == 2


def test_truncation_is_not_termination():
  # A time-limit end is passed as terminal=False: no absorbing transition is added.
  out = absorbing.process(np.ones((1, 2)), np.ones((1, 1)), np.ones((1, 2)), [False], True)
  assert len(out['obs']) == 1 and out['next_obs'][0, -1] == 0


def test_normalization_uses_max_of_std_and_1e_3():
  stats = {'mean': jnp.array([1.0, 0.0]), 'std': jnp.array([2.0, 1e-5])}
  x = jnp.array([[3.0, 1e-3, 0.0]])
  np.testing.assert_allclose(normalization.normalize(stats, x), [[1.0, 1.0, 0.0]], rtol=1e-6)


def test_coordinates_constant_in_the_demonstrations_are_named():
  """Under fixed normalization a coordinate with no variance in the demonstrations (Ant-v5's
  contact forces) is scaled by 1 / 1e-3; the run says so, naming it."""
  demo = np.random.default_rng(0).normal(size=(50, 4))
  demo[:, 1] = 0.0
  demo[:, 3] = 2.0 + 1e-5 * demo[:, 0]
  warning = normalization.constant_coordinates_warning(normalization.stats_of(demo))
  assert warning.startswith('2 of 4 observation coordinates (1, 3) have a standard deviation '
                            'below 0.001') and 'multiplied by 1000' in warning
  assert normalization.constant_coordinates_warning(normalization.stats_of(demo[:, ::2])) is None


def test_running_stats_equal_batch_statistics():
  data = np.random.default_rng(0).normal(3.0, 2.0, size=(1000, 3))
  running = normalization.RunningStats(3)
  for chunk in np.array_split(data, 7):
    running.update(chunk)
  np.testing.assert_allclose(running.stats()['mean'], data.mean(0), rtol=1e-5)
  np.testing.assert_allclose(running.stats()['std'], data.std(0), rtol=1e-5)


def test_fifo_replay_windows():
  buf = replay.FifoReplay(5, obs_dim=1, action_dim=1)
  x = np.arange(8, dtype=np.float32)
  buf.add(transition(x[:, None], x[:, None], reward=x))  # Keeps 3..7.
  assert len(buf) == 5
  rng = np.random.default_rng(0)
  assert set(buf.sample(rng, (200,), window=5).reward) == {3, 4, 5, 6, 7}
  assert set(buf.sample(rng, (200,), window=2).reward) == {6, 7}
  state = buf.state_dict()
  other = replay.FifoReplay(5, obs_dim=1, action_dim=1)
  other.load_state_dict(state)
  np.testing.assert_array_equal(other.sample(np.random.default_rng(1), (50,), 5).obs,
                                buf.sample(np.random.default_rng(1), (50,), 5).obs)


def _traj(n, obs_dim=2, terminal=False):
  t = {'observations': np.arange(n * obs_dim, dtype=np.float32).reshape(n, obs_dim),
       'actions': np.zeros((n, 1), np.float32), 'rewards': np.ones(n, np.float32),
       'terminations': np.zeros(n, bool), 'truncations': np.zeros(n, bool)}
  t['next_observations'] = t['observations'] + 1
  t['terminations'][-1] = terminal
  t['truncations'][-1] = not terminal
  return t


def test_demonstrations_round_trip_and_subsampling(tmp_path):
  path = str(tmp_path / 'd.h5')
  demos.save(path, [_traj(45), _traj(30)],
             {'task': 'X', 'source': 'rl_expert', 'returns': [45, 30]})
  trajs, meta = demos.load(path, obs_dim=2, action_dim=1)
  np.testing.assert_array_equal(trajs[0]['observations'], _traj(45)['observations'])
  assert meta['task'] == 'X'
  kept = demos.select(trajs, np.random.default_rng(0), num_demonstrations=2, subsampling=20)
  rng = np.random.default_rng(0)
  o1, o2 = rng.integers(0, 20), rng.integers(0, 20)
  expected = len(range(o1, 45, 20)) + len(range(o2, 30, 20))
  assert len(kept['obs']) == expected
  np.testing.assert_array_equal(kept['obs'][0], _traj(45)['observations'][o1])


def test_bad_demonstration_files_fail_clearly(tmp_path):
  with pytest.raises(demos.DemonstrationError, match='does not exist. Bind `demonstrations`'):
    demos.load(str(tmp_path / 'missing.h5'))
  bad = tmp_path / 'bad.h5'
  bad.write_bytes(b'not hdf5')
  with pytest.raises(demos.DemonstrationError, match='not a readable HDF5'):
    demos.load(str(bad))
  path = str(tmp_path / 'd.h5')
  demos.save(path, [_traj(10)], {'task': 'X'})
  with pytest.raises(demos.DemonstrationError, match='observations have size 2, the task has 4'):
    demos.load(path, obs_dim=4)
  t = _traj(10)
  t['actions'][3] = np.nan
  demos.save(path, [t], {'task': 'X'})
  with pytest.raises(demos.DemonstrationError, match='non-finite actions'):
    demos.load(path)
  demos.save(path, [], {'task': 'X'})
  with pytest.raises(demos.DemonstrationError, match='no trajectories'):
    demos.load(path)


@pytest.mark.parametrize('length', [45, 40, 41])
def test_subsampling_keeps_a_terminal_transition_as_often_as_any_other(length):
  """Every 20th transition from the trajectory's offset, the terminal one included only where it
  lies on the grid: over the 20 offsets the kept transitions hold the trajectory's terminations
  at its own rate, 1 per ``length`` steps (kept whatever the offset, it would be 20 per
  ``length`` + 19), and the absorbing state follows each kept terminal transition."""
  offsets, kept_steps, kept_terminals = set(), 0, 0
  for seed in range(200):
    offset = int(np.random.default_rng(seed).integers(0, 20))
    trajs = [_traj(length, terminal=True), _traj(length, terminal=False)]
    kept = demos.select(trajs, np.random.default_rng(seed), num_demonstrations=1)
    grid = list(range(offset, length, 20))
    np.testing.assert_array_equal(kept['obs'], trajs[0]['observations'][grid])
    assert kept['terminal'].sum() == (grid[-1] == length - 1)
    if kept['terminal'].any():
      processed = absorbing.process(kept['obs'], kept['action'], kept['next_obs'],
                                    kept['terminal'], True)
      np.testing.assert_array_equal(processed['next_obs'][-2:], [absorbing.absorbing_obs(2)] * 2)
      np.testing.assert_array_equal(processed['obs'][-1], absorbing.absorbing_obs(2))
    if offset not in offsets:
      offsets.add(offset)
      kept_steps += len(kept['obs'])
      kept_terminals += int(kept['terminal'].sum())
    # A truncated trajectory keeps its grid alone.
    kept = demos.select(trajs[1:], np.random.default_rng(seed), num_demonstrations=1)
    assert len(kept['obs']) == len(grid) and not kept['terminal'].any()
  assert offsets == set(range(20))
  assert (kept_steps, kept_terminals) == (length, 1)
