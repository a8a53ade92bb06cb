"""Flax networks of the agent: MLPs, the tanh-Gaussian policy, twin critics (C1-C5)."""
import dataclasses
from typing import Any, Callable, Optional, Sequence, Tuple

import flax.linen as nn
import gin
import jax
import jax.numpy as jnp
from ailgin.types import Array, Params

ACTIVATIONS = {
    'relu': nn.relu,
    'tanh': nn.tanh,
    'elu': nn.elu,
    'leaky_relu': nn.leaky_relu,
    'sigmoid': nn.sigmoid,
    'swish': nn.swish,
}


def activation_fn(name: str) -> Callable:
  if name not in ACTIVATIONS:
    raise ValueError(f'Unknown activation {name!r}; allowed: {sorted(ACTIVATIONS)}')
  return ACTIVATIONS[name]


@gin.configurable
@dataclasses.dataclass(frozen=True)
class NetworkSpec:
  """Policy and critic architectures (C1-C5): hidden layers, widths, activation.

  ``critic_layer_norm`` is not a paper choice (the paper's critics are plain MLPs): layer
  normalization of each critic hidden layer before its activation (Ba et al., 2016), for RL
  experts whose critics diverge without it (launch/expert_humanoid.gin).
  """
  num_policy_layers: int
  policy_layer_size: int
  num_critic_layers: int
  critic_layer_size: int
  activation: str
  critic_layer_norm: bool = False

  def critic_mlp(self, out: int, name: Optional[str] = None) -> nn.Module:
    """The MLP of a critic (Q or V) with ``out`` outputs."""
    return MLP([self.critic_layer_size] * self.num_critic_layers, out,
               activation_fn(self.activation), self.critic_layer_norm, name=name)


class MLP(nn.Module):
  hidden: Sequence[int]
  out: int
  activation: Callable = nn.relu
  layer_norm: bool = False  # LayerNorm (learned scale and offset) after each hidden Dense.

  @nn.compact
  def __call__(self, x):
    for width in self.hidden:
      x = nn.Dense(width)(x)
      x = self.activation(nn.LayerNorm()(x) if self.layer_norm else x)
    return nn.Dense(self.out)(x)


LOG_2 = jnp.log(2.0)


class TanhGaussian:
  """tanh(N(mu, softplus(rho) + 0.001)) as in the paper (App. C.1): a batch of distributions."""

  def __init__(self, mu: Array, rho: Array):
    self.mu = mu
    self.std = jax.nn.softplus(rho) + 0.001

  def sample_pre_tanh(self, key: Array) -> Array:
    return self.mu + self.std * jax.random.normal(key, self.mu.shape)

  def log_prob_pre_tanh(self, u: Array) -> Array:
    """log density of a = tanh(u), with the change of variables of tanh."""
    z = (u - self.mu) / self.std
    normal_logp = -0.5 * z ** 2 - jnp.log(self.std) - 0.5 * jnp.log(2 * jnp.pi)
    # log(1 - tanh(u)^2) computed stably.
    log_det = 2.0 * (LOG_2 - u - jax.nn.softplus(-2.0 * u))
    return jnp.sum(normal_logp - log_det, axis=-1)

  def sample_and_log_prob(self, key: Array) -> Tuple[Array, Array]:
    u = self.sample_pre_tanh(key)
    return jnp.tanh(u), self.log_prob_pre_tanh(u)

  def log_prob(self, actions: Array) -> Array:
    clipped = jnp.clip(actions, -1.0 + 1e-6, 1.0 - 1e-6)
    return self.log_prob_pre_tanh(jnp.arctanh(clipped))

  def mode(self) -> Array:
    return jnp.tanh(self.mu)


def tanh_gaussian_act(dist: TanhGaussian, key: Array, behavior: str) -> Array:
  """C29: ``stochastic`` samples, ``mode`` is tanh(mu), ``average`` the mean of 5 samples."""
  if behavior == 'mode':
    return dist.mode()
  if behavior == 'stochastic':
    return dist.sample_and_log_prob(key)[0]
  if behavior == 'average':
    keys = jax.random.split(key, 5)
    return jnp.mean(jnp.stack([dist.sample_and_log_prob(k)[0] for k in keys]), axis=0)
  raise ValueError(f'Unknown eval_behavior_policy_type {behavior!r}; '
                   "allowed: 'stochastic', 'mode', 'average'")


class TanhGaussianPolicy:
  """The policy side of a learner whose ``self.policy`` is a ``Policy`` (SAC, PPO)."""
  policy: Any

  def dist(self, policy_params: Params, obs: Array) -> TanhGaussian:
    return TanhGaussian(*self.policy.apply(policy_params, obs))

  def mode(self, policy_params: Params, obs: Array) -> Array:
    """The deterministic action (the mode), what behavior cloning fits."""
    return self.dist(policy_params, obs).mode()

  def log_prob(self, policy_params: Params, obs: Array, actions: Array) -> Array:
    return self.dist(policy_params, obs).log_prob(actions)

  def act(self, policy_params: Params, obs: Array, key: Array, behavior: str) -> Array:
    """Actions for a batch of (normalized) observations; ``behavior`` is C29's value."""
    return tanh_gaussian_act(self.dist(policy_params, obs), key, behavior)


class Policy(nn.Module):
  """Maps observations to (mu, rho) of a tanh-Gaussian over ``action_dim`` actions."""
  action_dim: int
  spec: NetworkSpec

  @nn.compact
  def __call__(self, obs):
    hidden = [self.spec.policy_layer_size] * self.spec.num_policy_layers
    out = MLP(hidden, 2 * self.action_dim, activation_fn(self.spec.activation))(obs)
    mu, rho = jnp.split(out, 2, axis=-1)
    return mu, rho


class TwinCritic(nn.Module):
  """Two independent Q(s, a) networks; returns an array of shape [2, batch]."""
  spec: NetworkSpec

  @nn.compact
  def __call__(self, obs, actions):
    x = jnp.concatenate([obs, actions], axis=-1)
    return jnp.stack([self.spec.critic_mlp(1, f'q{i}')(x)[..., 0] for i in range(2)])
