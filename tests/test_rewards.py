import numpy as np
import jax.numpy as jnp
import pytest

from ailgin.discriminator import rewards

H = jnp.array([-1.0, 0.0, 2.0])


def test_neg_log_one_minus_d_is_softplus():
  # -ln(1 - sigmoid(h)) by hand: ln(1 + e^h).
  np.testing.assert_allclose(rewards.neg_log_one_minus_d(H), [0.31326169, 0.69314718, 2.12692801],
                             rtol=1e-6)


def test_airl_is_the_logit_not_half_of_it():
  np.testing.assert_allclose(rewards.airl(H), [-1.0, 0.0, 2.0])


def test_log_d_is_minus_softplus_of_minus_h():
  np.testing.assert_allclose(rewards.log_d(H), [-1.31326169, -0.69314718, -0.12692801], rtol=1e-6)


def test_fairl():
  np.testing.assert_allclose(rewards.fairl(H), [0.36787944, 0.0, -14.7781122], rtol=1e-6)


def test_clip_and_infinity():
  r = jnp.array([0.36787944, 0.0, -14.7781122])
  np.testing.assert_allclose(rewards.clip(r, 1.0), [0.36787944, 0.0, -1.0], rtol=1e-6)
  np.testing.assert_allclose(rewards.clip(r, float('inf')), r)
  np.testing.assert_allclose(rewards.clip(r, 'inf'), r)


def test_make_reward_fn_clips_its_reward():
  fn = rewards.make_reward_fn('fairl', 1.0)
  np.testing.assert_allclose(fn(H), [0.36787944, 0.0, -1.0], rtol=1e-6)
  with pytest.raises(ValueError, match='allowed'):
    rewards.make_reward_fn('gail', 1.0)
