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


def test_fairl_is_the_formula_up_to_float32s_range_and_never_infinite():
  """-h e^h in float32: exact (to float32's precision) for logits up to 84 and as far as 20 past
  where Acme clips; from about 84.3, where the value passes float32's largest, the most negative
  finite float32 instead of -inf (e^h alone overflows from 88.73)."""
  h = np.array([-200.0, -5.0, 20.0, 30.0, 84.0, 84.5, 88.8, 1e4], np.float32)
  got = np.asarray(rewards.fairl(jnp.asarray(h)))
  exact = -h.astype(np.float64) * np.exp(np.minimum(h.astype(np.float64), 700.0))
  lowest = np.finfo(np.float32).min
  assert got.dtype == np.float32 and np.isfinite(got).all()
  np.testing.assert_allclose(got[:5], exact[:5], rtol=1e-5, atol=1e-38)  # e^-200 underflows.
  assert got[3] < -3e14  # 30 e^30: no clip of the logit at 20 (that would give -9.7e9).
  assert (got[5:] == lowest).all() and (exact[5:] < lowest).all()
  np.testing.assert_allclose(rewards.make_reward_fn('fairl', 50.0)(jnp.asarray(h))[3:], -50.0)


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
