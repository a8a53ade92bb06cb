"""Probe of issue 13: resume an expert run's portable copy after refilling its replay from the
run's policy snapshots (PER transitions of each, by its exploration policy), then train on as
ailgin-expert would, logging into the copy's train.csv.

  cp -r bench/runs/experts/humanoid /tmp/hsnap
  taskset -c 1 python bench/resume_probe.py /tmp/hsnap 6250

Session 12: the Humanoid-v5 SAC copy at 810k env steps, refilled with 100k transitions so (the
early snapshots' episodes 85-370 steps long, the late ones' 830-1,000), fell within 1,000 updates
as it did refilled by its current policy alone.
"""
import os
import sys

import flax
import jax
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
# pylint: disable=wrong-import-position
from ailgin import absorbing
from ailgin import config
from ailgin.run import experiment
from ailgin.run import expert_policy
from ailgin.run import offpolicy
from ailgin.run import runio
from ailgin.tasks import envs


def refill(exp, prefix, params, per, key):
  """Adds ``per`` transitions of the snapshot's exploration policy to the run's replay."""
  env = envs.make_env(exp.task, seed=999)
  obs, _ = env.reset(seed=len(exp.replay))
  lengths, length = [], 0
  for _ in range(per):
    action, key = exp.agent.explore(params, exp.stats(), obs.astype(np.float32), key)
    action = np.asarray(action)
    next_obs, reward, terminated, truncated, _ = env.step(action)
    t = absorbing.process(obs[None], action[None], next_obs[None], [terminated], False)
    t['reward'] = np.full(len(t['obs']), reward, np.float32)
    t['end'] = np.zeros(len(t['obs']), np.float32)
    t['end'][-1] = float(terminated or truncated)
    exp.replay.add(t)
    obs, length = next_obs, length + 1
    if terminated or truncated:
      lengths.append(length)
      obs, length = env.reset(seed=len(exp.replay))[0], 0
  print(os.path.basename(prefix), 'mean episode length', np.mean(lengths or [length]), flush=True)
  return key


def main(workdir, per):
  config.parse([os.path.join(ROOT, 'launch', 'expert_humanoid.gin'), 'expert/sac.gin'], [])
  exp = experiment.Experiment(workdir=workdir, seed=0, progress=False)
  writer = runio.MetricsWriter(workdir)
  state = exp._restore()  # pylint: disable=protected-access
  writer.truncate(state.step)
  writer.tensorboard(purge_step=state.step + 1)
  key = jax.random.PRNGKey(999)
  for prefix in expert_policy.snapshots(workdir):
    with np.load(prefix + '.npz') as f:
      params = flax.traverse_util.unflatten_dict(
          {tuple(k.split('/')[1:]): v for k, v in f.items() if k.startswith('params/')})
    key = refill(exp, prefix, params, per, key)
  print('restored at', state.step, 'env steps; replay', len(exp.replay), flush=True)
  offpolicy.train(state, **exp.loop_arguments(exp.recorder(writer)))


if __name__ == '__main__':
  main(sys.argv[1], int(sys.argv[2]))
