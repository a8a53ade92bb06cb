"""ailgin-demos: roll out a trained expert run into a demonstration file, and score it; or
score a D4RL / Minari dataset.

  ailgin-demos --expert_workdir=runs/expert --out=ailgin/data/demos/Task.h5
  ailgin-demos --dataset=datasets/d4rl/door-human-v0.hdf5 --task=AdroitHandDoor-v1 \
    --score_key=AdroitHandDoor-v1/door-human --update_scores

With ``--expert_workdir``: rolls out ``--num_trajectories`` episodes with the policy's mode and
writes them in the ailgin HDF5 format (ailgin.demos) with their provenance; then scores the
expert (mode) and a uniform random policy over ``--score_episodes`` episodes each and, with
``--update_scores``, records both in ailgin/data/scores.json under the task.

With ``--dataset``: the expert score is the dataset's own mean return over all its trajectories
(how App. E normalizes the Adroit tasks, each dataset with its own expert score), the random
score that of a uniform random policy on ``--task``; ``--update_scores`` records both under
``--score_key`` (the key the task's launch file binds as ``score_key``).
"""
import json
import os
import sys

from absl import app
from absl import flags
import gin
import jax
import jax.numpy as jnp
import numpy as np

from ailgin import absorbing, cli, config, demos, envs, evaluation, networks, normalization
from ailgin import runio, sac

flags.DEFINE_string('expert_workdir', None, 'Workdir of an ailgin-train run (imitation=False).')
flags.DEFINE_string('dataset', None, 'A D4RL HDF5 file or Minari dataset directory to score.')
flags.DEFINE_string('task', None, 'With --dataset: the task the dataset was recorded on.')
flags.DEFINE_string('score_key', None, 'With --dataset: the scores.json row to write '
                    '(default: "<task>/<dataset file name>").')
flags.DEFINE_integer('num_trajectories', 11, 'Trajectories to write.')
flags.DEFINE_integer('score_episodes', 50, 'Episodes for the expert and random scores.')
flags.DEFINE_integer('rollout_seed', 12345, 'Seed of the rollouts.')
flags.DEFINE_boolean('update_scores', False, 'Write the scores into ailgin/data/scores.json.')
FLAGS = flags.FLAGS


def load_expert(workdir):
  """(task, policy_fn(obs [E, d] raw) -> actions, env steps trained) of an expert run's last
  checkpoint."""
  config.import_configurables()
  gin.clear_config()
  gin.parse_config_file(os.path.join(workdir, 'config.gin'))
  task = gin.query_parameter('%task')
  env = envs.make_env(task)
  obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
  learner = sac.SACLearner(sac.SAC(), networks.NetworkSpec(), obs_dim + 1, action_dim,
                            gin.query_parameter('%discount'))
  ckpt = runio.load_checkpoint(workdir)
  if ckpt is None:
    raise FileNotFoundError(f'No checkpoint in {workdir}.')
  params = ckpt['state']['rl'].policy_params
  norm = gin.query_parameter('%obs_normalization')
  if norm == 'online':
    running = normalization.RunningStats(obs_dim)
    running.load_state_dict(ckpt['running_stats'])
    stats = running.stats()
  elif norm == 'none':
    stats = normalization.identity_stats(obs_dim)
  else:
    raise ValueError(f'Expert runs use obs_normalization none or online, not {norm!r}.')
  act = jax.jit(lambda o: learner.act(params, normalization.normalize(stats, o), None, 'mode'))
  policy_fn = lambda obs: np.asarray(act(jnp.asarray(absorbing.add_flag(obs))))
  return task, policy_fn, int(ckpt['state']['step'])


def rollout(env, policy_fn, seed):
  obs, _ = env.reset(seed=seed)
  traj = {k: [] for k in demos.FIELDS}
  done = False
  while not done:
    action = policy_fn(obs[None])[0]
    next_obs, reward, terminated, truncated, _ = env.step(action)
    for k, v in zip(demos.FIELDS, (obs, action, reward, terminated, truncated, next_obs)):
      traj[k].append(v)
    obs, done = next_obs, terminated or truncated
  return {k: np.asarray(v, np.float32 if k not in ('terminations', 'truncations') else bool)
          for k, v in traj.items()}


def random_score(task, episodes, seed):
  """Returns of a uniform random policy on ``task``, one episode per seed."""
  score_envs = [envs.make_env(task) for _ in range(episodes)]
  seeds = [evaluation.episode_seed(seed, 3, i) for i in range(episodes)]
  for i, e in enumerate(score_envs):
    e.action_space.seed(seeds[i])
  random_policy = lambda obs: np.stack([e.action_space.sample() for e in score_envs])
  return evaluation.run_episodes(score_envs, random_policy, seeds)


def record_scores(key, entry):
  print(json.dumps({key: entry}, indent=2))
  if FLAGS.update_scores:
    scores = evaluation.load_scores()
    scores[key] = {**scores.get(key, {}), **entry}
    runio.write_json(evaluation.SCORES_PATH, scores)


def score_dataset(path, task):
  """The row of a dataset: its mean return as the expert's; without ``path``, the random score
  alone (the expert score stays what it was, or null until the dataset is scored)."""
  rand = random_score(task, FLAGS.score_episodes, FLAGS.rollout_seed)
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
  trajectories, _ = demos.load(path, env.observation_space.shape[0], env.action_space.shape[0])
  returns = np.array([float(t['rewards'].sum()) for t in trajectories])
  name = os.path.splitext(os.path.basename(os.path.normpath(path)))[0]
  record_scores(FLAGS.score_key or f'{task}/{name}', {
      **entry, 'expert': float(returns.mean()), 'expert_std': float(returns.std()),
      'expert_trajectories': len(returns),
      'how': how + f'; expert: mean return of the {len(returns)} trajectories of {name}'})


def main(argv):
  del argv
  if bool(FLAGS.expert_workdir) == bool(FLAGS.task):
    raise app.UsageError('Give --expert_workdir (an expert run) or --task (with --dataset, or '
                         'with --score_key alone for the random score), not both or neither.')
  if FLAGS.task:
    score_dataset(FLAGS.dataset, FLAGS.task)
    return
  out = cli.require_out()
  task, policy_fn, expert_steps = load_expert(FLAGS.expert_workdir)
  env = envs.make_env(task)
  trajs = [rollout(env, policy_fn, evaluation.episode_seed(FLAGS.rollout_seed, 2, i))
           for i in range(FLAGS.num_trajectories)]
  returns = [float(t['rewards'].sum()) for t in trajs]
  with open(os.path.join(FLAGS.expert_workdir, 'command.txt')) as f:
    expert_command = f.read().strip()
  demos.save(out, trajs, {
      'task': task, 'source': 'rl_expert', 'command': runio.command_line(sys.argv),
      'expert_checkpoint': os.path.join(FLAGS.expert_workdir, runio.CHECKPOINT),
      'expert_command': expert_command, 'expert_env_steps': expert_steps,
      'seed': FLAGS.rollout_seed, 'returns': returns})
  print(f'wrote {len(trajs)} trajectories to {out}: returns {returns}')
  score_envs = [envs.make_env(task) for _ in range(FLAGS.score_episodes)]
  seeds = [evaluation.episode_seed(FLAGS.rollout_seed, 3, i) for i in range(FLAGS.score_episodes)]
  expert = evaluation.run_episodes(score_envs, policy_fn, seeds)
  rand = random_score(task, FLAGS.score_episodes, FLAGS.rollout_seed)
  record_scores(task, {
      'random': float(rand.mean()), 'expert': float(expert.mean()),
      'random_std': float(rand.std()), 'expert_std': float(expert.std()),
      'episodes': FLAGS.score_episodes, 'expert_env_steps': expert_steps,
      'how': f'{runio.command_line(sys.argv)}; expert: mode policy of `{expert_command}` '
             f'after {expert_steps} env steps; random: uniform actions in [-1, 1]'})


def console_main():
  cli.run(main, __doc__, __name__, shared=('out',))


if __name__ == '__main__':
  console_main()
