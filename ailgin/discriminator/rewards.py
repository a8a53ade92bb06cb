"""Imitation rewards as pure functions of the discriminator logit (C30, C31).

``h`` is the discriminator logit and ``D = sigmoid(h)`` the probability that a transition
comes from the *expert* (the paper's convention, App. C.2).
"""
from typing import Callable

import gin
import jax.numpy as jnp
from jax.nn import softplus

from ailgin.types import Array


def neg_log_one_minus_d(logits: Array) -> Array:
  """r = -ln(1 - D) = softplus(h): the original GAIL reward, always positive."""
  return softplus(logits)


def airl(logits: Array) -> Array:
  """r = ln D - ln(1 - D) = h: the AIRL reward (the logit itself, not h/2)."""
  return logits


def log_d(logits: Array) -> Array:
  """r = ln D = -softplus(-h): always negative."""
  return -softplus(-logits)


def fairl(logits: Array) -> Array:
  """r = -h * exp(h): the FAIRL reward, exactly wherever float32 holds its value. For a logit
  above about 84.3 the value passes float32's largest (and e^h overflows from h = 88.73): there
  the product would be -inf, and it is held at float32's most negative finite value instead, so
  that no reward is infinite (a discriminator this saturated gives rewards the critic cannot use
  either way; a finite C31 bounds them). Acme clips the logit at 20 first, which changes the
  formula from h = 20 on; ailgin does not."""
  lowest = jnp.finfo(jnp.result_type(logits, jnp.float32)).min
  return jnp.maximum(-logits * jnp.exp(logits), lowest)


REWARDS = {
    'neg_log_one_minus_d': neg_log_one_minus_d,
    'airl': airl,
    'log_d': log_d,
    'fairl': fairl,
}


def clip(rewards: Array, max_magnitude: float) -> Array:
  """Clips rewards to [-max_magnitude, max_magnitude]; infinity leaves them unchanged."""
  max_magnitude = float(max_magnitude)
  if max_magnitude == float('inf'):
    return rewards
  return jnp.clip(rewards, -max_magnitude, max_magnitude)


@gin.configurable
def make_reward_fn(kind: str, max_magnitude: float) -> Callable:
  """Returns ``logits -> rewards`` for reward ``kind`` (C30) clipped at C31."""
  if kind not in REWARDS:
    raise ValueError(f'Unknown gail_reward {kind!r}; allowed: {sorted(REWARDS)}')
  base = REWARDS[kind]
  return lambda logits: clip(base(logits), max_magnitude)
