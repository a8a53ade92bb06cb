"""Probe of issue 13: resume an expert run's portable copy after refilling its replay from the
run's policy snapshots (PER transitions of each, by its exploration policy; a checkpoint saved
after an earlier refill is used as it is), optionally hold the policy and temperature for WARMUP
critic-only updates, then train on as ailgin-expert would (with the copy's own config.gin),
logging into the copy's train.csv; once it has checkpointed, the run's own ailgin-expert command
goes on from the copy, refilled replay included.

  taskset -c 1 python bench/resume_probe.py COPY PER [WARMUP]

The first Humanoid-v5 SAC expert (C17 = 3e-4; its portable copy at 810k env steps is at commit
7059a53) fell (training episodes from 1,000 steps to a few hundred) within 1,000-3,000 updates
each time and did not come back: refilled with 6,250 transitions of each of its 16 snapshots
(session 12), and with 50,000 of each (800k, the replay's size; session 13), without and with
20k critic-only updates first. On the 800k refilled transitions the critics' TD loss was 56-83
against 24-27 on the run's own replay, and the warm-up did not lower it (56 -> 83, q 430 -> 394).
The third (C17 = 1e-3, layer-normalized critics), from its copy at 456,752 env steps with PER =
25000 (225k transitions of its 9 snapshots), dipped and came back: training episodes mostly of 185-770
steps from 458k to 481k (critic loss 60-150 against 45-65 before), 1,000-step episodes of
5,2xx-5,3xx again from 482k (session 17).
"""
import os
import sys

import flax
import jax
import numpy as np
import optax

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


def critic_warmup(exp, state, num_updates, chunk=250):
  """``num_updates`` SAC critic steps (targets included) on the replay, the policy and the
  temperature held: the critics fit the refilled replay before the policy follows them."""
  rl = exp.rl

  @jax.jit
  def run(rl_state, batches, keys):
    def step(s, xs):
      grads, info = jax.grad(rl.critic_loss, has_aux=True)(s.critic_params, s, xs['rl'], xs['key'])
      updates, opt = rl.optimizer.update(grads, s.critic_opt)
      params = optax.apply_updates(s.critic_params, updates)
      target = optax.incremental_update(params, s.target_critic_params, rl.config.tau)
      return s.replace(critic_params=params, critic_opt=opt, target_critic_params=target), info
    return jax.lax.scan(step, rl_state, {'rl': batches, 'key': keys})

  for i in range(num_updates // chunk):
    state.key, key = jax.random.split(state.key)
    state.rl, info = run(state.rl, exp.sampler.rl(chunk), jax.random.split(key, chunk))
    if (i + 1) * chunk % 2000 == 0:
      print(f'critic warm-up {(i + 1) * chunk}: critic_loss {float(info["critic_loss"].mean()):.2f} '
            f'q_mean {float(info["q_mean"].mean()):.1f}', flush=True)


def main(workdir, per, warmup=0):
  config.parse([os.path.join(workdir, 'config.gin')])  # The configuration the run started with.
  exp = experiment.Experiment(workdir=workdir, seed=0, progress=False)
  writer = runio.MetricsWriter(workdir)
  state = exp._restore()  # pylint: disable=protected-access
  writer.truncate(state.step)
  writer.tensorboard(purge_step=state.step + 1)
  if not len(exp.replay):  # A checkpoint saved after an earlier refill is used as it is.
    key = jax.random.PRNGKey(999)
    for prefix in expert_policy.snapshots(workdir):
      with np.load(prefix + '.npz') as f:
        params = flax.traverse_util.unflatten_dict(
            {tuple(k.split('/')[1:]): v for k, v in f.items() if k.startswith('params/')})
      key = refill(exp, prefix, params, per, key)
    exp.checkpoint(state)
  print('restored at', state.step, 'env steps; replay', len(exp.replay), flush=True)
  critic_warmup(exp, state, warmup)
  offpolicy.train(state, **exp.loop_arguments(exp.recorder(writer)))


if __name__ == '__main__':
  main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
