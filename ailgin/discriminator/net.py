"""The discriminator network (C35-C39, C41, spectral normalization, dropout)."""
from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
from ailgin.types import Array

INPUTS = ('s', 'sa', 'ss', 'sas')


def lecun_uniform_scaled(scale: float) -> Callable:
  base = nn.initializers.lecun_uniform()
  return lambda key, shape, dtype=jnp.float32: scale * base(key, shape, dtype)


def _l2_normalize(x):
  return x / (jnp.linalg.norm(x) + 1e-12)


class SpectralDense(nn.Module):
  """Dense layer whose kernel W is used as W / sigma(W) when ``spectral_norm`` is on.

  sigma(W) is the top singular value estimated by one power-iteration step per call; the
  iteration vector ``u`` lives in the ``spectral`` collection and is kept across steps
  (updated only when ``update_stats``).
  """
  features: int
  kernel_init: Callable = nn.initializers.lecun_uniform()
  spectral_norm: bool = False

  @nn.compact
  def __call__(self, x, update_stats=False):
    kernel = self.param('kernel', self.kernel_init, (x.shape[-1], self.features))
    bias = self.param('bias', nn.initializers.zeros, (self.features,))
    if self.spectral_norm:
      u_var = self.variable('spectral', 'u', lambda: _l2_normalize(
          jax.random.normal(self.make_rng('params'), (self.features,))))
      u = u_var.value
      w = jax.lax.stop_gradient(kernel)
      v = _l2_normalize(w @ u)
      u_new = _l2_normalize(w.T @ v)
      sigma = v @ kernel @ u_new
      if update_stats and not self.is_initializing():
        u_var.value = u_new
      kernel = kernel / sigma
    return x @ kernel + bias


class DiscriminatorMLP(nn.Module):
  """MLP with ``num_layers`` hidden layers of ``width``; a scalar output per sample."""
  num_layers: int
  width: int
  activation: Callable
  last_layer_init_scale: float
  spectral_norm: bool
  dropout_input_rate: float
  dropout_hidden_rate: float

  @nn.compact
  def __call__(self, x, train=False):
    dense_kw = dict(spectral_norm=self.spectral_norm)
    x = nn.Dropout(self.dropout_input_rate, deterministic=not train)(x)
    for _ in range(self.num_layers):
      x = self.activation(SpectralDense(self.width, **dense_kw)(x, update_stats=train))
      x = nn.Dropout(self.dropout_hidden_rate, deterministic=not train)(x)
    last = SpectralDense(1, kernel_init=lecun_uniform_scaled(self.last_layer_init_scale),
                         **dense_kw)
    return last(x, update_stats=train)[..., 0]


def select_inputs(kind: str, obs: Array, action: Array, next_obs: Array) -> Array:
  parts = {'s': [obs], 'sa': [obs, action], 'ss': [obs, next_obs], 'sas': [obs, action, next_obs]}
  return jnp.concatenate(parts[kind], axis=-1)


class DiscriminatorNet(nn.Module):
  """f(s, a, s') of the paper; with ``airl_shaping`` f = g(.) + discount * h(s') - h(s)."""
  input_kind: str
  mlp_kwargs: dict
  airl_shaping: bool
  discount: float

  @nn.compact
  def __call__(self, obs, action, next_obs, train=False):
    g = DiscriminatorMLP(**self.mlp_kwargs, name='g')
    f = g(select_inputs(self.input_kind, obs, action, next_obs), train)
    if self.airl_shaping:
      h = DiscriminatorMLP(**self.mlp_kwargs, name='h')
      # One call on [s; s'] so both share the same dropout masks' distribution and SN state.
      both = h(jnp.concatenate([obs, next_obs], axis=0), train)
      h_s, h_next = jnp.split(both, 2, axis=0)
      f = f + self.discount * h_next - h_s
    return f
