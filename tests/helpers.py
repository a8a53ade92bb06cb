"""Shared test helpers: configurables built with registry defaults plus overrides; the metric
names the documentation defines."""
import json
import os
import re

import numpy as np

from ailgin import config, registry, types
from ailgin.discriminator import learner as discriminator
from ailgin.rl import networks, sac
from ailgin.study import processes


def registry_kwargs(configurable):
  """Parameter -> registry default for every choice consumed by ``configurable``."""
  out = {}
  for c in registry.CHOICES:
    for target in c.gin:
      cls, param = target.split('.')
      if cls == configurable:
        out[param] = c.default
  return out


def transition(obs, action, next_obs=None, reward=None, terminal=None, end=None, mask=None):
  """A Transition of the given fields; those not given are zeros of the batch shape
  (``next_obs``: ``obs``)."""
  zeros = np.zeros(np.shape(obs)[:-1], np.float32)
  pick = lambda x: zeros if x is None else x
  return types.Transition(action=action, end=pick(end), mask=mask,
                          next_obs=obs if next_obs is None else next_obs, obs=obs,
                          reward=pick(reward), terminal=pick(terminal))


def disc_config(**overrides):
  return discriminator.Discriminator(**{**registry_kwargs('Discriminator'), **overrides})


def sac_config(**overrides):
  return sac.SAC(**{**registry_kwargs('SAC'), **overrides})


def network_spec(**overrides):
  return networks.NetworkSpec(**{**registry_kwargs('NetworkSpec'), **overrides})


def documented_metrics():
  """The names docs/metrics.md defines: the first column of its tables."""
  with open(os.path.join(config.REPO_ROOT, 'docs', 'metrics.md')) as f:
    return set(re.findall(r'^\| `(\w+)` \|', f.read(), re.M))


def undocumented_metrics(workdir):
  """The names a run's train.jsonl, eval.jsonl and result.json use that docs/metrics.md does not
  define."""
  names = set()
  for log in ('train.jsonl', 'eval.jsonl'):
    with open(os.path.join(workdir, log)) as f:
      for line in f:
        names |= set(json.loads(line))
  with open(os.path.join(workdir, 'result.json')) as f:
    names |= set(json.load(f))
  return names - documented_metrics()


def runs_started_by(pid):
  """PIDs of the live processes whose environment names ``pid`` as their sweep parent."""
  found = []
  for entry in os.listdir('/proc'):
    try:
      with open(f'/proc/{entry}/environ', 'rb') as f:
        if f'{processes.PARENT_PID_ENV}={pid}'.encode() in f.read().split(b'\0'):
          with open(f'/proc/{entry}/stat') as st:
            if st.read().split()[2] != 'Z':
              found.append(int(entry))
    except (OSError, ValueError):
      continue
  return found
