"""The three demonstration sources give the same trajectories."""
import os

import gymnasium as gym
import h5py
import numpy as np
import pytest

from ailgin.tasks import demos


def _trajectories(rng, lengths, obs_dim=4, act_dim=1, terminal_last=(True, False)):
  out = []
  for n, term in zip(lengths, terminal_last):
    obs = rng.normal(size=(n + 1, obs_dim)).astype(np.float32)
    t = {'observations': obs[:-1], 'next_observations': obs[1:],
         'actions': rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
         'rewards': rng.normal(size=n).astype(np.float32),
         'terminations': np.zeros(n, bool), 'truncations': np.zeros(n, bool)}
    t['terminations'][-1], t['truncations'][-1] = term, not term
    out.append(t)
  return out


def _write_d4rl(path, trajs, with_next):
  cat = lambda k: np.concatenate([t[k] for t in trajs])
  with h5py.File(path, 'w') as f:
    for key in ('observations', 'actions', 'rewards'):
      f[key] = cat(key)
    f['terminals'], f['timeouts'] = cat('terminations'), cat('truncations')
    if with_next:
      f['next_observations'] = cat('next_observations')


def _assert_same(a, b):
  assert len(a) == len(b)
  for x, y in zip(a, b):
    for k in demos.FIELDS:
      np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def test_d4rl_file_with_next_observations(tmp_path):
  trajs = _trajectories(np.random.default_rng(0), [7, 5])
  _write_d4rl(tmp_path / 'd4rl.hdf5', trajs, with_next=True)
  demos.save(str(tmp_path / 'ailgin.h5'), trajs, {'task': 'X'})
  loaded, meta = demos.load(str(tmp_path / 'd4rl.hdf5'), obs_dim=4, action_dim=1)
  assert meta['source_format'] == 'd4rl'
  _assert_same(loaded, demos.load(str(tmp_path / 'ailgin.h5'))[0])


def test_d4rl_file_without_next_observations_drops_each_last_row(tmp_path):
  """As D4RL's v0 Adroit files: the next observation is the following row."""
  trajs = _trajectories(np.random.default_rng(1), [7, 5], terminal_last=(False, False))
  _write_d4rl(tmp_path / 'door-human-v0.hdf5', trajs, with_next=False)
  loaded, _ = demos.load(str(tmp_path / 'door-human-v0.hdf5'))
  assert [len(t['actions']) for t in loaded] == [6, 4]
  for got, src in zip(loaded, trajs):
    np.testing.assert_array_equal(got['next_observations'], src['observations'][1:])
    np.testing.assert_array_equal(got['actions'], src['actions'][:-1])
    assert got['truncations'][-1] and not got['terminations'].any()


def test_d4rl_file_without_next_observations_keeps_its_terminal_transitions(tmp_path):
  """A terminal last row stays, its next observation its own (C32 replaces it with the absorbing
  state); a row cut by a timeout has no next observation and goes."""
  trajs = _trajectories(np.random.default_rng(2), [7, 5], terminal_last=(True, False))
  _write_d4rl(tmp_path / 'goal.hdf5', trajs, with_next=False)
  loaded, _ = demos.load(str(tmp_path / 'goal.hdf5'))
  assert [len(t['actions']) for t in loaded] == [7, 4]
  terminal = loaded[0]
  np.testing.assert_array_equal(terminal['actions'], trajs[0]['actions'])
  np.testing.assert_array_equal(terminal['next_observations'][:-1], trajs[0]['observations'][1:])
  np.testing.assert_array_equal(terminal['next_observations'][-1], trajs[0]['observations'][-1])
  assert terminal['terminations'][-1] and not terminal['truncations'].any()
  assert loaded[1]['truncations'][-1] and not loaded[1]['terminations'].any()


def test_actions_of_d4rl_and_minari_data_are_mapped_into_the_unit_box(tmp_path):
  """The env's bounds [-2, 4] -> [-1, 1] with RescaleAction's inverse; an action outside the
  bounds is refused with the count; the ailgin format holds unit actions and is checked alone."""
  trajs = _trajectories(np.random.default_rng(3), [4, 3])
  trajs[0]['actions'][:, 0] = [-2.0, 1.0, 4.0, 0.0]
  trajs[1]['actions'][:, 0] = [2.5, -0.5, 3.0]
  _write_d4rl(tmp_path / 'd.hdf5', trajs, with_next=True)
  loaded, _ = demos.load(str(tmp_path / 'd.hdf5'), 4, 1, ([-2.0], [4.0]))
  np.testing.assert_allclose(loaded[0]['actions'][:, 0], [-1.0, 0.0, 1.0, -1 / 3], rtol=1e-6)
  np.testing.assert_allclose(loaded[1]['actions'][:, 0], [0.5, -0.5, 2 / 3], rtol=1e-6)
  with pytest.raises(demos.DemonstrationError, match=r"3 of 7 action values \(3 of 7 transitions"
                     r"\) lie outside the task's bounds \(low \[-1.0\], high \[2.5\]\)"):
    demos.load(str(tmp_path / 'd.hdf5'), 4, 1, ([-1.0], [2.5]))
  demos.save(str(tmp_path / 'a.h5'), trajs, {'task': 'X'})
  with pytest.raises(demos.DemonstrationError, match=r"4 of 7 action values .* lie outside "
                     r"\[-1, 1\] \(the policy's actions\)"):
    demos.load(str(tmp_path / 'a.h5'), 4, 1, ([-2.0], [4.0]))


def test_selection_warns_of_few_transitions_and_of_no_terminal_kept():
  trajs = _trajectories(np.random.default_rng(4), [30, 30])
  kept = demos.select(trajs, np.random.default_rng(0), 2, 20)
  assert len(kept['obs']) in (2, 3, 4) and not kept['terminal'].any()
  warnings = demos.selection_warnings(trajs, kept, 2, 20)
  assert warnings[0].startswith(f'{len(kept["obs"])} expert transitions kept (2 trajectories of 60 '
                                'steps in all, every 20th): fewer than 200')
  assert warnings[1].startswith('none of the 1 terminal transitions of the 2 trajectories is kept')
  every = demos.select(trajs, np.random.default_rng(0), 2, 1)
  assert demos.selection_warnings(trajs, every, 2, 1) == [warnings[0].replace(
      f'{len(kept["obs"])} expert', '60 expert').replace('every 20th', 'every 1th')]


def test_minari_dataset_matches_its_episodes(tmp_path, monkeypatch):
  minari = pytest.importorskip('minari')
  monkeypatch.setenv('MINARI_DATASETS_PATH', str(tmp_path))
  env = minari.DataCollector(gym.make('InvertedPendulum-v5'))
  rng = np.random.default_rng(0)
  recorded = []
  for i in range(3):
    obs, done, traj = env.reset(seed=i)[0], False, {k: [] for k in demos.FIELDS}
    while not done:
      a = rng.uniform(-3, 3, size=1).astype(np.float32)
      nxt, r, te, tr, _ = env.step(a)
      for k, v in zip(demos.FIELDS, (obs, a, r, te, tr, nxt)):
        traj[k].append(v)
      obs, done = nxt, te or tr
    recorded.append({k: np.asarray(v) for k, v in traj.items()})
  env.create_dataset(dataset_id='ailgin/pendulum-test-v0', algorithm_name='uniform')
  path = os.path.join(str(tmp_path), 'ailgin', 'pendulum-test-v0')
  loaded, meta = demos.load(path, obs_dim=4, action_dim=1)
  assert meta['dataset_id'] == 'ailgin/pendulum-test-v0' and len(loaded) == 3
  by_id, _ = demos.load('ailgin/pendulum-test-v0', 4, 1, ([-3.0], [3.0]))  # A local dataset's id.
  for got, want in zip(by_id, loaded):
    np.testing.assert_allclose(got['actions'], want['actions'] / 3.0, rtol=1e-6)
  with pytest.raises(demos.DemonstrationError, match="'ailgin/nothing-v0': neither a local "
                     'dataset'):
    demos.load('ailgin/nothing-v0')
  for got, want in zip(loaded, recorded):
    for k in ('observations', 'next_observations', 'rewards', 'terminations', 'truncations'):
      np.testing.assert_allclose(got[k], want[k], rtol=1e-6, err_msg=k)
    np.testing.assert_allclose(got['actions'], want['actions'], rtol=1e-6)


def test_unknown_hdf5_layout_names_what_is_missing(tmp_path):
  with h5py.File(tmp_path / 'x.h5', 'w') as f:
    f['observations'] = np.zeros((3, 2))
  with pytest.raises(demos.DemonstrationError, match="lacks \\['actions', 'rewards'"):
    demos.load(str(tmp_path / 'x.h5'))


DATA = os.path.join(os.path.dirname(__file__), '..', 'ailgin', 'data')
SHIPPED = os.path.join(DATA, 'demos')


@pytest.mark.parametrize('name', sorted(os.listdir(SHIPPED)))
def test_shipped_demonstrations_load_for_their_task_and_are_scored(name):
  from ailgin.run import evaluation  # pylint: disable=import-outside-toplevel
  from ailgin.tasks import envs
  task = name[:-len('.h5')]
  env = envs.make_env(task)
  trajectories, meta = demos.load(os.path.join(SHIPPED, name), env.observation_space.shape[0],
                                  env.action_space.shape[0])
  assert meta['task'] == task and meta['source'] == 'rl_expert' and len(trajectories) == 11
  np.testing.assert_allclose([t['rewards'].sum() for t in trajectories], meta['returns'],
                             rtol=1e-4)
  scores = evaluation.load_scores()[task]
  assert scores['episodes'] >= 50 and scores['expert'] > scores['random']


SHIPPED_EXPERTS = os.path.join(DATA, 'experts')


@pytest.mark.parametrize('name', sorted(n[:-len('.gin')] for n in os.listdir(SHIPPED_EXPERTS)
                                        if n.endswith('.gin')))
def test_shipped_expert_policies_load_and_act_on_their_task(name):
  """Each ailgin/data/experts/<task> pair loads (network from its gin, arrays without pickle),
  says how it was trained, and its mode policy acts in bounds on its task."""
  from ailgin.run import expert_policy  # pylint: disable=import-outside-toplevel
  from ailgin.tasks import envs
  prefix = os.path.join(SHIPPED_EXPERTS, name)
  task, policy_fn, _, _ = expert_policy.load(prefix)
  assert task == name
  assert expert_policy.metadata(prefix, 'expert_command').startswith('ailgin-expert ')
  assert expert_policy.metadata(prefix, 'expert_env_steps') > 0
  env = envs.make_env(task)
  obs, _ = env.reset(seed=0)
  action = policy_fn(obs[None].astype(np.float32))
  assert action.shape == (1, env.action_space.shape[0])
  assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)


def test_an_expert_is_found_by_its_path_from_anywhere_or_by_its_name(tmp_path, monkeypatch):
  """What --expert takes: a path (the working directory's first, then the package's, so that
  ailgin/data/experts/X works from any directory and from a wheel), or a shipped name."""
  from ailgin.run import expert_policy  # pylint: disable=import-outside-toplevel
  monkeypatch.chdir(tmp_path)
  hopper = os.path.normpath(os.path.join(SHIPPED_EXPERTS, 'Hopper-v5'))
  assert expert_policy.find('Hopper-v5') == hopper
  assert expert_policy.find('ailgin/data/experts/Hopper-v5') == hopper
  assert expert_policy.find('Hopper-v5.gin') == expert_policy.find('Hopper-v5.npz') == hopper
  assert expert_policy.shipped() == sorted(n[:-len('.npz')] for n in os.listdir(SHIPPED_EXPERTS)
                                           if n.endswith('.npz'))
  (tmp_path / 'Hopper-v5.npz').write_bytes(b'')  # Yours first.
  assert expert_policy.find('Hopper-v5') == 'Hopper-v5'
  with pytest.raises(demos.DemonstrationError, match=r"No expert policy 'Nope-v5.npz'.*the "
                     r'shipped ones: Ant-v5, HalfCheetah-v5, Hopper-v5, '):
    expert_policy.load('Nope-v5')


def test_a_dataset_is_scored_with_its_own_mean_return(tmp_path):
  """ailgin-demos --dataset: the expert score of a D4RL file is its trajectories' mean return."""
  import json  # pylint: disable=import-outside-toplevel
  import subprocess  # pylint: disable=import-outside-toplevel
  import sys  # pylint: disable=import-outside-toplevel
  from ailgin import config  # pylint: disable=import-outside-toplevel
  trajs = _trajectories(np.random.default_rng(0), [30, 20])
  _write_d4rl(tmp_path / 'ip-human.hdf5', trajs, with_next=True)
  out = subprocess.run(
      [sys.executable, '-m', 'ailgin.commands.demos', f'--dataset={tmp_path / "ip-human.hdf5"}',
       '--task=InvertedPendulum-v5', '--score_episodes=2'],
      cwd=config.REPO_ROOT, capture_output=True, text=True, check=True).stdout
  row = json.loads(out)['InvertedPendulum-v5/ip-human']
  returns = [t['rewards'].sum() for t in trajs]
  np.testing.assert_allclose(row['expert'], np.mean(returns), rtol=1e-5)
  assert row['expert_trajectories'] == 2 and row['random'] > 0  # IP pays 1 per step alive.


def test_adroit_datasets_have_score_rows_of_their_own():
  import gin  # pylint: disable=import-outside-toplevel
  from ailgin import config  # pylint: disable=import-outside-toplevel
  from ailgin.run import evaluation
  keys = {}
  for name in ('pen_expert', 'door_expert', 'door_human', 'hammer_expert', 'hammer_human'):
    config.parse([f'launch/{name}.gin'], [], finalize=False)
    keys[name] = gin.query_parameter('%score_key')
    gin.clear_config()
  assert len(set(keys.values())) == 5  # door-human and door-expert are normalized apart.
  scores = evaluation.load_scores()
  for key in keys.values():
    assert np.isfinite(scores[key]['random'])  # Computed on the v1 environment.
    assert evaluation.normalize(key, 100.0) is None  # No expert score until a file is scored.


def test_normalization_reads_the_row_of_the_score_key(monkeypatch, tmp_path):
  import json  # pylint: disable=import-outside-toplevel
  from ailgin.run import evaluation  # pylint: disable=import-outside-toplevel
  path = tmp_path / 'scores.json'
  path.write_text(json.dumps({'T/human': {'random': 0.0, 'expert': 100.0},
                              'T/expert': {'random': 0.0, 'expert': 400.0}}))
  monkeypatch.setattr(evaluation, 'SHIPPED_SCORES', str(path))
  monkeypatch.setenv('AILGIN_SCORES', str(tmp_path / 'mine' / 'scores.json'))
  assert evaluation.normalize('T/human', 200.0) == 2.0
  assert evaluation.normalize('T/expert', 200.0) == 0.5
  assert evaluation.normalize('T', 200.0) is None
  # The user's table is written, never the shipped one; its fields replace the shipped row's.
  shipped = path.read_text()
  written = evaluation.update_scores('T/human', {'expert': 50.0})
  assert written == str(tmp_path / 'mine' / 'scores.json') and path.read_text() == shipped
  assert evaluation.normalize('T/human', 200.0) == 4.0  # The shipped random 0, the user's 50.
  mine = json.loads((tmp_path / 'mine' / 'scores.json').read_text())
  assert mine == {'T/human': {'expert': 50.0}}


def test_a_shipped_expert_rolls_out_the_demonstrations_of_its_run(tmp_path):
  """ailgin-demos --policy_out ships an expert as arrays + gin; --expert rolls it out again."""
  import subprocess  # pylint: disable=import-outside-toplevel
  import sys  # pylint: disable=import-outside-toplevel
  from ailgin import config  # pylint: disable=import-outside-toplevel
  from ailgin.commands import train
  run = tmp_path / 'expert'
  train.run(str(run), 0, ['launch/expert_inverted_pendulum.gin', 'expert/sac.gin'],
            ['num_env_steps = 300', 'min_replay_size = 200', 'eval_episodes = 1',
             'num_evaluations = 1', 'policy_layer_size = 16', 'critic_layer_size = 16'],
            progress=False)
  common = [sys.executable, '-m', 'ailgin.commands.demos', '--num_trajectories=2',
            '--score_episodes=2']
  subprocess.run(common + [f'--expert_workdir={run}', f'--policy_out={tmp_path / "ip"}',
                           f'--out={tmp_path / "a.h5"}'], cwd=config.REPO_ROOT, check=True,
                 capture_output=True)
  with np.load(tmp_path / 'ip.npz', allow_pickle=False) as f:  # Arrays only.
    assert {'stats/mean', 'stats/std'} <= set(f) and any(k.startswith('params/') for k in f)
  assert "policy_layer_size = 16" in (tmp_path / 'ip.gin').read_text()
  subprocess.run(common + [f'--expert={tmp_path / "ip"}', f'--out={tmp_path / "b.h5"}'],
                 cwd=config.REPO_ROOT, check=True, capture_output=True)
  a, meta_a = demos.load(str(tmp_path / 'a.h5'))
  b, meta_b = demos.load(str(tmp_path / 'b.h5'))
  _assert_same(a, b)
  assert meta_b['expert_env_steps'] == meta_a['expert_env_steps'] == 300
  assert meta_b['expert_command'] == meta_a['expert_command']


@pytest.mark.parametrize('algorithm', ['sac', 'td3'])
def test_expert_runs_snapshot_each_evaluation_and_the_steadiest_is_rolled_out(tmp_path, algorithm):
  """An expert run (of either kind of policy, stochastic or deterministic) keeps one policy per
  evaluation; --pick_snapshot rolls out the candidate with the best mean - std over fresh
  episodes and records the table it chose from."""
  import json  # pylint: disable=import-outside-toplevel
  import subprocess  # pylint: disable=import-outside-toplevel
  import sys  # pylint: disable=import-outside-toplevel
  from ailgin import config  # pylint: disable=import-outside-toplevel
  from ailgin.commands import demos as make_demos, train
  from ailgin.run import expert_policy
  run = tmp_path / 'expert'
  train.run(str(run), 0, ['launch/expert_inverted_pendulum.gin', 'expert/sac.gin'],
            ['num_env_steps = 400', 'min_replay_size = 200', 'eval_episodes = 1',
             'num_evaluations = 2', 'policy_layer_size = 16', 'critic_layer_size = 16',
             f"direct_rl_algorithm = '{algorithm}'"], progress=False)
  prefixes = expert_policy.snapshots(str(run))
  assert f"direct_rl_algorithm = '{algorithm}'" in open(prefixes[0] + '.gin').read()
  assert [expert_policy.metadata(p, 'expert_env_steps') for p in prefixes] == [200, 400]
  evals = [json.loads(line)['return'] for line in (run / 'eval.jsonl').read_text().splitlines()]
  assert [expert_policy.metadata(p, 'eval_return') for p in prefixes] == evals
  subprocess.run([sys.executable, '-m', 'ailgin.commands.demos', '--num_trajectories=1',
                  '--score_episodes=3', f'--expert_workdir={run}', '--pick_snapshot',
                  f'--out={tmp_path / "d.h5"}'], cwd=config.REPO_ROOT, check=True,
                 capture_output=True)
  table = json.loads((run / 'policies' / 'selection.json').read_text())
  assert len(table['candidates']) == 2
  assert table['chosen'] == make_demos.steadiest(table['candidates'])['snapshot']
  _, meta = demos.load(str(tmp_path / 'd.h5'))
  assert meta['expert_policy'] == table['chosen']
  # The rule: mean - std, not the mean.
  rows = [{'snapshot': 'a', 'mean': 5000.0, 'std': 700.0},
          {'snapshot': 'b', 'mean': 4800.0, 'std': 100.0}]
  assert make_demos.steadiest(rows)['snapshot'] == 'b'
