"""ailgin-demos: roll out a trained expert run into a demonstration file, and score it; or
score a D4RL / Minari dataset.

  ailgin-demos --expert_workdir=runs/expert --out=ailgin/data/demos/Task.h5
  ailgin-demos --policy=my_module:expert_action --task=my_module:My-v0 --out=my.h5 --update_scores
  ailgin-demos --dataset=datasets/d4rl/door-human-v0.hdf5 --task=AdroitHandDoor-v1 \
    --score_key=AdroitHandDoor-v1/door-human --update_scores

With ``--expert_workdir``: rolls out ``--num_trajectories`` episodes with the policy's mode and
writes them in the ailgin HDF5 format (ailgin.tasks.demos) with their provenance; then scores the
expert (mode) and a uniform random policy over ``--score_episodes`` episodes each and, with
``--update_scores``, records both in the user's score table (``--scores_file``) under the task.

With ``--policy=module:function --task=T``: the same from a Python callable (observation ->
action in the task's own bounds): any library's expert or a scripted controller becomes a
demonstration file and a score row.

With ``--dataset``: the expert score is the dataset's own mean return over all its trajectories
(how App. E normalizes the Adroit tasks, each dataset with its own expert score), the random
score that of a uniform random policy on ``--task``; ``--update_scores`` records both under
``--score_key`` (the key the task's launch file binds as ``score_key``).
"""
import json
import os
import sys
from typing import Any, Callable, Dict, List, Sequence

from absl import app
from absl import flags
import numpy as np

from ailgin import config
from ailgin.commands import cli
from ailgin.run import runio
from ailgin.tasks import demos, envs

# JAX and what needs it (ailgin.api, checkpoints, evaluation, expert_policy) are imported where
# they are used, once the flags are parsed, so that --help answers at once.
# pylint: disable=import-outside-toplevel

flags.DEFINE_string('expert_workdir', None, 'Workdir of an ailgin-train run (imitation=False).')
flags.DEFINE_string('policy_out', None, 'With --expert_workdir: also ship the expert\'s policy '
                    'as <policy_out>.npz and <policy_out>.gin (e.g. ailgin/data/experts/Task).')
flags.DEFINE_boolean('pick_snapshot', False, 'With --expert_workdir: roll out the run\'s best '
                     'policy snapshot (<expert_workdir>/policies/) instead of its last checkpoint: '
                     'of the --snapshot_candidates with the highest training evaluations, the one '
                     'whose mean minus standard deviation over --score_episodes fresh episodes is '
                     'highest; the table goes to <expert_workdir>/policies/selection.json.')
flags.DEFINE_integer('snapshot_candidates', 5, 'With --pick_snapshot: snapshots evaluated.')
flags.DEFINE_string('policy', None, 'With --task: roll out a Python callable "module:function" '
                    "(one observation -> one action within the task's own bounds, e.g. a "
                    "scripted controller or a function calling an SB3 model's predict) as the "
                    'expert; its module is found on sys.path or in the working directory.')
flags.DEFINE_string('dataset', None, 'A D4RL HDF5 file, or a Minari dataset id or directory, '
                    'to score.')
flags.DEFINE_string('score_key', None, 'With --dataset: the scores.json row to write '
                    '(default: "<task>/<dataset file name>").')
flags.DEFINE_integer('num_trajectories', 11, 'Trajectories to write.')
flags.DEFINE_integer('score_episodes', 50, 'Episodes for the expert and random scores.')
flags.DEFINE_integer('rollout_seed', 12345, 'Seed of the rollouts.')
flags.DEFINE_boolean('update_scores', False, 'Write the scores into the score table of '
                     '--scores_file.')
flags.DEFINE_string('scores_file', None, 'The score table --update_scores writes (default: '
                    '$AILGIN_SCORES, else ~/.config/ailgin/scores.json; runs read it '
                    'over the shipped ailgin/data/scores.json, which only an explicit path here '
                    'changes).')
FLAGS = flags.FLAGS


def load_expert(workdir: str, trust: bool = False) -> tuple:
  """(task, policy_fn(obs [E, d] raw) -> actions, env steps trained, params, stats) of a run's
  last checkpoint (ailgin.api.load_run: its folder read as data unless ``trust``)."""
  from ailgin import api
  run = api.load_run(workdir, trust)
  return run.task, run.policy, run.step, run.params, run.stats


def rollout(env: Any, policy_fn: Callable, seed: int) -> dict:
  obs, _ = env.reset(seed=seed)
  traj: Dict[str, list] = {k: [] for k in demos.FIELDS}
  done = False
  while not done:
    action = policy_fn(obs[None])[0]
    next_obs, reward, terminated, truncated, _ = env.step(action)
    for k, v in zip(demos.FIELDS, (obs, action, reward, terminated, truncated, next_obs)):
      traj[k].append(v)
    obs, done = next_obs, terminated or truncated
  return {k: np.asarray(v, np.float32 if k not in ('terminations', 'truncations') else bool)
          for k, v in traj.items()}


def score_episodes(task: str, policy_fn: Callable, stream: int) -> np.ndarray:
  """Returns of ``policy_fn`` over --score_episodes episodes of ``task``, their reset seeds from
  seed stream ``stream`` of --rollout_seed (evaluation.SCORE_STREAM, SELECTION_STREAM)."""
  from ailgin.run import evaluation
  score_envs = [envs.make_env(task) for _ in range(FLAGS.score_episodes)]
  seeds = [evaluation.episode_seed(FLAGS.rollout_seed, stream, i)
           for i in range(FLAGS.score_episodes)]
  return evaluation.run_episodes(score_envs, policy_fn, seeds)


def record_scores(key: str, entry: dict) -> None:
  from ailgin.run import evaluation
  print(json.dumps({key: entry}, indent=2))
  if FLAGS.update_scores:
    path = evaluation.update_scores(key, entry, FLAGS.scores_file)
    print(f'wrote row {key!r} of {path}')


def score_dataset(path: str, task: str) -> None:
  """The row of a dataset: its mean return as the expert's; without ``path``, the random score
  alone (the expert score stays what it was, or null until the dataset is scored)."""
  from ailgin.run import evaluation
  rand = evaluation.random_returns(task, FLAGS.score_episodes, FLAGS.rollout_seed)
  entry = {'random': float(rand.mean()), 'random_std': float(rand.std()),
           'episodes': FLAGS.score_episodes}
  how = f'{runio.command_line(sys.argv)}; random: uniform actions in [-1, 1]'
  if path is None:
    if not FLAGS.score_key:
      raise app.UsageError('--task without --dataset needs --score_key.')
    record_scores(FLAGS.score_key, {'expert': None, **evaluation.load_scores().get(
        FLAGS.score_key, {}), **entry, 'how': how + '; expert: the dataset\'s mean return '
        '(ailgin-demos --dataset=FILE with this --task and --score_key)'})
    return
  env = envs.make_env(task)
  trajectories, _ = demos.load(path, env.observation_space.shape[0], env.action_space.shape[0],
                               (env.native_low, env.native_high))
  returns = np.array([float(t['rewards'].sum()) for t in trajectories])
  name = os.path.splitext(os.path.basename(os.path.normpath(path)))[0]
  record_scores(FLAGS.score_key or f'{task}/{name}', {
      **entry, 'expert': float(returns.mean()), 'expert_std': float(returns.std()),
      'expert_trajectories': len(returns),
      'how': how + f'; expert: mean return of the {len(returns)} trajectories of {name}'})


def steadiest(rows: List[dict]) -> dict:
  """The evaluation row with the highest mean - std: a demonstrator's episodes should all be
  good, not good on average (an expert at 5,000 +- 700 is worse than one at 4,800 +- 100)."""
  return max(rows, key=lambda r: r['mean'] - r['std'])


def pick_snapshot(workdir: str) -> str:
  """The prefix of the expert run's snapshot to roll out (see --pick_snapshot); writes the
  evaluation of every candidate to <workdir>/policies/selection.json."""
  from ailgin.run import evaluation, expert_policy
  prefixes = expert_policy.snapshots(workdir)
  if not prefixes:
    raise demos.DemonstrationError(
        f'{workdir!r} has no policy snapshots ({expert_policy.SNAPSHOT_DIR}/): expert runs write '
        'one per evaluation (RunConfig.policy_snapshots, bound by gin/expert/sac.gin).')
  candidates = sorted(prefixes, key=lambda p: -expert_policy.metadata(p, 'eval_return'))
  rows = []
  for prefix in candidates[:FLAGS.snapshot_candidates]:
    task, policy_fn, _, _ = expert_policy.load(prefix, FLAGS.trust_expert)
    returns = score_episodes(task, policy_fn, evaluation.SELECTION_STREAM)  # Not the scores'.
    rows.append({'snapshot': prefix,
                 'env_steps': expert_policy.metadata(prefix, 'expert_env_steps'),
                 'train_eval_return': expert_policy.metadata(prefix, 'eval_return'),
                 'mean': float(returns.mean()), 'std': float(returns.std()),
                 'episodes': FLAGS.score_episodes})
    print(f'snapshot {prefix}: {rows[-1]["mean"]:.1f} +- {rows[-1]["std"]:.1f}')
  best = steadiest(rows)
  runio.write_json(os.path.join(workdir, expert_policy.SNAPSHOT_DIR, 'selection.json'),
                   {'command': runio.command_line(sys.argv), 'criterion': 'mean - std',
                    'chosen': best['snapshot'], 'candidates': rows})
  return best['snapshot']


def main(argv: Sequence[str]) -> None:
  from ailgin.run import checkpoints
  del argv
  try:
    make()
  except (demos.DemonstrationError, config.ConfigError, checkpoints.CheckpointError) as e:
    sys.exit(f'ailgin-demos: {cli.one_line(e)}')


def user_policy(spec: str, task: str) -> Callable:
  """The callable ``module:function`` of --policy (observation -> action in the task's own
  bounds) as a policy_fn over a batch of observations, its actions mapped into [-1, 1]."""
  module, _, name = spec.partition(':')
  if not module or not name:
    raise app.UsageError(f'--policy={spec!r}: give "module:function".')
  fn = getattr(envs.import_module(module, f'--policy={spec!r}'), name, None)
  if not callable(fn):
    raise config.ConfigError(f'--policy={spec!r}: module {module!r} has no callable {name!r}.')
  env = envs.make_env(task)
  return lambda obs: np.stack([env.to_unit(np.asarray(fn(o), np.float64).reshape(
      env.action_space.shape)) for o in obs])


def make() -> None:
  """The command: demonstrations and scores from the source the flags name."""
  from ailgin.run import checkpoints, evaluation, expert_policy
  sources = [bool(FLAGS.expert_workdir), bool(FLAGS.expert), bool(FLAGS.policy),
             bool(FLAGS.dataset or FLAGS.score_key) and not FLAGS.policy]
  if sum(sources) != 1 or (FLAGS.policy or sources[3]) and not FLAGS.task:
    raise app.UsageError('Give one of --expert_workdir (an expert run), --expert (a shipped '
                         'expert), --policy with --task (a callable "module:function") and '
                         '--task with --dataset (or with --score_key alone for the random score).')
  if FLAGS.task:
    envs.check_task(FLAGS.task)
  if sources[3]:
    score_dataset(FLAGS.dataset, FLAGS.task)
    return
  out = cli.require_out()
  expert = FLAGS.expert
  if FLAGS.pick_snapshot:
    if not FLAGS.expert_workdir:
      raise app.UsageError('--pick_snapshot picks among the snapshots of --expert_workdir.')
    expert = pick_snapshot(FLAGS.expert_workdir)
  if FLAGS.policy:
    task, policy_fn = FLAGS.task, user_policy(FLAGS.policy, FLAGS.task)
    provenance = {'expert_command': f'--policy={FLAGS.policy}', 'expert_env_steps': 0,
                  'expert_policy': FLAGS.policy}
  elif expert:
    task, policy_fn, params, stats = expert_policy.load(expert, FLAGS.trust_expert)
    provenance = {k: expert_policy.metadata(expert, k)
                  for k in ('expert_command', 'expert_env_steps')}
    provenance['expert_policy'] = expert
  else:
    task, policy_fn, expert_steps, params, stats = load_expert(FLAGS.expert_workdir,
                                                               FLAGS.trust_expert)
    with open(os.path.join(FLAGS.expert_workdir, 'command.txt')) as f:
      provenance = {'expert_command': f.read().strip(), 'expert_env_steps': expert_steps,
                    'expert_checkpoint': os.path.join(FLAGS.expert_workdir, checkpoints.CHECKPOINT)}
  if FLAGS.policy_out:
    if not FLAGS.expert_workdir:
      raise app.UsageError('--policy_out ships the expert of --expert_workdir.')
    expert_policy.save(FLAGS.policy_out, params, stats,
                       {k: provenance[k] for k in ('expert_command', 'expert_env_steps')})
  expert_command, expert_steps = provenance['expert_command'], provenance['expert_env_steps']
  env = envs.make_env(task)
  trajs = [rollout(env, policy_fn,
                   evaluation.episode_seed(FLAGS.rollout_seed, evaluation.DEMO_STREAM, i))
           for i in range(FLAGS.num_trajectories)]
  returns = [float(t['rewards'].sum()) for t in trajs]
  demos.save(out, trajs, {
      'task': task, 'source': 'rl_expert' if not FLAGS.policy else 'user_policy',
      'command': runio.command_line(sys.argv), **provenance, 'seed': FLAGS.rollout_seed,
      'returns': returns})
  print(f'wrote {len(trajs)} trajectories to {out}: returns {returns}')
  expert = score_episodes(task, policy_fn, evaluation.SCORE_STREAM)
  rand = evaluation.random_returns(task, FLAGS.score_episodes, FLAGS.rollout_seed)
  what = (f'the policy {FLAGS.policy}' if FLAGS.policy else
          f'mode policy of `{expert_command}` after {expert_steps} env steps')
  record_scores(envs.env_id(task), {
      'random': float(rand.mean()), 'expert': float(expert.mean()),
      'random_std': float(rand.std()), 'expert_std': float(expert.std()),
      'episodes': FLAGS.score_episodes, 'expert_env_steps': expert_steps,
      'how': f'{runio.command_line(sys.argv)}; expert: {what}; random: uniform actions in [-1, 1]'})


def console_main() -> None:
  cli.run(main, __doc__, __name__, shared=('out', 'expert', 'trust_expert', 'task'))


if __name__ == '__main__':
  console_main()
