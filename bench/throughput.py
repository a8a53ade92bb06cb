"""Throughput of the best configuration (App. D) on HalfCheetah-v5, against this machine's roofline.

  python bench/throughput.py [--env_steps=6000] [--task=HalfCheetah-v5]

Prints, after compilation:
  * env steps/s of the full training loop (acting, replay, fused updates; evaluation excluded),
  * the time of one fused update (C56 = 8 minibatches, each with C44 discriminator steps and one
    SAC step),
  * the fused update's FLOPs from XLA's cost analysis of the compiled step (N times the cost of
    one step: the analysis counts a scan body once),
  * the roofline: the FLOP rate of a float32 matmul of the update's own shapes
    (batch x width @ width x width, C7 x C2), timed in the same process,
  * the achieved FLOP rates of the fused update and of the full loop as fractions of it.
The demonstrations are synthetic (random transitions of the task's shapes): throughput does not
depend on their content.
"""
import json
import os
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
from ailgin import config, demos, envs, experiment, runio  # pylint: disable=wrong-import-position

flags.DEFINE_string('task', 'HalfCheetah-v5', 'Task.')
flags.DEFINE_integer('env_steps', 6000, 'Env steps of the timed loop (after a 2,000-step warm-up).')
flags.DEFINE_integer('repeats', 20, 'Timed calls of the fused update and of the matmul.')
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


def main(argv):
  del argv
  tmp = tempfile.mkdtemp()
  demo_path = os.path.join(tmp, 'demos.h5')
  synthetic_demos(demo_path, FLAGS.task)
  warmup = 2000
  choices = config.parse([], [f"task = '{FLAGS.task}'", f"demonstrations = '{demo_path}'",
                              "obs_normalization = 'fixed'", f'num_env_steps = {warmup + FLAGS.env_steps}',
                              'min_replay_size = 1000', 'bc_steps = 100', 'num_evaluations = 1',
                              'eval_episodes = 1', 'Experiment.log_interval = 1000'])
  exp = experiment.Experiment(workdir=os.path.join(tmp, 'run'), seed=0, progress=False)
  exp.run()
  rows = runio.MetricsWriter(exp.workdir).read('train')
  # The last row's interval includes the final evaluation; the ones after the warm-up do not.
  timed_rows = [r for r in rows if warmup < r['step'] < warmup + FLAGS.env_steps]
  loop_sps = float(np.mean([r['steps_per_sec'] for r in timed_rows]))

  # The fused update, compiled once, on batches drawn from the run's replay.
  state = runio.load_checkpoint(exp.workdir)['state']
  batches = exp._sample_batches()  # pylint: disable=protected-access
  n = exp.grad_updates_per_batch
  keys = jax.random.split(jax.random.PRNGKey(0), n)
  stats = exp.stats()
  update_fn = jax.jit(exp.agent._update)  # pylint: disable=protected-access
  compiled = update_fn.lower(state['rl'], state['disc'], batches, stats, keys).compile()
  # XLA's cost analysis counts a loop body once, whatever its trip count, so the FLOPs of the
  # N-step scan are N times those of the same update compiled for one step (trip count 1,
  # which XLA inlines).
  one = jax.tree.map(lambda x: x[:1], batches)
  cost = update_fn.lower(state['rl'], state['disc'], one, stats, keys[:1]).compile().cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  flops = n * float(cost['flops'])
  update_s = timed(lambda: compiled(state['rl'], state['disc'], batches, stats, keys)[2],
                   FLAGS.repeats)

  b, w = choices['batch_size'], choices['policy_layer_size']
  x = jax.random.normal(jax.random.PRNGKey(1), (b, w), jnp.float32)
  y = jax.random.normal(jax.random.PRNGKey(2), (w, w), jnp.float32)
  mm = jax.jit(lambda x, y: x @ y)
  mm_s = timed(lambda: mm(x, y), FLAGS.repeats * 50)
  roofline = 2.0 * b * w * w / mm_s

  updates_per_step = experiment.updates_per_env_step(choices['samples_per_insert'], b)
  update_rate = flops / update_s
  loop_rate = flops / n * updates_per_step * loop_sps
  report = {
      'task': FLAGS.task, 'device': jax.devices()[0].device_kind,
      'env_steps_per_sec': round(loop_sps, 1),
      'fused_update_ms': round(update_s * 1e3, 3), 'updates_per_fused_call': n,
      'fused_update_gflop': round(flops / 1e9, 4),
      'matmul_roofline_gflops': round(roofline / 1e9, 2), 'matmul_shape': f'{b}x{w} @ {w}x{w}',
      'update_gflops': round(update_rate / 1e9, 2),
      'update_fraction_of_roofline': round(update_rate / roofline, 3),
      'loop_gflops': round(loop_rate / 1e9, 2),
      'loop_fraction_of_roofline': round(loop_rate / roofline, 3),
  }
  print(json.dumps(report, indent=2))
  gin.clear_config()


if __name__ == '__main__':
  app.run(main)
