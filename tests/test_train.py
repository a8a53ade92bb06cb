import json
import os
import shutil
import subprocess
import sys

import gin
import jax
import numpy as np
import pytest

from ailgin import config, registry
from ailgin.commands import train
from ailgin.run import checkpoints, experiment, expert_policy, metrics, offpolicy, runio
from helpers import undocumented_metrics

TINY = ['num_env_steps = 600', 'min_replay_size = 200', 'bc_steps = 10', 'eval_episodes = 2',
        'num_evaluations = 2', 'policy_layer_size = 16', 'critic_layer_size = 16',
        'gail_mlp_num_width = 16', 'batch_size = 32', 'samples_per_insert = 32',
        'grad_updates_per_batch = 4', 'RunConfig.checkpoint_interval = 100',
        'RunConfig.log_interval = 100']
FILES = ['launch/quickstart.gin']
# What shows an AIL failure coming (an agent paid for falling), in every train row once training
# has started.
FAILURE_SIGNS = {'mean_episode_length', 'mean_episode_return', 'reward_ordinary',
                 'reward_absorbing', 'disc_expert_logit', 'disc_policy_logit', 'rl_updates',
                 'discriminator_updates'}


def _drop_timing(rows):
  return [{k: v for k, v in r.items() if k != 'steps_per_sec'} for r in rows]


def test_entry_point_writes_the_run_record(tmp_path):
  workdir = tmp_path / 'run'
  cmd = [sys.executable, '-m', 'ailgin.commands.train', f'--workdir={workdir}', '--seed=3',
         '--noprogress', '--gin_files=launch/quickstart.gin'] + [
             f'--gin_bindings={b}' for b in TINY]
  subprocess.run(cmd, check=True, cwd=config.REPO_ROOT, capture_output=True)
  names = set(os.listdir(workdir))
  assert {'command.txt', 'config.gin', 'operative_config.gin', 'choices.json', 'train.jsonl',
          'train.csv', 'eval.jsonl', 'eval.csv', 'tb', checkpoints.CHECKPOINT,
          'result.json'} <= names
  assert any(f.startswith('events.out.tfevents') for f in os.listdir(workdir / 'tb'))
  choices = json.loads((workdir / 'choices.json').read_text())
  assert len(choices) == 56 and choices['C37'] == {'name': 'gail_mlp_num_width', 'value': 16,
                                                    'active': True}
  assert choices['C17']['active'] and not choices['C47']['active']
  result = json.loads((workdir / 'result.json').read_text())
  assert len(result['evals']) == 2 and result['normalized_avg'] is not None
  evals = (workdir / 'eval.csv').read_text().splitlines()
  assert evals[0].startswith('step,eval_index,return') and len(evals) == 3
  train_rows = [json.loads(line) for line in (workdir / 'train.jsonl').read_text().splitlines()]
  assert {'disc_loss', 'disc_accuracy', 'critic_loss', 'policy_loss',
          'steps_per_sec'} <= set(train_rows[-1])
  assert FAILURE_SIGNS <= set(train_rows[-1])
  assert any(r['mean_episode_length'] for r in train_rows)
  assert not undocumented_metrics(workdir)  # docs/metrics.md defines every name logged.
  # Re-launching from the saved operative config alone reproduces every choice.
  resolved = config.parse([str(workdir / 'operative_config.gin')], [], finalize=False)
  assert runio.jsonable(registry.record(resolved)) == choices


def test_bad_configuration_fails_before_training(tmp_path):
  cmd = [sys.executable, '-m', 'ailgin.commands.train', f'--workdir={tmp_path}',
         '--gin_files=launch/quickstart.gin', "--gin_bindings=regularizer='l2'"]
  out = subprocess.run(cmd, cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and "C45 regularizer got 'l2'" in out.stderr
  assert not os.path.exists(tmp_path / 'train.jsonl')


def test_an_unknown_task_is_one_line_without_a_traceback(tmp_path):
  cmd = [sys.executable, '-m', 'ailgin.commands.train', f'--workdir={tmp_path}',
         '--gin_files=launch/quickstart.gin', "--gin_bindings=task='Hoper-v5'"]
  out = subprocess.run(cmd, cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and 'Traceback' not in out.stderr
  assert out.stderr.strip().splitlines()[-1].startswith(
      "ailgin-train: configuration error: Unknown task 'Hoper-v5'. Did you mean 'Hopper-v5'?")


class _Killed(Exception):
  pass


def _killed_run(workdir, monkeypatch, module, name, calls, tiny=TINY):
  """Runs the quickstart into ``workdir`` until the ``calls``-th call of ``module.name`` raises
  _Killed, as a run killed mid-way (after checkpoints, before its end)."""
  original = getattr(module, name)
  count = []

  def dying(*args):
    count.append(1)
    if len(count) == calls:
      raise _Killed()
    return original(*args)

  monkeypatch.setattr(module, name, dying)
  with pytest.raises(_Killed):
    train.run(str(workdir), 0, FILES, tiny, progress=False)
  monkeypatch.setattr(module, name, original)
  gin.clear_config()


def test_resumed_run_ends_with_the_same_metrics(tmp_path, monkeypatch):
  full = tmp_path / 'full'
  train.run(str(full), 0, FILES, TINY, progress=False)
  gin.clear_config()

  resumed = tmp_path / 'resumed'
  _killed_run(resumed, monkeypatch, offpolicy, 'update', 60)
  killed_at = checkpoints.load_checkpoint(str(resumed))['state']['step']
  assert 0 < killed_at < 600
  train.run(str(resumed), 0, FILES, TINY, progress=False)

  writer_full, writer_res = metrics.MetricsWriter(str(full)), metrics.MetricsWriter(str(resumed))
  for name in ('train', 'eval'):
    assert _drop_timing(writer_res.read(name)) == _drop_timing(writer_full.read(name)), name
  result = lambda run: json.loads((run / 'result.json').read_text())
  assert result(full) == result(resumed)


def test_same_seed_same_result(tmp_path):
  a = train.run(str(tmp_path / 'a'), 5, FILES, TINY, progress=False)
  gin.clear_config()
  b = train.run(str(tmp_path / 'b'), 5, FILES, TINY, progress=False)
  assert a == b


def test_a_workdir_of_another_run_is_refused_before_its_record_is_rewritten(tmp_path):
  """A command with another gin config or another seed than the workdir's checkpoint is refused,
  and the record of the run there stays that run's. A checkpoint written before checkpoints kept
  their seed resumes."""
  run = tmp_path / 'run'
  scores = train.run(str(run), 3, FILES, TINY, progress=False)
  names = ('command.txt', 'config.gin', 'choices.json', 'result.json', checkpoints.CHECKPOINT)
  record = {name: (run / name).read_bytes() for name in names}
  gin.clear_config()
  with pytest.raises(config.ConfigError, match='another gin config'):
    train.run(str(run), 3, FILES, TINY + ['bc_steps = 11'], progress=False)
  gin.clear_config()
  with pytest.raises(config.ConfigError, match=r'seed 3, not of seed 4; .*--seed=3'):
    train.run(str(run), 4, FILES, TINY, progress=False)
  assert {name: (run / name).read_bytes() for name in names} == record
  arrays = dict(np.load(run / checkpoints.CHECKPOINT))
  meta = json.loads(arrays.pop('__meta__').tobytes())
  del meta['tree']['__dict__']['seed'], meta['checksum']
  checkpoints._write(str(run), meta, arrays)  # pylint: disable=protected-access
  (run / 'result.json').unlink()  # Unfinished: it resumes from that checkpoint.
  gin.clear_config()
  assert train.run(str(run), 3, FILES, TINY, progress=False) == scores


def test_a_finished_run_is_left_as_it_is_unless_overwritten(tmp_path):
  run = tmp_path / 'run'
  command = [sys.executable, '-m', 'ailgin.commands.train', f'--workdir={run}', '--noprogress',
             '--gin_files=launch/quickstart.gin'] + [f'--gin_bindings={b}' for b in TINY]
  subprocess.run(command, check=True, capture_output=True, cwd=config.REPO_ROOT)
  files = {p: p.read_bytes() for p in run.rglob('*') if p.is_file()}
  again = subprocess.run(command, capture_output=True, text=True, cwd=config.REPO_ROOT)
  final = json.loads((run / 'result.json').read_text())['normalized_final']
  assert again.returncode == 0, again.stderr
  assert again.stdout.strip() == (f'{run} already finished (normalized final {final:.2f}; '
                                  '--overwrite to train again)')
  assert {p: p.read_bytes() for p in run.rglob('*') if p.is_file()} == files
  (run / 'result.json').write_text('{"normalized_final": 7.0}')  # Trained again: rewritten.
  over = subprocess.run(command + ['--overwrite'], capture_output=True, text=True,
                        cwd=config.REPO_ROOT)
  assert over.returncode == 0 and over.stdout.startswith('done: '), over.stderr
  assert json.loads((run / 'result.json').read_text())['normalized_final'] == final


def test_non_finite_loss_stops_the_run_and_keeps_the_checkpoint(tmp_path, monkeypatch):
  original = offpolicy.BatchSampler.update_batches
  calls = []

  def poisoned(self, n, discriminator_steps):
    calls.append(1)
    batches = original(self, n, discriminator_steps)
    if len(calls) > 20:  # A NaN observation makes every loss non-finite.
      batches.rl.obs[:] = np.nan
    return batches

  monkeypatch.setattr(offpolicy.BatchSampler, 'update_batches', poisoned)
  with pytest.raises(metrics.NonFiniteLossError, match='Non-finite .*critic_loss.* at env step'):
    train.run(str(tmp_path), 0, FILES, TINY, progress=False)
  ckpt = checkpoints.load_checkpoint(str(tmp_path))
  assert ckpt is not None and 200 < ckpt['state']['step'] < 600
  assert all(np.isfinite(x).all() for x in ckpt['state']['rl'])  # The learner state's leaves.


PPO_BINDINGS = ["direct_rl_algorithm = 'ppo'", 'batch_size = 8', 'ppo_unroll_length = 8',
                'ppo_num_minibatches = 4', 'ppo_num_epochs = 2', 'subtract_logp = True']
PPO_TINY = ([b for b in TINY if not b.startswith(('batch_size', 'samples_per_insert'))]
            + PPO_BINDINGS)


def test_ppo_run_resumes_with_the_same_metrics(tmp_path, monkeypatch):
  from ailgin.run import onpolicy  # pylint: disable=import-outside-toplevel
  full = tmp_path / 'full'
  scores = train.run(str(full), 0, FILES, PPO_TINY, progress=False)
  # Iterations of 64 env steps end it at 640, past its 600; run again, it reopens and ends.
  assert checkpoints.load_checkpoint(str(full))['state']['step'] == 640
  gin.clear_config()
  assert train.run(str(full), 0, FILES, PPO_TINY, progress=False) == scores
  gin.clear_config()
  resumed = tmp_path / 'resumed'
  _killed_run(resumed, monkeypatch, onpolicy, 'iteration', 7, PPO_TINY)
  assert 0 < checkpoints.load_checkpoint(str(resumed))['state']['step'] < 600
  train.run(str(resumed), 0, FILES, PPO_TINY, progress=False)
  for name in ('train', 'eval'):
    assert (_drop_timing(metrics.MetricsWriter(str(resumed)).read(name))
            == _drop_timing(metrics.MetricsWriter(str(full)).read(name))), name
  rows = metrics.MetricsWriter(str(full)).read('train')
  assert {'disc_loss', 'policy_loss', 'value_loss', 'entropy'} | FAILURE_SIGNS <= set(rows[-1])
  # Iterations of 8 x 8 env steps, each with 2 epochs x 4 minibatches (C44 = 1).
  assert rows[-1]['rl_updates'] == rows[-1]['step'] // 64 * 8 == rows[-1]['discriminator_updates']


POINTMASS = 'pointmass:pointmass/PointMass-v0'  # examples/pointmass/pointmass.py


def _pointmass_demonstrations(path, num=12):
  """The example's scripted expert, rolled out into an ailgin file (unit actions)."""
  from ailgin.commands import demos as demos_command  # pylint: disable=import-outside-toplevel
  from ailgin.tasks import demos, envs  # pylint: disable=import-outside-toplevel
  import pointmass  # pylint: disable=import-outside-toplevel
  env = envs.make_env(POINTMASS)
  policy = lambda obs: np.stack([env.to_unit(pointmass.expert(o)) for o in obs])
  trajs = [demos_command.rollout(env, policy, seed) for seed in range(num)]
  demos.save(str(path), trajs, {'task': POINTMASS})
  return [float(t['rewards'].sum()) for t in trajs]


def test_a_users_env_without_a_simulator_state_trains_checkpoints_resumes_and_is_scored(
    tmp_path, monkeypatch, capfd):
  """PPO on the example's point mass, whose state no checkpoint can read: a run killed mid-way
  resumes (each env's interrupted episode starts again, said in the log) and ends; the task's
  first run scored it into the user's table: the random policy's return and the mean return of
  the demonstration file."""
  from ailgin.run import evaluation, onpolicy  # pylint: disable=import-outside-toplevel
  monkeypatch.syspath_prepend(os.path.join(config.REPO_ROOT, 'examples', 'pointmass'))
  monkeypatch.setenv('AILGIN_SCORES', str(tmp_path / 'scores.json'))
  returns = _pointmass_demonstrations(tmp_path / 'pm.h5')
  bindings = PPO_TINY + [f"task = '{POINTMASS}'", f"demonstrations = '{tmp_path / 'pm.h5'}'",
                         "obs_normalization = 'none'", 'subsampling = 1']
  run = tmp_path / 'run'
  _killed_run(run, monkeypatch, onpolicy, 'iteration', 7, bindings)
  assert checkpoints.load_checkpoint(str(run))['state']['envs']['sims'] == [None] * 8
  row = json.loads((tmp_path / 'scores.json').read_text())['pointmass/PointMass-v0']
  assert row['expert'] == pytest.approx(np.mean(returns)) and row['expert_trajectories'] == 12
  assert row['random'] < row['expert'] and row['episodes'] == experiment.SCORE_EPISODES
  capfd.readouterr()
  scores = train.run(str(run), 0, FILES, bindings, progress=False)
  err = capfd.readouterr().err
  assert err.count('has no simulator state to restore') == 8 and 'ailgin: scored' not in err
  assert scores['normalized_final'] == pytest.approx(evaluation.normalize(
      'pointmass/PointMass-v0', scores['final']))
  assert json.loads((run / 'imports.json').read_text())['modules']['pointmass'].endswith(
      os.path.join('examples', 'pointmass', 'pointmass.py'))


@pytest.mark.parametrize('algo', ['td3', 'd4pg'])
def test_deterministic_learners_run_end_to_end(tmp_path, algo):
  scores = train.run(str(tmp_path), 0, FILES, TINY + [f"direct_rl_algorithm = '{algo}'",
                                                      'expert_replay = 3.0', 'n_step = 3'],
                     progress=False)
  assert len(scores['evals']) == 2
  choices = json.loads((tmp_path / 'choices.json').read_text())
  assert choices['C8']['value'] == algo and not choices['C17']['active']
  assert choices['C25']['active'] == (algo == 'd4pg') and choices['C33']['active']
  assert not undocumented_metrics(tmp_path)


def test_ppo_discriminator_takes_c44_steps_per_rl_gradient_step(tmp_path):
  # One iteration: 8 fragments of 8 steps; 2 epochs x 4 minibatches = 8 RL gradient steps.
  bindings = PPO_TINY + ['num_env_steps = 64', 'discriminator_to_rl_updates_ratio = 3']
  train.run(str(tmp_path), 0, FILES, bindings, progress=False)
  disc = checkpoints.load_checkpoint(str(tmp_path))['state']['disc']  # Its leaves: the optimizer's
  counts = [int(x) for x in disc if np.ndim(x) == 0]  # step count is the only scalar.
  assert counts and set(counts) == {3 * 2 * 4}
  assert not undocumented_metrics(tmp_path)


def _task_launch_files_with_shipped_demonstrations():
  """launch/<task>.gin files whose demonstrations ship in ailgin/data/demos."""
  found = []
  for path in sorted(os.listdir(os.path.join(config.REPO_ROOT, 'launch'))):
    if not path.endswith('.gin') or path.startswith(('expert_', 'rl_')):
      continue
    config.parse([f'launch/{path}'], [], finalize=False)
    demonstrations = gin.query_parameter('%demonstrations')
    gin.clear_config()
    if demonstrations and os.path.exists(os.path.join(config.REPO_ROOT, demonstrations)):
      found.append(f'launch/{path}')
  return found


SHIPPED_LAUNCH = _task_launch_files_with_shipped_demonstrations()


def test_the_shipped_tasks_have_launch_files():
  tasks = {'hopper', 'half_cheetah', 'walker2d', 'ant', 'humanoid', 'quickstart'}
  assert {f'launch/{t}.gin' for t in tasks} <= set(SHIPPED_LAUNCH)


@pytest.mark.parametrize('launch', SHIPPED_LAUNCH)
def test_task_launch_files_run_out_of_the_box(tmp_path, launch):
  scores = train.run(str(tmp_path), 0, [launch], TINY, progress=False)
  assert len(scores['evals']) == 2 and np.isfinite(scores['normalized_avg'])


def test_logged_update_counts_follow_the_replay_ratio(tmp_path):
  """C27 = 1,024, C7 = 64, C56 = 1: 16 RL updates per env step past the warm-up, C44 = 2
  discriminator updates per RL update."""
  bindings = TINY + ['samples_per_insert = 1024', 'batch_size = 64', 'grad_updates_per_batch = 1',
                     'discriminator_to_rl_updates_ratio = 2', 'explicit_absorbing_state = False',
                     'num_env_steps = 260', 'RunConfig.log_interval = 20']
  train.run(str(tmp_path), 0, FILES, bindings, progress=False)
  rows = metrics.MetricsWriter(str(tmp_path)).read('train')
  assert rows[-1]['step'] == 260
  for row in rows:  # The replay reaches min_replay_size = 200 at env step 200.
    past_warmup = max(0, row['step'] - 199)
    assert row['rl_updates'] == 16 * past_warmup, row['step']
    assert row['discriminator_updates'] == 32 * past_warmup, row['step']


def _experiment(tmp_path, bindings):
  config.parse(FILES, TINY + bindings)
  return experiment.Experiment(workdir=str(tmp_path), seed=0, progress=False)


@pytest.mark.parametrize('algo', ['sac', 'td3', 'd4pg', 'ppo'])
def test_after_bc_every_copy_of_the_policy_is_the_pretrained_policy(tmp_path, algo):
  extra = PPO_BINDINGS if algo == 'ppo' else [f"direct_rl_algorithm = '{algo}'"]
  exp = _experiment(tmp_path, extra + ['bc_steps = 50'])
  state = exp.fresh_state().rl
  initial = exp.rl.init(jax.random.split(jax.random.PRNGKey(0), 3)[1])
  copies = [f for f in vars(state) if f.endswith('policy_params')]
  assert len(copies) == (2 if algo in ('td3', 'd4pg') else 1)  # SAC, PPO: no target policy.
  for name in copies:
    jax.tree.map(np.testing.assert_array_equal, getattr(state, name), state.policy_params)
  moved = jax.tree.leaves(jax.tree.map(lambda a, b: np.abs(a - b).max(), state.policy_params,
                                       initial.policy_params))
  assert max(moved) > 0  # BC did change the policy.


def test_bc_and_the_first_acting_steps_see_the_same_online_normalization(tmp_path):
  from ailgin import absorbing  # pylint: disable=import-outside-toplevel
  exp = _experiment(tmp_path, ["obs_normalization = 'online'", 'bc_steps = 200'])
  state = exp.fresh_state()
  obs = jax.numpy.asarray(absorbing.add_flag(exp.demo_obs[:20]))
  act = lambda: np.asarray(exp.agent.act(state.rl.policy_params, exp.stats(), obs,
                                         jax.random.PRNGKey(0), 'mode'))
  after_bc = act()
  # Training starts: the first observation joins the online statistics.
  offpolicy.reset(exp.env, exp.seed, state, exp.normalizer)
  np.testing.assert_allclose(act(), after_bc, atol=0.02)


def test_a_checkpoint_runs_no_code_and_a_bad_one_fails_clearly(tmp_path):
  """Checkpoints are arrays and JSON: a pickle planted in their place is refused unread, and a
  truncated or foreign-version one fails with a message that says why."""
  import pickle  # pylint: disable=import-outside-toplevel
  train.run(str(tmp_path / 'run'), 0, FILES, TINY, progress=False)
  path = tmp_path / 'run' / checkpoints.CHECKPOINT
  data = path.read_bytes()
  planted = tmp_path / 'planted'

  class Boom:
    def __reduce__(self):
      return (os.mkdir, (str(planted),))

  path.write_bytes(pickle.dumps({'state': Boom()}))
  with pytest.raises(checkpoints.CheckpointError, match='not a readable ailgin checkpoint'):
    checkpoints.load_checkpoint(str(tmp_path / 'run'))
  assert not planted.exists()
  path.write_bytes(data[:len(data) // 2])
  with pytest.raises(checkpoints.CheckpointError, match='not a readable ailgin checkpoint'):
    checkpoints.load_checkpoint(str(tmp_path / 'run'))
  path.write_bytes(data)
  ckpt = checkpoints.load_checkpoint(str(tmp_path / 'run'))
  ckpt['state']['step'] = 123
  checkpoints.save_checkpoint(str(tmp_path / 'copy'), ckpt)
  meta = json.loads(np.load(tmp_path / 'copy' / checkpoints.CHECKPOINT)['__meta__'].tobytes())
  assert meta['version'] == checkpoints.CHECKPOINT_VERSION
  meta['version'] += 1
  arrays = dict(np.load(tmp_path / 'copy' / checkpoints.CHECKPOINT))
  arrays['__meta__'] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
  np.savez(tmp_path / 'copy' / checkpoints.CHECKPOINT, **arrays)
  with pytest.raises(checkpoints.CheckpointError, match='version'):
    checkpoints.load_checkpoint(str(tmp_path / 'copy'))


def test_a_portable_copy_resumes_the_run_with_an_empty_replay_refilled_before_updates(
    tmp_path, monkeypatch):
  """--portable_copy keeps everything but the replay: the copy resumes from the same learner
  states and step, makes no update for min_replay_size (200) env steps, then trains to the end."""
  run, copy = tmp_path / 'run', tmp_path / 'copy'
  _killed_run(run, monkeypatch, offpolicy, 'update', 60)
  size = checkpoints.portable_copy(str(run), str(copy))
  assert size < (run / checkpoints.CHECKPOINT).stat().st_size
  before, after = checkpoints.load_checkpoint(str(run)), checkpoints.load_checkpoint(str(copy))
  assert before['replay']['next_index'] > 200 and after['replay']['next_index'] == 0
  assert all(len(v) == 0 for v in after['replay']['data'].values())
  for a, b in zip(before['state']['rl'], after['state']['rl']):
    np.testing.assert_array_equal(a, b)
  assert after['state']['step'] == before['state']['step'] and after['rng'] == before['rng']
  assert (copy / 'config.gin').read_text() == (run / 'config.gin').read_text()
  with pytest.raises(FileExistsError, match='not empty'):
    checkpoints.portable_copy(str(run), str(copy))
  train.run(str(copy), 0, FILES, TINY, progress=False)
  steps_left = 600 - before['state']['step']
  last = metrics.MetricsWriter(str(copy)).read('train')[-1]
  updates = last['rl_updates'] - before['state']['rl_updates']
  # One update per env step (C27 / C7 = 1) once 200 transitions are back; an episode of ~6 steps
  # adds 7 (with its absorbing one), so the refill takes more than 150 env steps.
  assert 0 < updates < steps_left - 150
  assert json.loads((copy / 'result.json').read_text())['evals']


def test_a_portable_copy_refilled_from_its_policy_snapshots_updates_at_once(tmp_path, monkeypatch):
  """--refill_per_snapshot: the copy's empty replay gets N env steps of each snapshot up to the
  checkpoint's step (here the one of the evaluation at 300), checkpointed before training goes
  on, so a resume after a kill does not refill again; the updates go on at once. A copy without
  snapshots is refused."""
  run, copy = tmp_path / 'run', tmp_path / 'copy'
  tiny = TINY + ['RunConfig.policy_snapshots = True']
  _killed_run(run, monkeypatch, offpolicy, 'update', 60, tiny)
  before = checkpoints.load_checkpoint(str(run))['state']
  assert 300 < before['step'] < 600
  later = expert_policy.snapshot_prefix(str(run), 400)  # Written after the checkpoint: not used.
  for ext in ('.npz', '.gin'):
    shutil.copy(expert_policy.snapshot_prefix(str(run), 300) + ext, later + ext)
  checkpoints.portable_copy(str(run), str(copy))
  refills, loop = [], offpolicy.train
  monkeypatch.setattr(offpolicy, 'refill',
                      lambda *args, f=offpolicy.refill: (refills.append(len(args[3])), f(*args)))

  def killed(*args, **kwargs):
    raise _Killed()
  monkeypatch.setattr(offpolicy, 'train', killed)
  with pytest.raises(_Killed):
    train.run(str(copy), 0, FILES, tiny, progress=False,
              options=train.RunOptions(refill_per_snapshot=250))
  refilled = checkpoints.load_checkpoint(str(copy))
  # 250 env steps of the one snapshot, plus an absorbing transition for each fall.
  assert refills == [1] and 250 <= refilled['replay']['next_index'] < 300
  assert refilled['state']['step'] == before['step']
  monkeypatch.setattr(offpolicy, 'train', loop)
  train.run(str(copy), 0, FILES, tiny, progress=False,
            options=train.RunOptions(refill_per_snapshot=250))
  assert refills == [1]
  last = metrics.MetricsWriter(str(copy)).read('train')[-1]
  updates = last['rl_updates'] - before['rl_updates']
  assert updates >= 600 - before['step'] - 4  # One per env step from the first, in calls of 4.
  bare = tmp_path / 'bare'
  checkpoints.portable_copy(str(run), str(bare))
  shutil.rmtree(bare / expert_policy.SNAPSHOT_DIR)
  with pytest.raises(checkpoints.CheckpointError, match='no policy snapshot up to env step'):
    train.run(str(bare), 0, FILES, tiny, progress=False,
              options=train.RunOptions(refill_per_snapshot=250))
  with pytest.raises(config.ConfigError, match='off-policy learners'):
    train.run(str(tmp_path / 'ppo'), 0, FILES, TINY + PPO_BINDINGS, progress=False,
              options=train.RunOptions(refill_per_snapshot=250))


@pytest.mark.parametrize('algo', ['ppo', 'sac'])
def test_the_loops_read_only_their_arguments(tmp_path, algo):
  """The builder hands a loop everything it uses: with the Experiment gone (nothing passed to
  the loop refers back to it), the loop trains from its arguments alone."""
  import gc  # pylint: disable=import-outside-toplevel
  import weakref  # pylint: disable=import-outside-toplevel
  from ailgin.run import onpolicy  # pylint: disable=import-outside-toplevel
  exp = _experiment(tmp_path, PPO_BINDINGS if algo == 'ppo' else [])
  state = exp.fresh_state()
  loop = exp.make_loop(exp.make_recorder(metrics.MetricsWriter(str(tmp_path))))
  train = onpolicy.train if exp.on_policy else offpolicy.train
  builder = weakref.ref(exp)
  del exp
  gc.collect()
  assert builder() is None
  train(state, loop)
  schedule = loop.schedule
  assert state.step >= schedule.num_env_steps and len(state.evals) == len(schedule.eval_steps)
  assert state.rl_updates > 0 and checkpoints.load_checkpoint(str(tmp_path)) is not None


def test_metrics_drop_a_row_a_kill_cut_off_on_resume(tmp_path):
  """A run killed while appending a row leaves a line without its newline: reading skips it and
  the resume's truncate rewrites the files without it; a broken line before the last still
  raises."""
  writer = metrics.MetricsWriter(str(tmp_path), names=('train',))
  for step in (1000, 2000):
    writer.write('train', {'step': step, 'episode_return': float(step)})
  with open(tmp_path / 'train.jsonl', 'a') as f:
    f.write('{"step": 3000, "episode_re')
  assert [r['step'] for r in writer.read('train')] == [1000, 2000]
  writer.truncate(2000)
  assert (tmp_path / 'train.jsonl').read_text().count('\n') == 2
  assert (tmp_path / 'train.csv').read_text().splitlines()[1:] == ['1000,1000.0', '2000,2000.0']
  with open(tmp_path / 'train.jsonl', 'a') as f:
    f.write('{"step": 3000, "episode_re\n{"step": 4000}\n')
  with pytest.raises(json.JSONDecodeError):
    writer.read('train')


def test_every_run_writes_its_training_log_to_its_last_step(tmp_path):
  """A row every log interval, and one at the last step where the interval does not divide the
  run (600 env steps, an interval of 250: rows at 250, 500 and 600; of 1000: at 600 only)."""
  for interval, steps in ((250, [250, 500, 600]), (1000, [600])):
    workdir = tmp_path / str(interval)
    train.run(str(workdir), 0, FILES, TINY + [f'RunConfig.log_interval = {interval}'],
              progress=False)
    gin.clear_config()
    rows = [json.loads(line) for line in (workdir / 'train.jsonl').read_text().splitlines()]
    assert [r['step'] for r in rows] == steps
    assert (workdir / 'train.csv').read_text().count('\n') == len(steps) + 1
