"""Demonstrations: the ailgin HDF5 format, D4RL and Minari loaders, selection and subsampling.

``load`` reads any of the three sources into the same list of trajectories (dicts of FIELDS):
  * the ailgin format below (``save`` writes it);
  * D4RL-style HDF5 files: flat ``observations``, ``actions``, ``rewards``, ``terminals`` and
    ``timeouts`` arrays (optionally ``next_observations``), split into trajectories after each
    terminal or timeout, as D4RL's ``door-human-v0`` or ``hammer-expert-v0`` files. Without
    ``next_observations`` the next observation is the following row; the last row of a
    trajectory cut by a timeout (which has none) is dropped, while a terminal last row is kept,
    its next observation set to its own (unknown; under C32 the absorbing state replaces it);
  * Minari datasets: a dataset id (``mypkg/pointmass-expert-v0``: a local dataset of minari's
    dataset directory, else downloaded by minari) or a dataset directory (the one holding
    ``data/``).

Actions: the ailgin format holds the policy's actions, in [-1, 1] (``envs.RescaleAction``);
D4RL and Minari files hold the environment's, which ``load`` maps into [-1, 1] with the task's
action bounds, refusing actions outside them.

File layout (HDF5, written by ``save``):

  /                       attrs: format='ailgin-demonstrations', format_version=1, task, source
                          ('rl_expert' or 'human'), command, expert_checkpoint, expert_command,
                          expert_env_steps, seed, returns
  /trajectories/000000/   observations [T, obs], actions [T, act], rewards [T],
                          terminations [T] (bool), truncations [T] (bool),
                          next_observations [T, obs]
  /trajectories/000001/   ...
"""
import json
import os
import tempfile
from typing import List, Optional, Sequence, Tuple

import gin
import h5py
import numpy as np

FORMAT = 'ailgin-demonstrations'
FIELDS = ('observations', 'actions', 'rewards', 'terminations', 'truncations', 'next_observations')


class DemonstrationError(ValueError):
  """A missing, corrupt or mismatched demonstration file."""


def save(path: str, trajectories: Sequence[dict], metadata: dict) -> None:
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


def load(path: str, obs_dim: Optional[int] = None, action_dim: Optional[int] = None,
         action_bounds: Optional[tuple] = None) -> Tuple[List[dict], dict]:
  """Reads all trajectories of an ailgin file, a D4RL file or a Minari dataset (id or directory).

  Checks every trajectory (lengths, finite values, the task's observation and action sizes);
  with ``action_bounds`` (the task's (low, high)), maps the actions of D4RL and Minari data into
  [-1, 1] and checks that every action lies within the bounds. Returns (trajectories, metadata).
  """
  if os.path.isdir(path):
    trajectories, metadata = _load_minari(path)
  elif not os.path.isfile(path):
    if _is_minari_id(path):
      trajectories, metadata = _load_minari(path, dataset_id=path)
    else:
      raise DemonstrationError(
          f'Demonstration file {path!r} does not exist. Bind `demonstrations` to an ailgin or '
          'D4RL file, a Minari dataset id or directory, or make one with ailgin-demos (see '
          'docs/your-own-task.md).')
  else:
    try:
      f = h5py.File(path, 'r')
    except OSError as e:
      raise DemonstrationError(
          f'Demonstration file {path!r} is not a readable HDF5 file: {e}') from e
    with f:
      if f.attrs.get('format') == FORMAT and 'trajectories' in f:
        trajectories, metadata = _load_ailgin(path, f)
      elif all(k in f for k in D4RL_KEYS):
        trajectories, metadata = _load_d4rl(f, path), {'source_format': 'd4rl'}
      else:
        raise DemonstrationError(
            f'{path!r} is neither an ailgin demonstration file (attribute format='
            f'{f.attrs.get("format")!r}) nor a D4RL file (it lacks '
            f'{[k for k in D4RL_KEYS if k not in f]}).')
  if not trajectories:
    raise DemonstrationError(f'{path!r} holds no trajectories.')
  for i, traj in enumerate(trajectories):
    _check(path, str(i), traj, obs_dim, action_dim)
  if action_bounds is not None:
    _to_unit_actions(path, trajectories, metadata.get('source_format', FORMAT), *action_bounds)
  return trajectories, metadata


def _is_minari_id(path):
  """A Minari dataset id: "[namespace/]name-vN", no file extension."""
  base = path.rsplit('/', 1)[-1]
  return not os.path.splitext(base)[1] and '-v' in base and base.rsplit('-v', 1)[1].isdigit()


def _to_unit_actions(path, trajectories, source, low, high):
  """Maps D4RL and Minari actions (the environment's) into [-1, 1]; checks every action lies
  within the bounds (a float tolerance of 1e-5 of the range), whichever the source."""
  low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
  unit = source == FORMAT  # The ailgin format holds the policy's actions already.
  lo, hi = (-1.0, 1.0) if unit else (low, high)
  tol = 1e-5 * (np.asarray(hi) - np.asarray(lo))
  actions = np.concatenate([t['actions'] for t in trajectories]).astype(np.float64)
  outside = (actions < lo - tol) | (actions > hi + tol)
  if outside.any():
    bounds = ('[-1, 1] (the policy\'s actions)' if unit else
              f'the task\'s bounds (low {low.tolist()}, high {high.tolist()})')
    raise DemonstrationError(
        f'{path!r}: {int(outside.sum())} of {outside.size} action values '
        f'({int(outside.any(1).sum())} of {len(actions)} transitions) lie outside {bounds}; the '
        'agent acts in [-1, 1] mapped onto the task\'s bounds and could not take them.')
  if not unit and not (np.all(low == -1.0) and np.all(high == 1.0)):  # Else the identity.
    for t in trajectories:
      t['actions'] = np.clip(2.0 * (t['actions'] - low) / (high - low) - 1.0, -1.0, 1.0
                             ).astype(np.float32)


MIN_TRANSITIONS = 200  # Fewer kept expert transitions than this get a warning.


def selection_warnings(trajectories: Sequence[dict], kept: dict, num_demonstrations: int,
                       subsampling: int) -> List[str]:
  """What ``select`` left that a user should know: few transitions, or, where at least half the
  trajectories end in a termination (a task of reaching a goal), none of those terminal
  transitions (the discriminator then never sees an episode end)."""
  used = trajectories[:num_demonstrations]
  steps = sum(len(t['actions']) for t in used)
  terminals = int(sum(np.sum(t['terminations']) for t in used))
  out = []
  if len(kept['obs']) < MIN_TRANSITIONS:
    out.append(f'{len(kept["obs"])} expert transitions kept ({len(used)} trajectories of '
               f'{steps} steps in all, every {subsampling}th): fewer than {MIN_TRANSITIONS}; '
               'bind num_demonstrations or subsampling (e.g. subsampling = 1) to keep more')
  ending = sum(bool(np.any(t['terminations'])) for t in used)
  if 2 * ending >= len(used) and not np.any(kept['terminal']):  # Episodes that end in a goal.
    out.append(f'none of the {terminals} terminal transitions of the {len(used)} trajectories is '
               f'kept by subsampling every {subsampling}th (each is kept only on its '
               "trajectory's grid): the demonstrations show no episode end")
  return out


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


def _load_d4rl(f, path=''):
  data = {k: f[k][()] for k in D4RL_KEYS}
  n = len(data['actions'])
  has_next = 'next_observations' in f
  nxt = f['next_observations'][()] if has_next else None
  lengths = {k: len(v) for k, v in data.items()}
  if has_next:
    lengths['next_observations'] = len(nxt)
  if len(set(lengths.values())) > 1:
    raise DemonstrationError(f'{path!r}: its fields have different lengths '
                             f'({", ".join(f"{v} {k}" for k, v in lengths.items())}); a D4RL file '
                             'has one row per transition in each.')
  ends = np.flatnonzero(np.logical_or(data['terminals'], data['timeouts']))
  if len(ends) == 0 or ends[-1] != n - 1:
    ends = np.append(ends, n - 1)  # An unfinished last trajectory ends with the data.
  trajectories, start = [], 0
  for end in ends:
    idx = np.arange(start, end + 1)
    start = end + 1
    terminal_end = bool(data['terminals'][end])
    if has_next:
      next_obs = nxt[idx]
    elif terminal_end:  # Its next observation is unknown; C32 puts the absorbing state there.
      next_obs = data['observations'][np.append(idx[1:], end)]
    else:  # Cut by a timeout (or the data's end): the last row has no next observation.
      idx = idx[:-1]
      next_obs = data['observations'][idx + 1]
    if len(idx) == 0:
      continue
    trajectories.append({
        'observations': data['observations'][idx], 'actions': data['actions'][idx],
        'rewards': data['rewards'][idx], 'terminations': data['terminals'][idx].astype(bool),
        'truncations': data['timeouts'][idx].astype(bool), 'next_observations': next_obs})
    if not has_next and not terminal_end:  # The dropped last row carried the trajectory's end.
      trajectories[-1]['truncations'][-1] = True
  return trajectories


def _load_minari(path, dataset_id=None):
  """A Minari dataset directory, or the dataset ``dataset_id`` (local, else downloaded)."""
  what = (f'Minari dataset id {path!r}' if dataset_id
          else f'{path!r} is a directory (a Minari dataset?)')
  try:
    import minari  # pylint: disable=import-outside-toplevel
  except ImportError as e:
    raise DemonstrationError(f'{what}; reading it needs the minari package: '
                             "pip install -e '.[minari]'") from e
  try:
    if dataset_id:
      local = dataset_id in minari.list_local_datasets()
      dataset = minari.load_dataset(dataset_id, download=not local)
    else:
      data = os.path.join(path, 'data')
      dataset = minari.MinariDataset(data if os.path.isdir(data) else path)
  except Exception as e:  # minari raises several types for a bad directory or a failed download.
    where = (f'neither a local dataset (in {minari.storage.get_dataset_path("")}) nor one minari '
             'could download') if dataset_id else 'not a readable Minari dataset'
    raise DemonstrationError(f'{path!r}: {where}: {type(e).__name__}: '
                             f'{str(e).splitlines()[0] if str(e) else ""}') from e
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
      raise DemonstrationError(
          f'{path!r}: trajectory {name} has {len(traj[k])} {k} but {n} actions.')
    if traj[k].dtype.kind not in 'biuf':
      raise DemonstrationError(f'{path!r}: trajectory {name}: {k} are of type {traj[k].dtype}, '
                               'not numbers.')
    if traj[k].dtype.kind == 'f' and not np.all(np.isfinite(traj[k])):
      raise DemonstrationError(f'{path!r}: trajectory {name} has non-finite {k}.')
    if traj[k].dtype.kind == 'f' and np.any(np.abs(traj[k]) > np.finfo(np.float32).max):
      raise DemonstrationError(f'{path!r}: trajectory {name} has {k} beyond float32\'s range '
                               '(the agent computes in float32).')
  for k in ('terminations', 'truncations'):
    if not np.all((traj[k] == 0) | (traj[k] == 1)):
      bad = traj[k][(traj[k] != 0) & (traj[k] != 1)][0].item()
      raise DemonstrationError(f'{path!r}: trajectory {name}: {k} must be booleans (or 0 / 1), '
                               f'got {bad!r}.')
    traj[k] = traj[k].astype(bool)
  if traj['next_observations'].shape != traj['observations'].shape:
    raise DemonstrationError(f'{path!r}: trajectory {name}: next_observations have shape '
                             f'{traj["next_observations"].shape}, observations '
                             f'{traj["observations"].shape}.')
  if traj['rewards'].ndim != 1:
    raise DemonstrationError(f'{path!r}: trajectory {name}: rewards must be 1-D, got shape '
                             f'{traj["rewards"].shape}.')
  if obs_dim is not None and traj['observations'].shape[-1] != obs_dim:
    raise DemonstrationError(f'{path!r}: observations have size {traj["observations"].shape[-1]}, '
                             f'the task has {obs_dim}.')
  if action_dim is not None and traj['actions'].shape[-1] != action_dim:
    raise DemonstrationError(f'{path!r}: actions have size {traj["actions"].shape[-1]}, '
                             f'the task has {action_dim}.')


@gin.configurable
def select(trajectories: Sequence[dict], rng: np.random.Generator, num_demonstrations: int = 11,
           subsampling: int = 20) -> dict:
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
  kept = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
  if not len(kept['obs']):
    steps = sum(len(t['actions']) for t in trajectories[:num_demonstrations])
    raise DemonstrationError(f'No expert transition kept: {num_demonstrations} trajectories of '
                             f'{steps} steps in all, every {subsampling}th; bind subsampling '
                             '(e.g. 1) or num_demonstrations to keep some.')
  return kept
