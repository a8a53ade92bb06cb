import csv
import dataclasses
import glob
import importlib
import io
import json
import os
import re
import subprocess
import sys

import gin
import jax.numpy as jnp
import numpy as np
import pytest

from ailgin import config, registry
from ailgin.study import claims, sweeps
from ailgin.commands import choices as choices_cli
from ailgin.discriminator import learner as discriminator, rewards
from ailgin.rl import d4pg, networks, ppo, sac, td3

REPO = config.REPO_ROOT
NAMES = ('num_policy_layers policy_layer_size num_critic_layers critic_layer_size activation '
         'discount batch_size direct_rl_algorithm ppo_unroll_length ppo_num_epochs '
         'ppo_num_minibatches ppo_clipping_epsilon ppo_entropy_cost ppo_learning_rate '
         'ppo_gae_lambda sac_target_entropy_per_dimension sac_learning_rate sac_tau '
         'td3_policy_learning_rate td3_critic_learning_rate rl_sigma td3_gradient_clipping '
         'num_atoms vmax n_step d4pg_learning_rate samples_per_insert max_replay_size '
         'eval_behavior_policy_type gail_reward gail_max_reward_magnitude explicit_absorbing_state '
         'expert_replay pretrain_with_bc gail_input gail_mlp_num_layers gail_mlp_num_width '
         'gail_mlp_activation gail_discriminator_module subtract_logp '
         'gail_mlp_last_layer_init_scale gail_discriminator_learning_rate gail_max_replay_size '
         'discriminator_to_rl_updates_ratio regularizer gp_target gp_coef mixup_alpha '
         'pugail_positive_class_prior pugail_beta dropout_hidden_rate dropout_input_rate '
         'reg_weight_decay reg_entropy_coef obs_normalization grad_updates_per_batch').split()


def test_registry_has_the_56_canonical_names_in_order():
  assert [c.name for c in registry.CHOICES] == NAMES
  assert [c.cnum for c in registry.CHOICES] == list(range(1, 57))


def test_categorical_options_and_infinity():
  opts = {c.name: c.options for c in registry.CHOICES if c.options}
  assert opts['direct_rl_algorithm'] == ('sac', 'td3', 'd4pg', 'ppo')
  assert opts['gail_reward'] == ('neg_log_one_minus_d', 'airl', 'log_d', 'fairl')
  assert opts['gail_input'] == ('s', 'sa', 'ss', 'sas')
  assert opts['obs_normalization'] == ('none', 'fixed', 'online')
  assert {c.cnum for c in registry.CHOICES if c.allows_inf} == {22, 31, 33, 50}


def test_the_registry_options_are_the_registered_parts():
  """C8, C30 and C45 list exactly the learners, rewards and regularizers that exist, each
  learner's entry names its classes, and each regularizer's row names functions that exist."""
  from ailgin import rl  # pylint: disable=import-outside-toplevel
  from ailgin.discriminator import regularizers  # pylint: disable=import-outside-toplevel
  by = registry.BY_NAME
  assert by['direct_rl_algorithm'].options == ('sac', 'td3', 'd4pg', 'ppo') == tuple(rl.LEARNERS)
  assert by['gail_reward'].options == tuple(rewards.REWARDS)
  assert by['regularizer'].options == tuple(regularizers.REGULARIZERS)
  for name in rl.LEARNERS:
    config_cls, learner_cls = rl.get(name)
    assert dataclasses.is_dataclass(config_cls) and callable(learner_cls.update), name
  for name, row in regularizers.REGULARIZERS.items():
    assert callable(getattr(regularizers, row.loss)), name
    assert callable(getattr(regularizers, row.optimizer)), name


def test_a_new_learner_or_regularizer_needs_no_second_edit(monkeypatch):
  """One catalog entry of a learner (off-policy, deterministic) and one row of a regularizer are
  all the registry needs: C8 and C45 offer them, C27/C28/C33/C56 apply to the learner and C40
  does not, C42 has its default under the regularizer."""
  from ailgin import discriminator as discriminator_pkg  # pylint: disable=import-outside-toplevel
  from ailgin import rl  # pylint: disable=import-outside-toplevel
  monkeypatch.setitem(rl.LEARNERS, 'mine', rl.Learner('my_rl', 'Mine', 'MineLearner',
                                                      on_policy=False, stochastic=False))
  monkeypatch.setitem(discriminator_pkg.REGULARIZERS, 'my_reg',
                      discriminator_pkg.Regularizer(2e-5, spectral_norm=True, dropout=True))
  try:
    fresh = importlib.reload(registry)
    by = fresh.BY_NAME
    assert 'mine' in by['direct_rl_algorithm'].options and 'my_reg' in by['regularizer'].options
    for name in ('samples_per_insert', 'max_replay_size', 'expert_replay',
                 'grad_updates_per_batch'):
      assert 'mine' in by[name].condition[1], name
    assert 'mine' not in by['subtract_logp'].condition[1]
    assert by['gail_discriminator_learning_rate'].conditional_default(
        {'regularizer': 'my_reg'}) == 2e-5
  finally:
    monkeypatch.undo()
    importlib.reload(registry)
  assert 'mine' not in registry.BY_NAME['direct_rl_algorithm'].options


def test_sweep_values_follow_the_appendix():
  v = lambda name, e: registry.BY_NAME[name].sweep_values(e)
  assert registry.BY_NAME['batch_size'].values['wide']['ppo'] == [64, 128, 256]
  assert registry.BY_NAME['batch_size'].values['wide']['sac'] == [256]
  assert v('batch_size', 'wide') == [64, 128, 256]
  assert v('batch_size', 'main') == [256]
  assert v('grad_updates_per_batch', 'tradeoffs') == [1, 2, 4, 8, 16, 32, 64]
  assert 'fairl' in v('gail_reward', 'wide') and 'fairl' not in v('gail_reward', 'main')
  assert v('obs_normalization', 'main') == ['fixed', 'none', 'online']
  assert v('obs_normalization', 'tradeoffs') == ['fixed', 'none']
  assert v('gail_max_reward_magnitude', 'wide')[-1] == float('inf')
  assert v('gail_max_reward_magnitude', 'main') is None
  assert v('expert_replay', 'wide') is None
  assert v('ppo_num_epochs', 'main') is None and v('ppo_num_epochs', 'wide') == [2, 5, 10, 20]
  assert v('direct_rl_algorithm', 'main') == ['d4pg', 'sac', 'td3']
  assert v('discount', 'wide') == [0.9, 0.97, 0.99, 0.997]
  assert v('subtract_logp', 'main') is None


def test_best_values_are_the_defaults():
  d = {c.name: c.default for c in registry.CHOICES}
  assert (d['discount'], d['sac_tau'], d['gail_reward'], d['regularizer'],
          d['grad_updates_per_batch'], d['gail_mlp_num_width'],
          d['eval_behavior_policy_type']) == (
              0.97, 0.01, 'airl', 'spectral_norm', 8, 64, 'mode')
  assert d['gail_discriminator_learning_rate'] is None  # Per regularizer (App. D).


def _non_default(c):
  candidates = list(c.options or [])
  for e in registry.EXPERIMENTS:
    candidates += c.sweep_values(e) or []
  candidates += {bool: [True, False], int: [3], float: [16.0, 0.5]}.get(c.type, [])
  return next(x for x in candidates if x != c.default and x != float('inf'))


def _bindings(values):
  return [f'{name} = {config.gin_literal(v)}' for name, v in values.items()]


def _consumers(tmp_path):
  """Objects built by gin, keyed by configurable name."""
  from ailgin.run import experiment  # pylint: disable=import-outside-toplevel
  cfg = experiment.Experiment(workdir=str(tmp_path), seed=0, progress=False).config
  return {'NetworkSpec': networks.NetworkSpec(), 'SAC': sac.SAC(), 'TD3': td3.TD3(),
          'D4PG': d4pg.D4PG(), 'PPO': ppo.PPO(),
          'Discriminator': discriminator.Discriminator(), 'RunConfig': cfg.run,
          'ReplayConfig': cfg.replay, 'ImitationConfig': cfg.imitation}


def test_every_binding_reaches_its_consumer(tmp_path):
  values = {c.name: _non_default(c) for c in registry.CHOICES}
  values['direct_rl_algorithm'] = 'sac'  # The only learner of this version; checked below.
  values['obs_normalization'] = 'fixed'
  values['gail_discriminator_learning_rate'] = 1e-4
  resolved = config.parse(['env/inverted_pendulum.gin'],
                          _bindings(values) + ['eval_episodes = 1', 'num_env_steps = 100',
                                               'min_replay_size = 10'],
                          finalize=False)
  objects = _consumers(tmp_path)
  for c in registry.CHOICES:
    assert resolved[c.name] == values[c.name], c.name
    for target in c.gin:
      cls, param = target.split('.')
      if cls in objects:
        got = getattr(objects[cls], param)
        assert got == values[c.name] or float(got) == float(values[c.name]), (c.name, got)
      else:
        assert cls == 'make_reward_fn'  # Checked by test_reward_bindings_reach_make_reward_fn.


def test_reward_bindings_reach_make_reward_fn():
  config.parse([], ["gail_reward = 'fairl'", 'gail_max_reward_magnitude = 1.0',
                    "obs_normalization = 'none'"], finalize=False)
  fn = rewards.make_reward_fn()
  np.testing.assert_allclose(fn(jnp.array([-1.0, 2.0])), [0.36787944, -1.0], rtol=1e-6)



@pytest.mark.parametrize('binding,new', [('Experiment.num_env_steps = 10', 'RunConfig'),
                                         ('Experiment.batch_size = 64', 'ReplayConfig'),
                                         ('Experiment.expert_replay = 1.0', 'ImitationConfig')])
def test_a_binding_of_experiment_fails_naming_its_new_place(binding, new):
  name = binding.split('.')[1].split(' ')[0]
  with pytest.raises(config.ConfigError, match=rf'Experiment\.{name} is no longer a binding; it '
                     rf'is now {new}\.{name} \(or the macro {name}\)'):
    config.parse(['env/hopper.gin'], [binding], finalize=False)


def test_the_run_configs_are_frozen_and_bound_by_gin():
  from ailgin.run import configs  # pylint: disable=import-outside-toplevel
  config.parse(['env/hopper.gin'], ['discount = 0.99', 'RunConfig.log_interval = 7',
                                    'batch_size = 64'], finalize=False)
  cfg = configs.Config.from_gin()
  assert (cfg.run.discount, cfg.run.log_interval, cfg.replay.batch_size) == (0.99, 7, 64)
  with pytest.raises(dataclasses.FrozenInstanceError):
    cfg.run.discount = 0.9  # type: ignore[misc]


def test_underlying_gin_parameter_works_and_later_bindings_win():
  resolved = config.parse([], ['sac_learning_rate = 1e-3', 'SAC.learning_rate = 1e-4'],
                          finalize=False)
  assert sac.SAC().learning_rate == 1e-4 and resolved['sac_learning_rate'] == 1e-4


def test_unknown_choice_suggests_the_closest():
  with pytest.raises(config.ConfigError, match="Did you mean 'sac_learning_rate'"):
    config.parse([], ['sac_learning_rat = 1e-3'], finalize=False)


def test_unknown_gin_parameter_is_an_error():
  with pytest.raises(config.ConfigError, match='learning_rat'):
    config.parse([], ['SAC.learning_rat = 1e-3'], finalize=False)


@pytest.mark.parametrize('binding,match', [
    ("regularizer = 'gpp'", "C45 regularizer got 'gpp'. Did you mean 'gp'"),
    ("gail_reward = 'gail'", 'Allowed:'),
    ('batch_size = 0.5', 'C7 batch_size must be a positive integer'),
    ("sac_tau = 'fast'", 'C18 sac_tau must be a number'),
    ('explicit_absorbing_state = 1', 'must be True or False'),
    ("sac_learning_rate = 'inf'", 'C17 sac_learning_rate must be a number'),
])
def test_bad_values_name_the_choice_and_what_is_allowed(binding, match):
  with pytest.raises(config.ConfigError, match=match):
    config.parse([], [binding], finalize=False)


def test_infinity_is_legal_where_the_paper_allows_it():
  resolved = config.parse([], ["pugail_beta = 'inf'", 'gail_max_reward_magnitude = 1e999'],
                          finalize=False)
  assert resolved['pugail_beta'] == float('inf') == resolved['gail_max_reward_magnitude']


def test_subtract_logp_is_refused_for_deterministic_policies():
  with pytest.raises(config.ConfigError, match='subtract_logp=True needs a stochastic policy'):
    config.parse([], ["direct_rl_algorithm = 'td3'", 'subtract_logp = True'], finalize=False)


def test_missing_gin_file():
  with pytest.raises(config.ConfigError, match="Gin file 'nope.gin' does not exist"):
    config.parse(['nope.gin'], [])


def test_inactive_sub_choice_is_allowed_and_recorded():
  resolved = config.parse([], ["regularizer = 'none'", 'gp_coef = 10.0'], finalize=False)
  rec = registry.record(resolved)
  assert rec['C47'] == {'name': 'gp_coef', 'value': 10.0, 'active': False}
  assert rec['C45']['active'] and rec['C42']['value'] == 1e-6


def test_every_gin_and_launch_file_parses():
  files = sorted(glob.glob(os.path.join(REPO, 'gin', '**', '*.gin'), recursive=True) +
                 glob.glob(os.path.join(REPO, 'launch', '*.gin')))
  assert len(files) > 10
  assert not os.path.exists(os.path.join(REPO, 'gin', '__init__.py'))
  for path in files:
    config.parse([path], [], finalize=False)
    gin.clear_config()


def test_listing_json(capsys):
  data = choices_cli.rows()
  assert len(data) == 56
  row = next(r for r in data if r['name'] == 'pugail_beta')
  assert set(row) >= {'cnum', 'name', 'gin', 'type', 'default', 'condition', 'values',
                      'description'}
  assert row['default'] == 'inf' and row['values']['main'] == [0.0, 0.7, 'inf']
  assert json.loads(choices_cli.render(data, 'json', None))[0]['cnum'] == 1
  assert [r['cnum'] for r in choices_cli.rows(['C45', 'gp_'])] == [45, 46, 47]


@pytest.mark.parametrize('args', [[], ['--experiment=main'],
                                  ['--experiment=tradeoffs', '--gin_files=quickstart']])
def test_the_listing_fits_100_columns_and_says_what_each_choice_is(args):
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.choices'] + args,
                       capture_output=True, text=True, check=True, cwd=REPO).stdout
  assert max(len(line) for line in out.splitlines()) <= 100
  words = ' '.join(out.split())
  for c in choices_cli.rows():  # Each description whole, wrapped; each name (cut where long).
    assert ' '.join(c['description'].split()) in words, c['name']
    assert f"C{c['cnum']} " in out and c['name'][:29] in out
  rows = list(csv.DictReader(io.StringIO(choices_cli.render(choices_cli.rows(), 'csv', 'main'))))
  assert len(rows) == 56 and rows[44]['name'] == 'regularizer' and rows[44]['C'] == 'C45'
  assert rows[44]['main'].startswith('{gp, ') and rows[44]['description']


def test_listing_command_runs():
  out = subprocess.run([sys.executable, '-m', 'ailgin.commands.choices', '--format=markdown',
                        '--experiment=tradeoffs', '--filter=C56',
                        "--gin_bindings=grad_updates_per_batch = 16"],
                       capture_output=True, text=True, check=True, cwd=REPO).stdout
  assert '| C56 | grad_updates_per_batch |' in out and '| 16 | yes |' in out


@pytest.mark.parametrize('module,shown,hidden', [
    ('ailgin.commands.train', ['--workdir', '--gin_files', '--seed'], ['--out']),
    ('ailgin.commands.choices', ['--experiment', '--gin_files'], ['--workdir']),
    ('ailgin.commands.demos', ['--expert_workdir', '--out'], ['--gin_files']),
    ('ailgin.commands.sweep', ['--dry_run', '--backend', '--workdir'], ['--gin_files']),
    ('ailgin.commands.analyze', ['--results', '--out', '--best_variant'],
     ['--gin_files', '--seed'])])
def test_entry_points_import_and_document_their_flags(module, shown, hidden):
  out = subprocess.run([sys.executable, '-c', f'import sys; sys.argv = ["{module}", "--help"]; '
                        f'import {module} as m; m.console_main()'],
                       capture_output=True, text=True, cwd=REPO)
  flags_shown = {line.split(':')[0].strip().replace('--[no]', '--')
                 for line in out.stdout.splitlines() if line.startswith('  --')}
  assert set(shown) <= flags_shown and not set(hidden) & flags_shown, out.stdout + out.stderr


def test_console_commands_live_in_one_package_named_after_them():
  import configparser  # pylint: disable=import-outside-toplevel
  cfg = configparser.ConfigParser()
  cfg.read(os.path.join(REPO, 'setup.cfg'))
  scripts = dict(line.split(' = ') for line in
                 cfg['options.entry_points']['console_scripts'].strip().splitlines())
  for command, target in scripts.items():
    module = target.split(':')[0]
    assert module.startswith('ailgin.commands.'), (command, target)
    # ailgin-expert is ailgin-train with the expert fragment.
    assert command.split('-')[1] in (module.rsplit('.', 1)[1], 'expert'), (command, target)


def test_all_entry_points_import_together():
  # absl flags are process-global: two modules defining one flag would fail here.
  for name in ('analyze', 'choices', 'demos', 'sweep', 'train'):
    importlib.import_module(f'ailgin.commands.{name}')


def test_an_include_resolves_beside_the_including_file_first_and_a_cycle_is_refused(
    tmp_path, monkeypatch):
  """A user's launch file anywhere includes its own fragment by a relative name (found beside
  it, before gin/ and launch/, whose rl/sac.gin it shadows here) and the shipped ones."""
  (tmp_path / 'rl').mkdir()
  (tmp_path / 'rl' / 'sac.gin').write_text('sac_learning_rate = 0.001\n')
  (tmp_path / 'mine.gin').write_text("include 'quickstart.gin'\ninclude 'rl/sac.gin'\n")
  monkeypatch.chdir('/')
  choices = config.parse([str(tmp_path / 'mine.gin')], finalize=False)
  assert choices['sac_learning_rate'] == 0.001 and choices['regularizer'] == 'spectral_norm'
  gin.clear_config()
  (tmp_path / 'a.gin').write_text("include 'b.gin'\n")
  (tmp_path / 'b.gin').write_text("discount = 0.99\ninclude 'a.gin'\n")
  with pytest.raises(config.ConfigError, match=r'Gin include cycle: a.gin -> b.gin -> a.gin\.'):
    config.parse([str(tmp_path / 'a.gin')], finalize=False)


def test_a_gin_import_that_fails_is_one_line(tmp_path):
  (tmp_path / 'imp.gin').write_text('import not_a_module_anywhere_x\n')
  with pytest.raises(config.ConfigError, match="A gin import failed: No module named "
                     "'not_a_module_anywhere_x'"):
    config.parse([str(tmp_path / 'imp.gin')], finalize=False)


def test_gin_sweep_and_claims_files_are_found_from_any_directory(tmp_path, monkeypatch):
  """The working directory first, then the shipped gin/ and launch/ (config.CONFIG_ROOT), with
  or without the suffix: what an installed wheel resolves from anywhere (.ci/wheel installs one
  and runs from a temporary directory)."""
  monkeypatch.chdir(tmp_path)
  launch = os.path.join(config.CONFIG_ROOT, 'launch')
  assert config.find_gin_file('hopper') == os.path.join(launch, 'hopper.gin')
  assert config.find_gin_file('launch/hopper.gin') == os.path.join(launch, 'hopper.gin')
  assert config.find_gin_file('rl/sac') == os.path.join(config.CONFIG_ROOT, 'gin', 'rl', 'sac.gin')
  assert sweeps.load('sweeps/main_gym').path == os.path.join(launch, 'sweeps', 'main_gym.toml')
  assert claims.load('claims/main_gym').claims
  (tmp_path / 'hopper.gin').write_text("include 'launch/hopper.gin'\n")
  assert config.find_gin_file('hopper') == str(tmp_path / 'hopper.gin')  # Yours first.
  with pytest.raises(config.ConfigError, match="Gin file 'nope' does not exist"):
    config.find_gin_file('nope')
  with pytest.raises(sweeps.SweepError, match="Sweep file 'nope.toml' does not exist"):
    sweeps.load('nope.toml')


COMMANDS = ('train', 'choices', 'demos', 'render', 'sweep', 'analyze')


@pytest.mark.parametrize('command', COMMANDS)
def test_every_command_prints_its_version_and_its_help_is_no_error(command):
  """--version prints the one version; --help shows the command's own text and exits 0."""
  import ailgin  # pylint: disable=import-outside-toplevel
  module = f'ailgin.commands.{command}'
  proc = subprocess.run([sys.executable, '-m', module, '--version'],
                        capture_output=True, text=True, check=True, cwd=config.REPO_ROOT)
  assert proc.stdout.strip() == f'ailgin-{command} {ailgin.__version__}'
  proc = subprocess.run([sys.executable, '-X', 'importtime', '-m', module, '--help'],
                        capture_output=True, text=True, cwd=config.REPO_ROOT)
  assert proc.returncode == 0, proc.stderr
  # The help answers at once: the training and analysis stacks load after the flags are parsed.
  heavy = {'jax', 'pandas', 'matplotlib', 'mujoco', 'ray'}
  assert not heavy & set(re.findall(r'^import time:.*\|\s+(\w+)$', proc.stderr, re.M))
  assert f'ailgin-{command}' in proc.stdout and "Print ailgin's version" in proc.stdout
  if command == 'demos':  # Named without importing its module (JAX).
    from ailgin.run import evaluation  # pylint: disable=import-outside-toplevel
    assert f'${evaluation.SCORES_ENV},' in proc.stdout
  if command == 'train':  # The flag a checkpoint's refusal names.
    from ailgin.run import checkpoints  # pylint: disable=import-outside-toplevel
    assert f'--[no]{checkpoints.TRUST_FLAG[2:]}:' in proc.stdout
