import gin
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ailgin import agent as agent_lib, config, registry, types
from ailgin.discriminator import learner as discriminator, rewards
from ailgin.rl import networks, sac
from ailgin.run import offpolicy
from ailgin.run.state import RunState
from helpers import transition

OBS, ACT = 4, 2


def _batch(rng, shape):
  return transition(rng.normal(size=shape + (OBS,)).astype(np.float32),
                    rng.uniform(-1, 1, size=shape + (ACT,)).astype(np.float32),
                    rng.normal(size=shape + (OBS,)).astype(np.float32))


def _build():
  config.parse([], ['policy_layer_size = 16', 'critic_layer_size = 16', 'gail_mlp_num_width = 8',
                    "obs_normalization = 'none'"], finalize=False)
  rl = sac.SACLearner(sac.SAC(), networks.NetworkSpec(), OBS, ACT, 0.97)
  disc = discriminator.DiscriminatorLearner(discriminator.Discriminator(), OBS, ACT, 0.97)
  return agent_lib.Agent(rl, disc, rewards.make_reward_fn())


def _batches(rng, n=3, k=2, b=8):
  return types.UpdateBatches(rl=_batch(rng, (n, b)), expert=_batch(rng, (n, k, b)),
                             policy=_batch(rng, (n, k, b)))


def test_update_traces_once_and_tracing_changes_no_gin_state():
  agent = _build()
  rng = np.random.default_rng(0)
  rl_state = agent.rl.init(jax.random.PRNGKey(0))
  disc_state = agent.discriminator.init(jax.random.PRNGKey(1))
  stats = {'mean': np.zeros(OBS - 1, np.float32), 'std': np.ones(OBS - 1, np.float32)}
  before = gin.operative_config_str()
  for i in range(3):
    rl_state, disc_state, info = agent.update(rl_state, disc_state, _batches(rng), stats,
                                              jax.random.split(jax.random.PRNGKey(i), 3))
  assert agent.trace_count == 1
  assert gin.operative_config_str() == before
  assert np.isfinite(float(info['critic_loss'])) and 'disc_loss' in info


def test_fused_update_equals_sequential_updates():
  """C56: N batches inside one scan give the same result as N single-batch updates."""
  agent = _build()
  rng = np.random.default_rng(0)
  rl, d = agent.rl.init(jax.random.PRNGKey(0)), agent.discriminator.init(jax.random.PRNGKey(1))
  stats = {'mean': np.zeros(OBS - 1, np.float32), 'std': np.ones(OBS - 1, np.float32)}
  batches = _batches(rng, n=2)
  keys = jax.random.split(jax.random.PRNGKey(7), 2)
  fused_rl, fused_d, _ = agent.update(rl, d, batches, stats, keys)
  for i in range(2):
    one = jax.tree.map(lambda x: x[i:i + 1], batches)
    rl, d, _ = agent.update(rl, d, one, stats, keys[i:i + 1])
  close = lambda a, b: np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-6)
  jax.tree.map(close, fused_rl.policy_params, rl.policy_params)
  jax.tree.map(close, fused_d.params, d.params)


@pytest.mark.parametrize('spi,b,expected', [(256, 256, 1.0), (512, 256, 2.0), (64, 256, 0.25)])
def test_samples_per_insert_rule(spi, b, expected):
  assert offpolicy.updates_per_env_step(spi, b) == expected


def test_update_calls_replay_c27_over_c7_batches_per_step_in_groups_of_c56():
  """Over the trade-offs values: after T env steps past the warm-up, T * C27 / C7 updates,
  rounded down to whole groups of C56 (1,024 / 64 with C56 = 1 is 16 updates per step)."""
  for spi in registry.BY_NAME['samples_per_insert'].values['tradeoffs']:
    for b in registry.BY_NAME['batch_size'].values['tradeoffs']:
      for n in registry.BY_NAME['grad_updates_per_batch'].values['tradeoffs']:
        state, updates = RunState(rl=None, disc=None, key=None), 0
        for t in range(1, 301):
          state.credit += offpolicy.updates_per_env_step(spi, b)
          updates += n * offpolicy.spend_credit(state, n)
          assert updates == (t * spi // b) // n * n, (spi, b, n, t)


@pytest.mark.parametrize('ratio,expected', [(float('inf'), 0), ('inf', 0), (1.0, 128), (255.0, 1),
                                            (3.0, 64)])
def test_expert_replay_ratio(ratio, expected):
  assert offpolicy.expert_batch_size(256, ratio) == expected


def test_bc_pretraining_fits_the_demonstrations():
  agent = _build()
  rng = np.random.default_rng(0)
  obs = rng.normal(size=(64, OBS)).astype(np.float32)
  obs[:, -1] = 0
  expert = transition(obs, np.tanh(obs[:, :ACT]))
  params = agent.rl.init(jax.random.PRNGKey(0)).policy_params
  stats = {'mean': np.zeros(OBS - 1, np.float32), 'std': np.ones(OBS - 1, np.float32)}
  start = float(agent_lib.bc_loss(agent.rl, params, expert.obs, expert.action))
  params, final = agent_lib.pretrain_bc(agent.rl, params, expert, stats, rng, num_steps=2000)
  assert final < 0.2 * start


def test_every_step_of_an_n_step_window_gets_its_own_reward():
  agent = _build()
  d = agent.discriminator.init(jax.random.PRNGKey(1))
  window = _batch(np.random.default_rng(0), (5, 3))
  got = agent.rewards(d, window)
  for k in range(3):
    step = jax.tree.map(lambda v: v[:, k], window)
    np.testing.assert_allclose(got[:, k], agent.reward_fn(agent.discriminator.logits(d, step)),
                               rtol=1e-5, atol=1e-6)
  assert float(jnp.std(got)) > 0
