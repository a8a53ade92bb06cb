"""The data that flows between ailgin's parts, typed (as Acme's ``types.Transition``).

Fields are in alphabetical order, the order in which JAX flattens the dicts these replaced, so
that a jitted function sees its inputs in the same order as before.
"""
from typing import Any, Dict, NamedTuple, Optional

import jax
import numpy as np

Array = Any  # A numpy or JAX array.
Params = Any  # A pytree of network parameters.
Stats = Any  # Observation normalization statistics (ailgin.normalization).
Info = Dict[str, Array]  # Logged values of an update, by name (docs/metrics.md).


class Transition(NamedTuple):
  """Transitions with a leading batch shape: [B], [N, B] or n-step windows [B, n].

  Observations carry the absorbing indicator as their last coordinate (ailgin.absorbing).
  ``terminal`` is 1 where the env terminated and the absorbing state is off; ``end`` is 1 at an
  episode's last step (terminated or truncated), where n-step windows stop; ``mask`` is only
  set on n-step windows (1 for the steps inside the window's episode).
  """
  action: Array
  end: Array
  mask: Array  # None except on n-step windows.
  next_obs: Array
  obs: Array
  reward: Array
  terminal: Array

  def normalized(self, normalize: Any, stats: Stats) -> 'Transition':
    """These transitions with ``obs`` and ``next_obs`` normalized (C55)."""
    return self._replace(obs=normalize(stats, self.obs), next_obs=normalize(stats, self.next_obs))


# The fields a replay stores (``mask`` belongs to sampled windows).
STORED = tuple(f for f in Transition._fields if f != 'mask')


def transitions(**fields: Array) -> Transition:
  """A Transition of ``fields``; ``mask`` None unless given."""
  return Transition(mask=fields.pop('mask', None), **fields)


def index(t: Transition, idx: Array) -> Transition:
  """The transitions at numpy index ``idx`` (``mask`` kept None)."""
  return jax.tree.map(lambda x: x[idx], t)


def concatenate(a: Transition, b: Transition, axis: int) -> Transition:
  return jax.tree.map(lambda x, y: np.concatenate([x, y], axis=axis), a, b)


class UpdateBatches(NamedTuple):
  """The minibatches of one update call of the off-policy agent: ``rl`` [N, B, ...] and, with a
  discriminator, ``expert`` and ``policy`` [N, C44, B, ...] (None without)."""
  expert: Optional[Transition]
  policy: Optional[Transition]
  rl: Transition
