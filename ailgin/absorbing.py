"""The absorbing state of DAC (C32), applied identically to demonstrations and agent data.

Every observation gets one extra coordinate, the absorbing indicator: 0 for ordinary states,
1 for the absorbing state, whose other coordinates are all zeros. With the absorbing state on,
a terminal transition s -a-> s' becomes a non-terminal transition s -a-> absorbing, followed by
absorbing -0-> absorbing (zero action), also non-terminal. Time-limit truncation is not
termination and is left unchanged. With it off, the indicator column is zero and terminal
transitions stay terminal.

The absorbing state has one action, zero, the action of its self-transition. The off-policy
learners therefore bootstrap from Q(absorbing, 0) (no sampled action, no entropy term), and
train their policies on ordinary states only (``zero_action_at_absorbing``, ``ordinary_mean``),
as DAC's own TD3 does. A policy that picked the bootstrap action at the absorbing state would
query the critic at actions it has never been trained on there, and a deterministic actor
trained to maximize Q(absorbing, .) finds an overestimated one: falling then pays.
The network inputs of the absorbing state are normalized like any observation's
(``ailgin.normalization``).
"""
from typing import Dict
import jax.numpy as jnp
import numpy as np
from ailgin.types import Array


def add_flag(obs: Array) -> np.ndarray:
  obs = np.asarray(obs, np.float32)
  return np.concatenate([obs, np.zeros(obs.shape[:-1] + (1,), np.float32)], axis=-1)


def absorbing_obs(obs_dim: int) -> np.ndarray:
  """The absorbing observation (with indicator) for raw observations of size ``obs_dim``."""
  state = np.zeros(obs_dim + 1, np.float32)
  state[-1] = 1.0
  return state


def process(obs: Array, actions: Array, next_obs: Array, terminals: Array,
            explicit_absorbing_state: bool) -> Dict[str, np.ndarray]:
  """Turns raw transitions into (obs, action, next_obs, terminal) with the indicator column.

  Args: arrays with a leading transition axis; ``terminals`` is true where the environment
  terminated (not truncated). Returns a dict of float32 arrays, with two transitions in place of
  each terminal one when ``explicit_absorbing_state``.
  """
  obs_f, next_f = add_flag(obs), add_flag(next_obs)
  actions = np.asarray(actions, np.float32)
  terminals = np.asarray(terminals, bool)
  if not explicit_absorbing_state or not terminals.any():
    return {'obs': obs_f, 'action': actions, 'next_obs': next_f,
            'terminal': terminals.astype(np.float32)}
  absorbing = absorbing_obs(obs_f.shape[-1] - 1)
  next_f = next_f.copy()
  next_f[terminals] = absorbing
  n_term = int(terminals.sum())
  extra_obs = np.tile(absorbing, (n_term, 1))
  extra_act = np.zeros((n_term, actions.shape[-1]), np.float32)
  # Insert each absorbing->absorbing transition right after its terminal transition.
  order = np.argsort(np.concatenate([np.arange(len(obs_f)), np.flatnonzero(terminals) + 0.5]),
                     kind='stable')
  cat = lambda a, b: np.concatenate([a, b])[order]
  return {'obs': cat(obs_f, extra_obs), 'action': cat(actions, extra_act),
          'next_obs': cat(next_f, extra_obs),
          'terminal': np.zeros(len(order), np.float32)}


def zero_action_at_absorbing(actions: Array, obs: Array) -> Array:
  """``actions`` [..., A] with those at absorbing observations ``obs`` [..., D+1] set to zero."""
  return actions * (1.0 - obs[..., -1:])


def ordinary_mean(values: Array, obs: Array) -> Array:
  """Mean of ``values`` [...] over the ordinary (non-absorbing) observations ``obs``; 0 if none."""
  weights = 1.0 - obs[..., -1]
  return jnp.sum(weights * values) / jnp.maximum(jnp.sum(weights), 1.0)
