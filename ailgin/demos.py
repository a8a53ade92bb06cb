"""Demonstrations: the ailgin HDF5 format, loading, selection and subsampling.

File layout (HDF5, written by ``save``):

  /                       attrs: format='ailgin-demonstrations', format_version=1, task, source
                          ('rl_expert' or 'human'), command, expert_checkpoint, seed, returns
  /trajectories/000000/   observations [T, obs], actions [T, act], rewards [T],
                          terminations [T] (bool), truncations [T] (bool), next_observations [T, obs]
  /trajectories/000001/   ...
"""
import json
import os
import tempfile

import gin
import h5py
import numpy as np

FORMAT = 'ailgin-demonstrations'
FIELDS = ('observations', 'actions', 'rewards', 'terminations', 'truncations', 'next_observations')


class DemonstrationError(ValueError):
  """A missing, corrupt or mismatched demonstration file."""


def save(path, trajectories, metadata):
  """Writes ``trajectories`` (list of dicts of FIELDS) and ``metadata`` atomically to ``path``."""
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix='.tmp')
  os.close(fd)
  os.chmod(tmp, 0o644)
  with h5py.File(tmp, 'w') as f:
    f.attrs['format'] = FORMAT
    f.attrs['format_version'] = 1
    for k, v in metadata.items():
      f.attrs[k] = json.dumps(v) if isinstance(v, (list, dict)) else v
    group = f.create_group('trajectories')
    for i, traj in enumerate(trajectories):
      g = group.create_group(f'{i:06d}')
      for field in FIELDS:
        g.create_dataset(field, data=np.asarray(traj[field]), compression='gzip')
  os.replace(tmp, path)


def load(path, obs_dim=None, action_dim=None):
  """Reads all trajectories of an ailgin file, checking shapes and values."""
  if not os.path.isfile(path):
    raise DemonstrationError(f'Demonstration file {path!r} does not exist.')
  try:
    f = h5py.File(path, 'r')
  except OSError as e:
    raise DemonstrationError(f'Demonstration file {path!r} is not a readable HDF5 file: {e}') from e
  with f:
    if f.attrs.get('format') != FORMAT or 'trajectories' not in f:
      raise DemonstrationError(f'{path!r} is not an ailgin demonstration file '
                               f'(attribute format={f.attrs.get("format")!r}).')
    metadata = {k: (v.item() if hasattr(v, 'item') else v) for k, v in f.attrs.items()}
    trajectories = []
    for name in sorted(f['trajectories']):
      g = f['trajectories'][name]
      missing = [k for k in FIELDS if k not in g]
      if missing:
        raise DemonstrationError(f'{path!r}: trajectory {name} lacks {missing}.')
      traj = {k: g[k][()] for k in FIELDS}
      _check(path, name, traj, obs_dim, action_dim)
      trajectories.append(traj)
  if not trajectories:
    raise DemonstrationError(f'{path!r} holds no trajectories.')
  return trajectories, metadata


def _check(path, name, traj, obs_dim, action_dim):
  n = len(traj['actions'])
  if n == 0:
    raise DemonstrationError(f'{path!r}: trajectory {name} is empty.')
  for k in FIELDS:
    if len(traj[k]) != n:
      raise DemonstrationError(f'{path!r}: trajectory {name} has {len(traj[k])} {k} but {n} actions.')
    if np.issubdtype(traj[k].dtype, np.floating) and not np.all(np.isfinite(traj[k])):
      raise DemonstrationError(f'{path!r}: trajectory {name} has non-finite {k}.')
  if obs_dim is not None and traj['observations'].shape[-1] != obs_dim:
    raise DemonstrationError(f'{path!r}: observations have size {traj["observations"].shape[-1]}, '
                             f'the task has {obs_dim}.')
  if action_dim is not None and traj['actions'].shape[-1] != action_dim:
    raise DemonstrationError(f'{path!r}: actions have size {traj["actions"].shape[-1]}, '
                             f'the task has {action_dim}.')


@gin.configurable
def select(trajectories, rng, num_demonstrations=11, subsampling=20):
  """The first ``num_demonstrations`` trajectories, keeping every ``subsampling``-th transition.

  Each trajectory gets its own random offset in [0, subsampling), as in GAIL and DAC. Returns
  flat arrays (obs, action, next_obs, terminal, reward) of the kept transitions.
  """
  if num_demonstrations > len(trajectories):
    raise DemonstrationError(f'{num_demonstrations} demonstrations requested, the file has '
                             f'{len(trajectories)}.')
  parts = []
  for traj in trajectories[:num_demonstrations]:
    offset = int(rng.integers(0, subsampling))
    idx = np.arange(offset, len(traj['actions']), subsampling)
    parts.append({'obs': traj['observations'][idx], 'action': traj['actions'][idx],
                  'next_obs': traj['next_observations'][idx],
                  'terminal': traj['terminations'][idx], 'reward': traj['rewards'][idx]})
  return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
