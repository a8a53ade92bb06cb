import collections
import glob
import os

import gin
import pytest

from ailgin import config, registry
from ailgin.study import runner, sweeps

SWEEPS = sorted(glob.glob(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', '*.toml')))


def _draws(name, n):
  sweep = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', f'{name}.toml'))
  return sweep, [sweeps.sample(sweep, k) for k in range(n)]


def test_sampling_is_deterministic_per_config():
  sweep, draws = _draws('main', 20)
  assert [sweeps.sample(sweep, k) for k in range(20)] == draws
  assert draws[0] != draws[1]


def test_marginals_are_uniform_over_the_experiment_sets():
  _, draws = _draws('main', 6000)
  for name in ('direct_rl_algorithm', 'regularizer', 'gail_mlp_num_width', 'obs_normalization'):
    values = registry.BY_NAME[name].sweep_values('main')
    counts = collections.Counter(d[name] for d in draws)
    assert set(counts) == set(values), name
    for v in values:
      assert abs(counts[v] / len(draws) - 1 / len(values)) < 0.025, (name, v)


def test_sub_choices_only_where_their_parent_is_active():
  _, draws = _draws('main', 3000)
  for d in draws:
    assert ('sac_learning_rate' in d) == (d['direct_rl_algorithm'] == 'sac')
    assert ('rl_sigma' in d) == (d['direct_rl_algorithm'] in ('td3', 'd4pg'))
    assert ('num_atoms' in d) == (d['direct_rl_algorithm'] == 'd4pg')
    assert ('gp_coef' in d) == ('gp_target' in d) == (d['regularizer'] == 'gp')
    assert ('mixup_alpha' in d) == (d['regularizer'] == 'mixup')
    assert 'ppo_num_epochs' not in d and 'subtract_logp' not in d
  gp = [d['gp_coef'] for d in draws if 'gp_coef' in d]
  assert set(gp) == {0.1, 1.0, 10.0}


def test_per_parent_value_sets():
  _, draws = _draws('wide', 3000)
  by_algo = collections.defaultdict(set)
  for d in draws:
    by_algo[d['direct_rl_algorithm']].add(d['batch_size'])
    assert ('subtract_logp' in d) == (d['direct_rl_algorithm'] in ('sac', 'ppo'))
  assert by_algo['ppo'] == {64, 128, 256}
  assert by_algo['sac'] == by_algo['td3'] == by_algo['d4pg'] == {256}


def test_overridden_value_sets_and_fixed_bindings():
  sweep, draws = _draws('expert_replay', 500)
  assert {d['expert_replay'] for d in draws if 'expert_replay' in d} == {1.0, 4.0, 16.0, 64.0,
                                                                         256.0, float('inf')}
  smoke, _ = _draws('smoke', 1)
  assert smoke.bindings['num_env_steps'] == 400 and 'max_replay_size' not in smoke.value_sets


def test_regularizer_grid_enumerates_every_combination_once():
  sweep, draws = _draws('regularizers', 144)
  assert sweep.num_configs == 8 * 6 * 3 and len(sweep.seeds) == 30
  combos = {tuple(d.values()) for d in draws}
  assert len(combos) == 144 and all(len(d) == 3 for d in draws)
  assert draws[0] == {'regularizer': 'gp', 'gail_discriminator_learning_rate': 1e-06,
                      'obs_normalization': 'fixed'}
  assert draws[1]['obs_normalization'] == 'none'  # The last grid choice varies fastest.
  assert {d['regularizer'] for d in draws} == set(registry.BY_NAME['regularizer'].options)


def test_the_index_records_the_defaults_that_depend_on_a_swept_choice():
  """Sweeping C45 alone, each configuration records the C42 learning rate App. D gives it, so
  ailgin-analyze --best_variant=regularizer:gail_discriminator_learning_rate has its column."""
  sweep = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps',
                                  'regularizers_hopper.toml'))
  records = {sweeps.recorded(sweep, k)['regularizer']: sweeps.recorded(sweep, k)
             for k in range(sweep.num_configs)}
  assert len(records) == 8
  assert records['gp']['gail_discriminator_learning_rate'] == 3e-5
  assert records['pugail']['gail_discriminator_learning_rate'] == 1e-6
  # Where the learning rate is swept or bound, the record is what the sweep says.
  sweep, draws = _draws('regularizers', 2)
  assert sweeps.recorded(sweep, 0) == draws[0]
  follow = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps',
                                    'regularizers_hopper_none_lr.toml'))
  assert sweeps.recorded(follow, 0) == {'regularizer': 'none',
                                        'gail_discriminator_learning_rate': 3e-5}


def test_grid_errors(tmp_path):
  bad = tmp_path / 'grid.toml'
  bad.write_text('experiment = "main"\ntasks = ["quickstart"]\ngrid = ["discount"]\n'
                 'num_configs = 3\n')
  with pytest.raises(sweeps.SweepError, match='the grid has 2 combinations, num_configs says 3'):
    sweeps.load(str(bad))
  bad.write_text('experiment = "wide"\ntasks = ["quickstart"]\ngrid = ["batch_size"]\n')
  with pytest.raises(sweeps.SweepError, match=r"grid choices \['batch_size'\] need one value"):
    sweeps.load(str(bad))


@pytest.mark.parametrize('path', SWEEPS, ids=os.path.basename)
def test_every_sweep_loads_and_its_points_parse_as_gin(path):
  sweep = sweeps.load(path)
  assert sweep.tasks and sweep.num_configs >= 1
  for i, (k, task, seed, files, bindings) in enumerate(sweeps.runs(sweep)):
    if i >= 12:
      break
    choices = config.parse(files, bindings, finalize=False)
    sampled = sweeps.sample(sweep, k)
    for name, value in sampled.items():
      assert choices[name] == value
    gin.clear_config()


def test_bad_sweep_files(tmp_path):
  bad = tmp_path / 'bad.toml'
  bad.write_text('experiment = "huge"\n')
  with pytest.raises(sweeps.SweepError, match='experiment must be one of'):
    sweeps.load(str(bad))
  bad.write_text('experiment = "main"\ntasks = ["quickstart"]\n[values]\nsac_lr = [1.0]\n')
  with pytest.raises(sweeps.SweepError, match="unknown choices \\['sac_lr'\\]"):
    sweeps.load(str(bad))
  with pytest.raises(sweeps.SweepError, match='does not exist'):
    sweeps.load(str(tmp_path / 'none.toml'))


def test_a_task_may_be_a_launch_file_beside_the_sweep_file(tmp_path):
  """Its label (run id, task column) is the file's name; two files of one name are refused."""
  (tmp_path / 'tasks').mkdir()
  (tmp_path / 'tasks' / 'mine.gin').write_text("include 'quickstart.gin'\n")
  (tmp_path / 'extra.gin').write_text('discount = 0.99\n')
  path = tmp_path / 's.toml'
  path.write_text('experiment = "main"\ntasks = ["tasks/mine.gin", "hopper"]\n'
                  'gin_files = ["extra.gin"]\ngrid = ["discount"]\n')
  sweep = sweeps.load(str(path))
  assert sweep.tasks == ('mine', 'hopper')
  (k, task, seed, files, _), (_, task2, _, files2, _) = list(sweeps.runs(sweep))[:2]
  assert (task, task2) == ('mine', 'hopper')
  assert files == [str(tmp_path / 'tasks' / 'mine.gin'), str(tmp_path / 'extra.gin')]
  assert files2[0] == os.path.join(config.REPO_ROOT, 'launch', 'hopper.gin')
  assert runner.run_id(k, task, seed) == 'c000000-mine-s0'
  (tmp_path / 'hopper.gin').write_text("include 'quickstart.gin'\n")
  path.write_text('experiment = "main"\ntasks = ["hopper.gin", "hopper"]\n')
  with pytest.raises(sweeps.SweepError, match="two tasks are labelled 'hopper'"):
    sweeps.load(str(path))


def test_a_configs_table_reruns_chosen_configurations_of_another_sweep():
  """[configs] keeps, per task, only the listed configuration ids, each the same draw as in the
  sweep it reruns (main_gym_500k.toml reruns main_gym.toml's at 500k env steps)."""
  short = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', 'main_gym.toml'))
  long = sweeps.load(os.path.join(config.REPO_ROOT, 'launch', 'sweeps', 'main_gym_500k.toml'))
  runs = list(sweeps.runs(long))
  assert len(runs) == 12 and {(k, task) for k, task, *_ in runs} == {
      (k, task) for task, ids in long.configs.items() for k in ids}
  for k, task, _, _, bindings in runs:
    assert sweeps.sample(long, k) == sweeps.sample(short, k), (k, task)
    assert 'num_env_steps = 500000' in bindings


@pytest.mark.parametrize('table,message', [
    ('hopper = [1]', r'\[configs\] must list the configuration ids of every task'),
    ('hopper = [1]\nant = [2, 2]', r'\[configs\] ant must be a list of distinct'),
    ('hopper = [1]\nant = [5]', r'in 0-4 \(num_configs = 5\), got \[5\]'),
])
def test_a_bad_configs_table_is_one_line(tmp_path, table, message):
  path = tmp_path / 's.toml'
  path.write_text(f'experiment = "main"\ntasks = ["hopper", "ant"]\nnum_configs = 5\n'
                  f'[configs]\n{table}\n')
  with pytest.raises(sweeps.SweepError, match=message):
    sweeps.load(str(path))
