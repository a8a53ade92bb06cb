"""Demonstrations: the ailgin HDF5 format, D4RL and Minari loaders, selection and subsampling.

``load`` reads any of the three sources into the same list of trajectories (dicts of FIELDS):
  * the ailgin format below (``save`` writes it);
  * D4RL-style HDF5 files: flat ``observations``, ``actions``, ``rewards``, ``terminals`` and
    ``timeouts`` arrays (optionally ``next_observations``), split into trajectories after each
    terminal or timeout, as D4RL's ``door-human-v0`` or ``hammer-expert-v0`` files. Without
    ``next_observations`` the next observation is the following row, and the last row of each
    trajectory (which has none) is dropped;
  * Minari datasets: a local dataset directory (the one holding ``data/``), read with ``minari``.

File layout (HDF5, written by ``save``):

  /                       attrs: format='ailgin-demonstrations', format_version=1, task, source
                          ('rl_expert' or 'human'), command, expert_checkpoint, expert_command,
                          expert_env_steps, seed, returns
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


def _attr(value):
  """An attribute as ``save`` was given it (lists and dicts are stored as JSON text)."""
  value = value.item() if hasattr(value, 'item') else value
  if isinstance(value, str) and value[:1] in '[{':
    return json.loads(value)
  return value


D4RL_KEYS = ('observations', 'actions', 'rewards', 'terminals', 'timeouts')


def load(path, obs_dim=None, action_dim=None):
  """Reads all trajectories of an ailgin file, a D4RL file or a Minari dataset directory.

  Checks every trajectory (lengths, finite values, the task's observation and action sizes) and
  returns (trajectories, metadata).
  """
  if os.path.isdir(path):
    trajectories, metadata = _load_minari(path)
  elif not os.path.isfile(path):
    raise DemonstrationError(
        f'Demonstration file {path!r} does not exist. Bind `demonstrations` to an ailgin, D4RL or '
        'Minari dataset, or make one with ailgin-expert and ailgin-demos (see the README).')
  else:
    try:
      f = h5py.File(path, 'r')
    except OSError as e:
      raise DemonstrationError(f'Demonstration file {path!r} is not a readable HDF5 file: {e}') from e
    with f:
      if f.attrs.get('format') == FORMAT and 'trajectories' in f:
        trajectories, metadata = _load_ailgin(path, f)
      elif all(k in f for k in D4RL_KEYS):
        trajectories, metadata = _load_d4rl(f), {'source_format': 'd4rl'}
      else:
        raise DemonstrationError(
            f'{path!r} is neither an ailgin demonstration file (attribute format='
            f'{f.attrs.get("format")!r}) nor a D4RL file (it lacks '
            f'{[k for k in D4RL_KEYS if k not in f]}).')
  for i, traj in enumerate(trajectories):
    _check(path, str(i), traj, obs_dim, action_dim)
  if not trajectories:
    raise DemonstrationError(f'{path!r} holds no trajectories.')
  return trajectories, metadata


def _load_ailgin(path, f):
  metadata = {k: _attr(v) for k, v in f.attrs.items()}
  trajectories = []
  for name in sorted(f['trajectories']):
    g = f['trajectories'][name]
    missing = [k for k in FIELDS if k not in g]
    if missing:
      raise DemonstrationError(f'{path!r}: trajectory {name} lacks {missing}.')
    trajectories.append({k: g[k][()] for k in FIELDS})
  return trajectories, metadata


def _load_d4rl(f):
  data = {k: f[k][()] for k in D4RL_KEYS}
  n = len(data['actions'])
  has_next = 'next_observations' in f
  nxt = f['next_observations'][()] if has_next else None
  ends = np.flatnonzero(np.logical_or(data['terminals'], data['timeouts']))
  if len(ends) == 0 or ends[-1] != n - 1:
    ends = np.append(ends, n - 1)  # An unfinished last trajectory ends with the data.
  trajectories, start = [], 0
  for end in ends:
    idx = np.arange(start, end + 1)
    start = end + 1
    if has_next:
      next_obs = nxt[idx]
    else:
      idx = idx[:-1]
      next_obs = data['observations'][idx + 1]
    if len(idx) == 0:
      continue
    trajectories.append({
        'observations': data['observations'][idx], 'actions': data['actions'][idx],
        'rewards': data['rewards'][idx], 'terminations': data['terminals'][idx].astype(bool),
        'truncations': data['timeouts'][idx].astype(bool), 'next_observations': next_obs})
    if not has_next:  # The dropped last row carried the trajectory's end.
      trajectories[-1]['truncations'][-1] = True
  return trajectories


def _load_minari(path):
  try:
    import minari  # pylint: disable=import-outside-toplevel
  except ImportError as e:
    raise DemonstrationError(f'{path!r} is a directory (a Minari dataset?); reading it needs '
                             "the minari package: pip install -e '.[minari]'") from e
  data_path = os.path.join(path, 'data') if os.path.isdir(os.path.join(path, 'data')) else path
  try:
    dataset = minari.MinariDataset(data_path)
  except Exception as e:  # minari raises several types for a bad directory.
    raise DemonstrationError(f'{path!r} is not a readable Minari dataset: {e}') from e
  trajectories = []
  for ep in dataset.iterate_episodes():
    obs = np.asarray(ep.observations)
    trajectories.append({
        'observations': obs[:-1], 'actions': np.asarray(ep.actions),
        'rewards': np.asarray(ep.rewards), 'terminations': np.asarray(ep.terminations, bool),
        'truncations': np.asarray(ep.truncations, bool), 'next_observations': obs[1:]})
  return trajectories, {'source_format': 'minari', 'dataset_id': dataset.spec.dataset_id}


def _check(path, name, traj, obs_dim, action_dim):
  n = len(traj['actions'])
  if n == 0:
    raise DemonstrationError(f'{path!r}: trajectory {name} is empty.')
  if traj['observations'].ndim != 2 or traj['actions'].ndim != 2:
    raise DemonstrationError(f'{path!r}: trajectory {name} needs 2-D observations and actions.')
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

  Each trajectory gets its own random offset in [0, subsampling), as in GAIL and DAC, and its
  terminal transition, like any other, is kept only where it lies on that grid (Sec. 2: "every
  20th state-action pair"; App. C's absorbing-state processing then applies to the kept ones).
  Kept whatever the offset, a terminal transition would stand for ``subsampling`` times as many
  of the expert's steps as its neighbours: the demonstrations would say the expert terminates
  ``subsampling`` times as often as it does, and with the absorbing state (C32) the
  discriminator would pay the agent for it (on Hopper-v5, whose 11 demonstrations end in 2
  falls in 10,636 steps, the absorbing state's reward rose above the agent's living reward and
  the agent learned to fall within 10-13 steps). Returns flat arrays (obs, action, next_obs,
  terminal, reward) of the kept transitions.
  """
  if num_demonstrations > len(trajectories):
    raise DemonstrationError(f'{num_demonstrations} demonstrations requested, the file has '
                             f'{len(trajectories)}.')
  parts = []
  for traj in trajectories[:num_demonstrations]:
    idx = np.arange(int(rng.integers(0, subsampling)), len(traj['actions']), subsampling)
    parts.append({'obs': traj['observations'][idx], 'action': traj['actions'][idx],
                  'next_obs': traj['next_observations'][idx],
                  'terminal': traj['terminations'][idx], 'reward': traj['rewards'][idx]})
  return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
