"""Shared test helpers: configurables built with registry defaults plus overrides."""
from ailgin import registry
from ailgin.discriminator import learner as discriminator
from ailgin.rl import networks, sac


def registry_kwargs(configurable):
  """Parameter -> registry default for every choice consumed by ``configurable``."""
  out = {}
  for c in registry.CHOICES:
    for target in c.gin:
      cls, param = target.split('.')
      if cls == configurable:
        out[param] = c.default
  return out


def disc_config(**overrides):
  return discriminator.Discriminator(**{**registry_kwargs('Discriminator'), **overrides})


def sac_config(**overrides):
  return sac.SAC(**{**registry_kwargs('SAC'), **overrides})


def network_spec(**overrides):
  return networks.NetworkSpec(**{**registry_kwargs('NetworkSpec'), **overrides})
