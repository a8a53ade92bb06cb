"""Throughput of the best configuration (App. D) on HalfCheetah-v5, against this machine's roofline.

  python bench/throughput.py [--algorithms=sac,td3,d4pg,ppo] [--env_steps=6000]

For each RL algorithm (C8; everything else at the paper's best values)
 prints, after compilation:
  * env steps/s of the full training loop (acting, replay, updates; evaluation excluded),
  * the time of one update call: for the off-policy algorithms one fused update (C56 = 8
    minibatches, each with C44 discriminator steps and one RL step); for PPO one policy update
    (C44 x C10 x C11 discriminator steps, GAE, C10 epochs of C11 minibatches),
  * that call's FLOPs from XLA's cost analysis of the compiled step. The analysis counts a loop
    body once, so the fused update's FLOPs are N times those of the same update compiled for one
    step; for PPO they are those of one minibatch gradient step times C10 x C11 (the GAE and
    discriminator parts are not counted, so its fractions are lower bounds). TD3's delayed actor
    update is a ``lax.cond``; the analysis may count both of its branches, so TD3's FLOPs (and
    fractions) may be overestimated,
  * the roofline: the FLOP rate of a float32 matmul of the update's own shapes
    (batch x width @ width x width, C7 x C2), timed in the same process as a chain of 100
    matmuls in one call (no dispatch overhead),
  * the achieved FLOP rates of the fused update and of the full loop as fractions of it.
The demonstrations are synthetic (random transitions of the task's shapes): throughput does not
depend on their content.

  python bench/throughput.py --two_at_once [--algorithms=sac]

runs two copies of the measurement at once, first unpinned, then each pinned to a core of its own
(as ailgin-sweep pins its runs), and prints both copies' loop env steps/s and their sum for each
condition: the machine's throughput with one run per core against two runs spread over it.
"""
import json
import os
import subprocess
import sys
import tempfile
import time

from absl import app
from absl import flags
import gin
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from ailgin import config  # pylint: disable=wrong-import-position
from ailgin.run import experiment, metrics, offpolicy
from ailgin.run.state import RunState
from ailgin.tasks import demos, envs

flags.DEFINE_string('task', 'HalfCheetah-v5', 'Task.')
flags.DEFINE_list('algorithms', ['sac', 'td3', 'd4pg', 'ppo'], 'RL algorithms (C8) to measure.')
flags.DEFINE_integer('env_steps', 6000, 'Env steps of the timed loop (after a 2,000-step warm-up).')
flags.DEFINE_integer('repeats', 20, 'Timed calls of the fused update and of the matmul.')
flags.DEFINE_boolean('two_at_once', False, 'Two measurements at once, unpinned then pinned.')
FLAGS = flags.FLAGS


def synthetic_demos(path, task):
  env = envs.make_env(task)
  o, a = env.observation_space.shape[0], env.action_space.shape[0]
  rng = np.random.default_rng(0)
  traj = lambda n: {'observations': rng.normal(size=(n, o)), 'actions': rng.uniform(-1, 1, (n, a)),
                    'rewards': np.zeros(n), 'terminations': np.zeros(n, bool),
                    'truncations': np.eye(1, n, n - 1, dtype=bool)[0],
                    'next_observations': rng.normal(size=(n, o))}
  demos.save(path, [traj(1000) for _ in range(11)], {'task': task, 'source': 'synthetic'})


def timed(fn, repeats):
  jax.block_until_ready(fn())
  start = time.perf_counter()
  for _ in range(repeats):
    out = fn()
  jax.block_until_ready(out)
  return (time.perf_counter() - start) / repeats


def cost_flops(lowered):
  cost = lowered.compile().cost_analysis()
  return float((cost[0] if isinstance(cost, (list, tuple)) else cost)['flops'])


def update_cost(exp, state, ppo_envs=None):
  """(seconds per update call, FLOPs per call, env steps per call) of ``exp``'s learner."""
  stats = exp.stats()
  imitation = exp.config.imitation
  if exp.on_policy:
    from ailgin.run import onpolicy  # pylint: disable=import-outside-toplevel
    cfg = exp.rl.config
    update, sample = onpolicy.make_update(exp.agent, exp.config.run.discount)
    roll = onpolicy.collect(ppo_envs, state, sample, stats, cfg.unroll_length, exp.seed,
                            exp.normalizer)
    rollout, transitions = onpolicy.to_transitions(roll, imitation.explicit_absorbing_state)
    exp.replay.add(transitions)
    steps = onpolicy.disc_steps_per_iteration(imitation.discriminator_to_rl_updates_ratio, cfg)
    disc = exp.sampler.discriminator((steps,))
    key = jax.random.PRNGKey(0)
    seconds = timed(lambda: update(state.rl, state.disc, rollout, disc, stats, key)[2],
                    FLAGS.repeats)
    n = exp.config.replay.batch_size * cfg.unroll_length
    size = n // cfg.num_minibatches
    mb = {'obs': jnp.zeros((size, exp.obs_dim + 1)), 'pre_tanh': jnp.zeros((size, exp.action_dim)),
          'logp': jnp.zeros(size), 'advantage': jnp.ones(size), 'return': jnp.zeros(size)}
    params = (state.rl.policy_params, state.rl.value_params)
    flops = cost_flops(jax.jit(jax.grad(lambda p: exp.rl.loss(p, mb)[0])).lower(params))
    return seconds, flops * cfg.num_epochs * cfg.num_minibatches, n
  n = exp.config.replay.grad_updates_per_batch
  batches = exp.sampler.update_batches(n, imitation.discriminator_to_rl_updates_ratio)
  keys = jax.random.split(jax.random.PRNGKey(0), n)
  update_fn = exp.agent.update  # Jitted.
  compiled = update_fn.lower(state.rl, state.disc, batches, stats, keys).compile()
  seconds = timed(lambda: compiled(state.rl, state.disc, batches, stats, keys)[2],
                  FLAGS.repeats)
  one = jax.tree.map(lambda x: x[:1], batches)
  flops = n * cost_flops(update_fn.lower(state.rl, state.disc, one, stats, keys[:1]))
  replay = exp.config.replay
  return seconds, flops, n / offpolicy.updates_per_env_step(replay.samples_per_insert,
                                                          replay.batch_size)


def measure(algorithm, demo_path, tmp):
  warmup = 2000 if algorithm != 'ppo' else 8192
  choices = config.parse([], [f"task = '{FLAGS.task}'", f"demonstrations = '{demo_path}'",
                              "obs_normalization = 'fixed'", f"direct_rl_algorithm = '{algorithm}'",
                              f'num_env_steps = {warmup + FLAGS.env_steps}',
                              'min_replay_size = 1000', 'bc_steps = 100', 'num_evaluations = 1',
                              'eval_episodes = 1', 'RunConfig.log_interval = 1000'])
  exp = experiment.Experiment(workdir=os.path.join(tmp, algorithm), seed=0, progress=False)
  exp.run()
  rows = metrics.MetricsWriter(exp.workdir).read('train')
  # The last row's interval includes the final evaluation; the ones after the warm-up do not.
  timed_rows = [r for r in rows if warmup < r['step'] < warmup + FLAGS.env_steps]
  loop_sps = float(np.mean([r['steps_per_sec'] for r in timed_rows]))
  state = RunState.from_dict(exp.load_checkpoint()['state'])
  ppo_envs = None
  if exp.on_policy:
    from ailgin.run import onpolicy  # pylint: disable=import-outside-toplevel
    ppo_envs = exp.make_train_envs()
    onpolicy.restore_envs(ppo_envs, state, exp.seed, exp.normalizer)
  seconds, flops, steps_per_call = update_cost(exp, state, ppo_envs)

  b, w = choices['batch_size'], choices['policy_layer_size']
  x = jax.random.normal(jax.random.PRNGKey(1), (b, w), jnp.float32)
  y = jax.random.normal(jax.random.PRNGKey(2), (w, w), jnp.float32)
  # 100 dependent matmuls inside one call, so dispatch overhead does not lower the roofline.
  chain = jax.jit(lambda x, y: jax.lax.fori_loop(0, 100, lambda i, a: (a @ y) * 0.01, x))
  roofline = 100 * 2.0 * b * w * w / timed(lambda: chain(x, y), FLAGS.repeats)
  update_rate = flops / seconds
  loop_rate = flops / steps_per_call * loop_sps
  gin.clear_config()
  return {
      'algorithm': algorithm, 'task': FLAGS.task, 'device': jax.devices()[0].device_kind,
      'env_steps_per_sec': round(loop_sps, 1), 'update_call_ms': round(seconds * 1e3, 3),
      'env_steps_per_update_call': steps_per_call, 'update_call_gflop': round(flops / 1e9, 4),
      'matmul_roofline_gflops': round(roofline / 1e9, 2), 'matmul_shape': f'{b}x{w} @ {w}x{w}',
      'update_gflops': round(update_rate / 1e9, 2),
      'update_fraction_of_roofline': round(update_rate / roofline, 3),
      'loop_gflops': round(loop_rate / 1e9, 2),
      'loop_fraction_of_roofline': round(loop_rate / roofline, 3)}


def two_at_once():
  """Loop env steps/s of two concurrent copies of this benchmark, unpinned and one per core."""
  from ailgin.study import processes  # pylint: disable=import-outside-toplevel
  cores = sorted(os.sched_getaffinity(0))[:2]
  if len(cores) < 2:
    raise app.UsageError('--two_at_once needs two cores.')
  args = [os.path.abspath(__file__), f'--algorithms={",".join(FLAGS.algorithms)}',
          f'--env_steps={FLAGS.env_steps}', f'--task={FLAGS.task}']
  result = {'command': 'python bench/throughput.py --two_at_once ' + ' '.join(args[1:])}
  for condition in ('unpinned', 'pinned'):
    procs = []
    for core in cores:
      env, python = (({}, [sys.executable]) if condition == 'unpinned'
                     else processes.pinned([core]))
      procs.append(subprocess.Popen(python + args, stdout=subprocess.PIPE, text=True,
                                    env={**os.environ, **env}))
    outs = [json.loads('[' + p.communicate()[0].replace('}\n{', '},{') + ']') for p in procs]
    per_algorithm = {}
    for i, algorithm in enumerate(FLAGS.algorithms):
      rates = [out[i]['env_steps_per_sec'] for out in outs]
      per_algorithm[algorithm] = {'env_steps_per_sec': rates, 'sum': round(sum(rates), 1)}
    result[condition] = per_algorithm
  print(json.dumps(result, indent=2))


def main(argv):
  del argv
  if FLAGS.two_at_once:
    two_at_once()
    return
  tmp = tempfile.mkdtemp()
  demo_path = os.path.join(tmp, 'demos.h5')
  synthetic_demos(demo_path, FLAGS.task)
  for algorithm in FLAGS.algorithms:
    print(json.dumps(measure(algorithm, demo_path, tmp), indent=2), flush=True)


if __name__ == '__main__':
  app.run(main)
