"""A FIFO transition store sampled uniformly over its most recent ``window`` entries.

The RL replay (C28) and the discriminator's replay of policy transitions (C43) see the same
stream of agent transitions and differ only in how many recent ones they keep, so one store
of capacity max(C28, C43) serves both: each samples uniformly from its own window.
"""
from typing import Sequence
import numpy as np

from ailgin.types import STORED, Transition


class FifoReplay:
  """Transitions (ailgin.types) of ``obs_dim``-sized observations (absorbing indicator
  included) and ``action_dim``-sized actions, float32; ``data`` holds them by field."""

  def __init__(self, capacity: int, obs_dim: int, action_dim: int):
    self.capacity = int(capacity)
    shapes = {'obs': (obs_dim,), 'next_obs': (obs_dim,), 'action': (action_dim,)}
    self.data = {k: np.zeros((self.capacity,) + shapes.get(k, ()), np.float32) for k in STORED}
    self.next_index = 0  # Total number of transitions ever added.

  def __len__(self):
    return min(self.next_index, self.capacity)

  def add(self, transitions: Transition) -> None:
    n = len(transitions.obs)
    idx = (self.next_index + np.arange(n)) % self.capacity
    for k in STORED:
      self.data[k][idx] = getattr(transitions, k)
    self.next_index += n

  def sample(self, rng: np.random.Generator, shape: Sequence[int], window: int) -> Transition:
    """Uniform sample of ``shape`` transitions from the last ``window`` added."""
    size = min(len(self), int(window))
    if size == 0:
      raise ValueError('cannot sample from an empty replay')
    offsets = rng.integers(0, size, size=shape)
    idx = (self.next_index - 1 - offsets) % self.capacity
    return Transition(mask=None, **{k: v[idx] for k, v in self.data.items()})

  def sample_sequences(self, rng: np.random.Generator, shape: Sequence[int], window: int,
                       n: int) -> Transition:
    """Windows of ``n`` consecutive transitions starting uniformly in the last ``window``.

    Returns fields of shape ``shape + (n,) + field shape`` and ``mask``: true for the steps
    before the window leaves its episode (the step carrying ``end`` is the last one kept)
    or runs past the newest transition.
    """
    size = min(len(self), int(window))
    if size == 0:
      raise ValueError('cannot sample from an empty replay')
    start = self.next_index - 1 - rng.integers(0, size, size=shape)
    absolute = start[..., None] + np.arange(n)
    out = {k: v[absolute % self.capacity] for k, v in self.data.items()}
    end = out['end']
    ended_before = np.cumsum(end, axis=-1) - end > 0
    return Transition(mask=((absolute < self.next_index) & ~ended_before).astype(np.float32),
                      **out)

  def state_dict(self) -> dict:
    n = len(self)
    idx = (self.next_index - n + np.arange(n)) % self.capacity  # Oldest first.
    return {'next_index': self.next_index, 'data': {k: v[idx] for k, v in self.data.items()}}

  def load_state_dict(self, state: dict) -> None:
    """Restores ``state_dict``'s output; ValueError where it does not fit this replay."""
    data, next_index = state.get('data'), state.get('next_index')
    if not isinstance(data, dict) or set(data) != set(self.data):
      raise ValueError(f'the replay has fields {sorted(data or ())}, this run {sorted(self.data)}')
    n = len(next(iter(data.values())))
    if isinstance(next_index, bool) or not isinstance(next_index, int) or not n <= next_index:
      raise ValueError(f'the replay\'s next_index {next_index!r} is not an integer >= its '
                       f'{n} transitions')
    if n > self.capacity:
      raise ValueError(f'the replay holds {n} transitions, more than its capacity {self.capacity}')
    if n < self.capacity and next_index != n:  # It keeps every transition until it is full.
      raise ValueError(f'the replay\'s next_index {next_index} is not its {n} transitions (it '
                       f'is not full: {self.capacity})')
    for k, v in data.items():
      want = (n,) + self.data[k].shape[1:]
      if np.shape(v) != want or np.asarray(v).dtype != self.data[k].dtype:
        raise ValueError(f'the replay\'s {k} is {np.asarray(v).dtype} of shape {np.shape(v)}, '
                         f'this run stores {self.data[k].dtype} of shape {want}')
    start = state['next_index'] - n
    idx = (start + np.arange(n)) % self.capacity
    for k, v in state['data'].items():
      self.data[k][idx] = v
    self.next_index = int(state['next_index'])
