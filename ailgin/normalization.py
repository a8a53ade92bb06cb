"""Observation normalization (C55): (x - mu) / max(sigma, 1e-3) on every network input.

Observations carry the absorbing-state indicator as their last coordinate (a zero column
when the absorbing state is off). The indicator is never normalized. Every other coordinate
is normalized as it comes, those of the absorbing state included: App. C defines the absorbing
state as an observation (indicator 1, the other coordinates zero) and applies the normalization
to the inputs of all networks, so the absorbing state's network input is (0 - mu) / sigma, not
the normalized origin. The origin is the demonstrations' mean state under ``fixed``
normalization: mapping the absorbing state there put it at distance 1 (the indicator) from the
expert's typical state, where a 1-Lipschitz discriminator cannot score it much below the expert
and an agent is paid for ending its episodes (docs/findings/reward-absorbing.md).
"""
from typing import Optional
import numpy as np
import jax.numpy as jnp
from ailgin.types import Array, Stats

MODES = ('none', 'fixed', 'online')
MIN_STD = 1e-3


def identity_stats(dim: int) -> Stats:
  """Statistics that leave observations unchanged (``none``)."""
  return {'mean': np.zeros(dim, np.float32), 'std': np.ones(dim, np.float32)}


def stats_of(observations: Array) -> Stats:
  """Empirical mean and standard deviation of raw observations [N, dim] (``fixed``)."""
  observations = np.asarray(observations, np.float64)
  return {'mean': observations.mean(0).astype(np.float32),
          'std': observations.std(0).astype(np.float32)}


def constant_coordinates_warning(stats: Stats) -> Optional[str]:
  """A warning naming the coordinates whose standard deviation is below MIN_STD in ``stats``
  (the demonstrations' under ``fixed``), or None: any deviation from the mean there is multiplied
  by 1 / MIN_STD (Ant-v5's contact forces, see gin/env/ant.gin)."""
  flat = np.flatnonzero(np.asarray(stats['std']) < MIN_STD)
  if not flat.size:
    return None
  shown = ', '.join(map(str, flat[:12])) + (', ...' if flat.size > 12 else '')
  return (f'{flat.size} of {len(stats["std"])} observation coordinates ({shown}) have a standard '
          f'deviation below {MIN_STD:g} in the demonstrations: under fixed normalization a '
          f'deviation from their mean there is multiplied by {1 / MIN_STD:g} for every network. '
          "Where the policy can leave those values, obs_normalization='online' (the statistics "
          "of the data the agent meets) or 'none' keeps them on the scale of the others.")


def normalize(stats: Stats, obs_with_flag: Array) -> Array:
  """Normalizes a batch of observations whose last coordinate is the absorbing flag."""
  obs, flag = obs_with_flag[..., :-1], obs_with_flag[..., -1:]
  normed = (obs - stats['mean']) / jnp.maximum(stats['std'], MIN_STD)
  return jnp.concatenate([normed, flag], axis=-1)


class RunningStats:
  """Running mean and variance of all observations seen so far (``online``).

  Batches are merged with Chan et al.'s parallel formula in float64, so the result equals
  the statistics of the concatenated data up to rounding.
  """

  def __init__(self, dim: int):
    self.count = 0
    self.mean = np.zeros(dim, np.float64)
    self.m2 = np.zeros(dim, np.float64)

  def update(self, batch: Array) -> None:
    batch = np.asarray(batch, np.float64).reshape(-1, self.mean.shape[0])
    n = batch.shape[0]
    if n == 0:
      return
    b_mean = batch.mean(0)
    b_m2 = ((batch - b_mean) ** 2).sum(0)
    total = self.count + n
    delta = b_mean - self.mean
    self.mean = self.mean + delta * n / total
    self.m2 = self.m2 + b_m2 + delta ** 2 * self.count * n / total
    self.count = total

  def stats(self) -> Stats:
    std = np.sqrt(self.m2 / max(self.count, 1))
    return {'mean': self.mean.astype(np.float32), 'std': std.astype(np.float32)}

  def state_dict(self) -> dict:
    return {'count': self.count, 'mean': self.mean, 'm2': self.m2}

  def load_state_dict(self, state: dict) -> None:
    """Restores ``state_dict``'s output; ValueError where it does not fit these statistics."""
    count, mean, m2 = state.get('count'), state.get('mean'), state.get('m2')
    if isinstance(count, bool) or not isinstance(count, (int, float)) or count < 0:
      raise ValueError(f'the running statistics\' count {count!r} is not a count')
    for name, v in (('mean', mean), ('m2', m2)):
      shape = np.shape(np.asarray(v))
      if shape != self.mean.shape:
        raise ValueError(f'the running statistics\' {name} has shape {shape}, this run\'s '
                         f'observations {self.mean.shape}')
    if np.any(np.asarray(m2) < 0):
      raise ValueError('the running statistics\' m2 (a sum of squares) is negative')
    self.count = int(count)
    self.mean = np.asarray(mean, np.float64)
    self.m2 = np.asarray(m2, np.float64)


class Normalizer:
  """The statistics a run normalizes with under C55 ``mode``: the identity (``none``), the
  demonstrations' (``fixed``, or the identity without demonstrations), or the running ones of
  every observation the agent has seen (``online``; the identity until there is one)."""

  def __init__(self, mode: str, obs_dim: int, demo_obs: Optional[Array] = None):
    if mode not in MODES:
      raise ValueError(f'Unknown obs_normalization {mode!r}; allowed: {MODES}')
    self.mode = mode
    self.running = RunningStats(obs_dim)
    self._identity = identity_stats(obs_dim)
    self._fixed = stats_of(demo_obs) if demo_obs is not None else None

  def stats(self) -> Stats:
    if self.mode == 'fixed' and self._fixed is not None:
      return self._fixed
    if self.mode == 'online' and self.running.count > 0:
      return self.running.stats()
    return self._identity

  def observe(self, observations: Array) -> None:
    """Raw observations [N, dim] the agent meets; they join the statistics under ``online``."""
    if self.mode == 'online':
      self.running.update(observations)
