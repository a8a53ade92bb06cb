"""The absorbing state must not pay for dying: its normalization and its one action."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ailgin import absorbing, agent as agent_lib, normalization, registry
from ailgin.discriminator import learner as discriminator
from ailgin.rl import d4pg, sac, td3
from helpers import disc_config, network_spec, registry_kwargs, sac_config, transition

OBS, ACT = 4, 2
EXPERT_MEAN, POLICY_MEAN = 3.0, 2.0


def episodes(rng, mean, n_episodes, length, terminate):
  """Raw transitions of ``n_episodes`` episodes around ``mean``; the last step terminates when
  ``terminate`` (the policy falls), never otherwise (the expert lives to the time limit)."""
  obs = mean + rng.normal(size=(n_episodes * length, OBS))
  nxt = mean + rng.normal(size=(n_episodes * length, OBS))
  act = np.tanh(rng.normal(size=(n_episodes * length, ACT)) + (mean - POLICY_MEAN))
  term = np.zeros(n_episodes * length, bool)
  if terminate:
    term[length - 1::length] = True
  return obs, act, nxt, term


def trained_logits(regularizer, mode, steps=300):
  """A discriminator trained ``steps`` steps on never-ending expert episodes against policy
  episodes of 5 steps; returns (mean logit of ordinary policy transitions, absorbing self-loop
  logit), its inputs normalized as ``mode`` (C55) says."""
  rng = np.random.default_rng(0)
  expert = absorbing.process(*episodes(rng, EXPERT_MEAN, 20, 50, False), True)
  raw_policy = episodes(rng, POLICY_MEAN, 200, 5, True)
  policy = absorbing.process(*raw_policy, True)
  if mode == 'fixed':
    stats = normalization.stats_of(expert['obs'][:, :-1])
  elif mode == 'online':
    running = normalization.RunningStats(OBS)
    running.update(raw_policy[0])
    stats = running.stats()
  else:
    stats = normalization.identity_stats(OBS)
  learner = discriminator.DiscriminatorLearner(
      disc_config(regularizer=regularizer, learning_rate=1e-3), OBS + 1, ACT, 0.99)
  fields = ('obs', 'action', 'next_obs')
  norm = lambda b: agent_lib.normalize_batch(
      stats, transition(**{k: jnp.asarray(b[k]) for k in fields}))
  idx_e = rng.integers(0, len(expert['obs']), (steps, 256))
  idx_p = rng.integers(0, len(policy['obs']), (steps, 256))

  @jax.jit
  def train(state, key):
    def step(state, xs):
      i_e, i_p, k = xs
      pick = lambda b, i: transition(b.obs[i], b.action[i], b.next_obs[i])
      return learner.update(state, pick(norm(expert), i_e), pick(norm(policy), i_p), k)
    return jax.lax.scan(step, state, (idx_e, idx_p, jax.random.split(key, steps)))[0]

  state = train(learner.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
  ordinary = policy['obs'][:, -1] == 0
  logits = learner.logits(state, norm({f: policy[f][ordinary] for f in fields}))
  loop = absorbing.absorbing_obs(OBS)[None]
  loop_logit = learner.logits(state, norm({'obs': loop, 'action': np.zeros((1, ACT), np.float32),
                                           'next_obs': loop}))[0]
  return float(logits.mean()), float(loop_logit)


@pytest.mark.parametrize('mode', normalization.MODES)
@pytest.mark.parametrize('regularizer', registry.BY_NAME['regularizer'].options)
def test_absorbing_self_loop_scores_below_the_living_policy(regularizer, mode):
  living, loop = trained_logits(regularizer, mode)
  assert loop < living, (regularizer, mode, loop, living)


def test_absorbing_state_is_normalized_like_any_observation():
  stats = {'mean': np.array([1.0, -2.0], np.float32), 'std': np.array([2.0, 4.0], np.float32)}
  out = normalization.normalize(stats, jnp.asarray(absorbing.absorbing_obs(2))[None])
  # (0 - mu) / sigma with the indicator left as it is; not the normalized origin (0, 0, 1).
  np.testing.assert_allclose(out, [[-0.5, 0.5, 1.0]])


def _absorbing_batch(n=6):
  """Transitions into the absorbing state (rows 0-2) and its self-loop (rows 3-5)."""
  rng = np.random.default_rng(0)
  obs = np.concatenate([absorbing.add_flag(rng.normal(size=(3, OBS))),
                        np.tile(absorbing.absorbing_obs(OBS), (3, 1))]).astype(np.float32)
  nxt = np.tile(absorbing.absorbing_obs(OBS), (n, 1)).astype(np.float32)
  act = np.concatenate([np.tanh(rng.normal(size=(3, ACT))), np.zeros((3, ACT))]).astype(np.float32)
  return transition(jnp.asarray(obs), jnp.asarray(act), jnp.asarray(nxt),
                    reward=jnp.arange(n, dtype=jnp.float32), terminal=jnp.zeros(n))


def test_sac_bootstraps_from_the_zero_action_without_entropy_at_the_absorbing_state():
  learner = sac.SACLearner(sac_config(), network_spec(), OBS + 1, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  state = state.replace(log_alpha=jnp.log(2.0))
  b = _absorbing_batch()
  loss, _ = learner.critic_loss(state.critic_params, state, b, jax.random.PRNGKey(3))
  q_abs = learner.critic.apply(state.target_critic_params, b.next_obs,
                               jnp.zeros((6, ACT))).min(0)
  target = b.reward + 0.9 * q_abs  # Q(absorbing, 0); no -alpha log pi term.
  q = learner.critic.apply(state.critic_params, b.obs, b.action)
  np.testing.assert_allclose(loss, jnp.mean((q - target[None]) ** 2), rtol=1e-5)


def test_td3_bootstraps_from_the_zero_action_at_the_absorbing_state():
  cfg = td3.TD3(**registry_kwargs('TD3'))
  learner = td3.TD3Learner(cfg, network_spec(), OBS + 1, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  b = _absorbing_batch()
  np.testing.assert_array_equal(learner.target_action(state, b.next_obs,
                                                      jax.random.PRNGKey(1)), 0.0)


def test_d4pg_bootstraps_from_the_zero_action_at_the_absorbing_state():
  cfg = d4pg.D4PG(**{**registry_kwargs('D4PG'), 'n_step': 1})
  learner = d4pg.D4PGLearner(cfg, network_spec(), OBS + 1, ACT, 0.9)
  state = learner.init(jax.random.PRNGKey(0))
  b = jax.tree.map(lambda v: v[:, None], _absorbing_batch())._replace(mask=jnp.ones((6, 1)))
  loss, _ = learner.critic_loss(state.critic_params, state, b)
  probs = jax.nn.softmax(learner.critic.apply(state.target_critic_params, b.next_obs[:, 0],
                                              jnp.zeros((6, ACT))))
  atoms = b.reward[:, 0, None] + 0.9 * learner.support[None]
  target = d4pg.categorical_projection(atoms, probs, learner.support)
  logits = learner.critic.apply(state.critic_params, b.obs[:, 0], b.action[:, 0])
  np.testing.assert_allclose(
      loss, -jnp.mean(jnp.sum(target * jax.nn.log_softmax(logits), -1)), rtol=1e-5)


@pytest.mark.parametrize('name', ['sac', 'td3', 'd4pg'])
def test_policies_do_not_learn_at_the_absorbing_state(name):
  """A policy loss over a batch of ordinary states plus absorbing ones equals that over the
  ordinary ones alone."""
  b = _absorbing_batch()
  ordinary = b.obs[:3]
  if name == 'sac':
    learner = sac.SACLearner(sac_config(), network_spec(), OBS + 1, ACT, 0.9)
    state = learner.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(2)
    full = learner.policy_loss(state.policy_params, state, b, key)[0]
    actions, logp = learner.dist(state.policy_params, b.obs).sample_and_log_prob(key)
    q = learner.critic.apply(state.critic_params, b.obs, actions).min(0)
    part = jnp.mean((jnp.exp(state.log_alpha) * logp - q)[:3])
  else:
    cls, cfg_cls = (td3.TD3Learner, td3.TD3) if name == 'td3' else (d4pg.D4PGLearner, d4pg.D4PG)
    learner = cls(cfg_cls(**registry_kwargs(cfg_cls.__name__)), network_spec(), OBS + 1, ACT,
                  0.9)
    state = learner.init(jax.random.PRNGKey(0))
    loss = lambda obs: learner.policy_loss(state.policy_params, state.critic_params, obs)
    full, part = loss(b.obs), loss(ordinary)
  np.testing.assert_allclose(full, part, rtol=1e-5)
