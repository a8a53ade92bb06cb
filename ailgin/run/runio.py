"""Run directory I/O: atomic files, checkpoints and metric writers (JSONL, CSV, TensorBoard)."""
import contextlib
import csv
import glob
import hashlib
import io
import json
import math
import os
import shlex
import shutil
import sys
import tempfile
import time

import gin
import jax
import numpy as np

CHECKPOINT = 'checkpoint.npz'
CHECKPOINT_FORMAT = 'ailgin-checkpoint'
CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
  """A checkpoint that cannot be loaded: truncated, corrupt, or of another format version."""


def atomic_write(path, data):
  """Writes ``data`` (str or bytes) to ``path`` through a temporary file and ``os.replace``."""
  directory = os.path.dirname(os.path.abspath(path))
  os.makedirs(directory, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=directory, prefix=TMP_PREFIX, suffix='.tmp')
  try:
    os.chmod(tmp, 0o644)
    with os.fdopen(fd, 'wb') as f:
      f.write(data.encode() if isinstance(data, str) else data)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException as e:  # A full disk, a size limit: leave no partial file behind.
    with contextlib.suppress(OSError):
      os.unlink(tmp)
    if isinstance(e, OSError) and not e.filename:  # Name the file it was writing.
      raise OSError(e.errno, e.strerror, path) from e
    raise


TMP_PREFIX = '.ailgin-'  # Of atomic_write's temporary files.


def remove_stale_temporaries(directory):
  """Removes what interrupted atomic writes (a kill between write and rename) left in
  ``directory`` and its subdirectories (policies/); returns how many. Only a run's own process
  writes its directory, so at its start every such file is stale."""
  stale = (glob.glob(os.path.join(glob.escape(directory), f'{TMP_PREFIX}*.tmp'))
           + glob.glob(os.path.join(glob.escape(directory), '*', f'{TMP_PREFIX}*.tmp')))
  for path in stale:
    with contextlib.suppress(OSError):
      os.unlink(path)
  return len(stale)


def command_line(argv):
  """The command as a user would type it: console-script or ``python -m`` form, then the args."""
  program = os.path.basename(argv[0])
  if program.endswith('.py'):
    parts = os.path.abspath(argv[0])[:-len('.py')].split(os.sep)
    if 'ailgin' in parts:  # python -m ailgin.commands.train ...
      program = 'python -m ' + '.'.join(parts[len(parts) - 1 - parts[::-1].index('ailgin'):])
    else:  # A script: python bench/learning.py ...
      program = f'python {argv[0]}'
  return ' '.join([program] + [shlex.quote(a) for a in argv[1:]])


def jsonable(value):
  """``value`` as standard JSON: infinities as 'inf' / '-inf', NaN as null (JSON has neither)."""
  if isinstance(value, float) and math.isinf(value):
    return 'inf' if value > 0 else '-inf'
  if isinstance(value, float) and math.isnan(value):
    return None
  if isinstance(value, (np.floating, np.integer)):
    return jsonable(value.item())
  if isinstance(value, dict):
    return {k: jsonable(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [jsonable(v) for v in value]
  return value


def write_json(path, obj):
  atomic_write(path, json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + '\n')


def _encode(value, arrays, where=''):
  """JSON for ``value``; its arrays go to ``arrays`` (name -> array).

  Dicts (string keys), lists, tuples, numbers, strings, booleans and None are written as they
  are; any other pytree node (a learner's state dataclass, optax's states) as its leaves and the
  text of its tree structure, which loading checks against the structure this version builds.
  A float array with a NaN or an infinity is refused (CheckpointError naming it): a checkpoint
  holds a good state only.
  """
  if isinstance(value, (np.ndarray, np.generic, jax.Array)):
    array = np.asarray(value)
    if array.dtype.kind == 'f' and not np.all(np.isfinite(array)):
      raise CheckpointError(f'{where or "the state"} holds non-finite values: the checkpoint is '
                            'not written, the last one is kept.')
    name = f'a{len(arrays)}'
    arrays[name] = array
    return {'__array__': name}
  if isinstance(value, float) and not math.isfinite(value):
    return {'__float__': repr(value)}
  if value is None or isinstance(value, (bool, int, float, str)):
    return value
  if isinstance(value, dict) and all(isinstance(k, str) for k in value) and type(value) is dict:
    return {'__dict__': {k: _encode(v, arrays, f'{where}/{k}') for k, v in value.items()}}
  if type(value) in (list, tuple):
    return {'__list__' if type(value) is list else '__tuple__':
            [_encode(v, arrays, f'{where}[{i}]') for i, v in enumerate(value)]}
  leaves, treedef = jax.tree_util.tree_flatten(value)
  return {'__pytree__': str(treedef),
          'leaves': [_encode(v, arrays, f'{where}<leaf {i}>') for i, v in enumerate(leaves)]}


def _decode(obj, arrays, structures, where):
  if isinstance(obj, dict):
    if '__array__' in obj:
      return arrays[obj['__array__']]
    if '__float__' in obj:
      return float(obj['__float__'])
    if '__dict__' in obj:
      return {k: _decode(v, arrays, structures, f'{where}/{k}') for k, v in obj['__dict__'].items()}
    if '__list__' in obj or '__tuple__' in obj:
      items = [_decode(v, arrays, structures, f'{where}[{i}]')
               for i, v in enumerate(obj.get('__list__', obj.get('__tuple__')))]
      return items if '__list__' in obj else tuple(items)
    if '__pytree__' in obj:
      leaves = [_decode(v, arrays, structures, where) for v in obj['leaves']]
      template = structures.get(where)
      if template is None:
        return leaves
      treedef = jax.tree_util.tree_structure(template)
      if str(treedef) != obj['__pytree__']:
        raise CheckpointError(
            f'the checkpoint\'s {where} has another structure than this version of ailgin builds '
            f'(it was written by another version, or with other networks): {obj["__pytree__"]} '
            f'!= {treedef}')
      for i, (leaf, want) in enumerate(zip(leaves, jax.tree_util.tree_leaves(template))):
        got = (np.shape(leaf), np.asarray(leaf).dtype)
        if got != (np.shape(want), np.asarray(want).dtype):
          raise CheckpointError(f'the checkpoint\'s {where} leaf {i} is {got[1]} of shape '
                                f'{got[0]}; this run builds {np.asarray(want).dtype} of shape '
                                f'{np.shape(want)}.')
      return jax.tree_util.tree_unflatten(treedef, leaves)
  return obj


def save_checkpoint(workdir, tree):
  """Writes ``tree`` (dicts, lists, numbers, arrays and learner states) as one ``.npz`` of plain
  arrays plus its JSON description; no pickle, so loading runs no code."""
  arrays = {}
  meta = {'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION,
          'tree': _encode(jax.device_get(tree), arrays)}
  _write(workdir, meta, arrays)


def _checksum(arrays):
  """SHA-256 over every array's name, dtype, shape and bytes: a checkpoint whose arrays were
  changed (a same-shape array swapped in) does not load."""
  digest = hashlib.sha256()
  for name in sorted(arrays):
    a = np.ascontiguousarray(arrays[name])
    digest.update(f'{name}:{a.dtype.str}:{a.shape};'.encode())
    digest.update(a.tobytes())
  return digest.hexdigest()


def _write(workdir, meta, arrays):
  """Writes a checkpoint's description (with the arrays' checksum) and arrays; returns its size
  in bytes."""
  meta = {**meta, 'checksum': _checksum(arrays)}
  buffer = io.BytesIO()
  np.savez(buffer, __meta__=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
  atomic_write(os.path.join(workdir, CHECKPOINT), buffer.getvalue())
  return len(buffer.getvalue())


def _read(path, with_arrays=True):
  """(description, arrays) of the checkpoint file ``path`` (no arrays unless ``with_arrays``);
  CheckpointError where it is not one of this format version."""
  try:
    with np.load(path, allow_pickle=False) as f:
      meta = json.loads(f['__meta__'].tobytes().decode())
      arrays = {k: f[k] for k in f.files if k != '__meta__'} if with_arrays else {}
  except Exception as e:  # A truncated or foreign file: zip, key or JSON errors.
    raise CheckpointError(f'{path} is not a readable ailgin checkpoint ({type(e).__name__}: '
                          f'{e}); delete it to start the run afresh.') from e
  if meta.get('format') != CHECKPOINT_FORMAT or meta.get('version') != CHECKPOINT_VERSION:
    raise CheckpointError(f'{path} is a checkpoint of format {meta.get("format")!r} version '
                          f'{meta.get("version")!r}; this version of ailgin reads '
                          f'{CHECKPOINT_FORMAT!r} version {CHECKPOINT_VERSION}.')
  # Checkpoints written before checksums (no field) load unchecked.
  if with_arrays and 'checksum' in meta and meta['checksum'] != _checksum(arrays):
    raise CheckpointError(f'{path}: its arrays do not match its checksum (changed after it was '
                          'written); delete it to start the run afresh.')
  return meta, arrays


def load_checkpoint(workdir, structures=None):
  """The tree ``save_checkpoint`` wrote, or None where ``workdir`` has no checkpoint.

  ``structures`` maps a path in the tree (``'/state/rl'``) to a pytree of the structure expected
  there (a learner's fresh state); a learner state without one comes back as its list of leaves.
  Raises CheckpointError for a file that is not a readable checkpoint of this format version.
  """
  path = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(path):
    return None
  meta, arrays = _read(path)
  return _decode(meta['tree'], arrays, structures or {}, '')


def checkpoint_fields(workdir, names):
  """The values of the plain top-level fields ``names`` of the workdir's checkpoint (None for a
  field it lacks), or None where there is no checkpoint; reads its description, not its arrays."""
  path = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(path):
    return None
  meta, _ = _read(path, with_arrays=False)
  return [meta['tree']['__dict__'].get(name) for name in names]


def _replay_node(tree):
  """The replay's node in a checkpoint's JSON description (see ``Checkpointer``)."""
  try:
    return tree['__dict__']['replay']['__dict__']
  except (KeyError, TypeError) as e:
    raise CheckpointError('the checkpoint has no replay to leave out') from e


def require_new_directory(path):
  """Raises FileExistsError where ``path`` is a directory with something in it."""
  if os.path.exists(path) and os.listdir(path):
    raise FileExistsError(f'{path} exists and is not empty; name a new directory.')


def portable_copy(workdir, dst):
  """Copies the run in ``workdir`` to ``dst`` with an empty replay; returns the checkpoint's size.

  Every file of the run (its config, logs, TensorBoard events, policy snapshots) is copied as it
  is; the checkpoint keeps every array but the replay's (a few MB instead of up to GBs), so the
  copy can be committed or moved to another machine. Resumed there, the run is the same but for
  its replay: the loop adds transitions again and makes no update until the replay holds
  ``min_replay_size`` of them (ailgin.run.offpolicy).
  """
  src = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(src):
    raise CheckpointError(f'{workdir} holds no checkpoint ({CHECKPOINT}) to copy.')
  require_new_directory(dst)
  meta, arrays = _read(src)
  replay = _replay_node(meta['tree'])
  replay['next_index'] = 0
  for field in replay['data']['__dict__'].values():
    name = field['__array__']
    arrays[name] = arrays[name][:0]
  shutil.copytree(workdir, dst, ignore=shutil.ignore_patterns(CHECKPOINT), dirs_exist_ok=True)
  return _write(dst, meta, arrays)


class MetricsWriter:
  """Appends rows to ``<name>.jsonl`` and ``<name>.csv`` and scalars to TensorBoard.

  On resume, ``truncate(step)`` drops rows written after the checkpoint's step, so a resumed run
  ends with the same files as an uninterrupted one.
  """

  def __init__(self, workdir, names=('train', 'eval')):
    self.workdir = workdir
    self.names = names
    self._tb = None

  def _paths(self, name):
    return (os.path.join(self.workdir, f'{name}.jsonl'), os.path.join(self.workdir, f'{name}.csv'))

  def truncate(self, step):
    for name in self.names:
      jsonl, csv_path = self._paths(name)
      rows = self.read(name)
      kept = [r for r in rows if r['step'] <= step]
      if os.path.exists(jsonl):
        atomic_write(jsonl, ''.join(json.dumps(r) + '\n' for r in kept))
      if os.path.exists(csv_path):
        atomic_write(csv_path, _csv_text(kept))

  def read(self, name):
    jsonl, _ = self._paths(name)
    if not os.path.exists(jsonl):
      return []
    with open(jsonl) as f:
      lines = f.read().split('\n')
    # Each row is written whole with its newline: a last line without one is being written (read
    # by ailgin-sweep while the run goes on) or was cut off by a kill (dropped on resume).
    return [json.loads(line) for line in lines[:-1] if line.strip()]

  def tensorboard(self, purge_step=None):
    if self._tb is None:
      from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
      self._tb = SummaryWriter(os.path.join(self.workdir, 'tb'), purge_step=purge_step)
    return self._tb

  def write(self, name, row):
    row = jsonable({k: (float(v) if hasattr(v, 'dtype') else v) for k, v in row.items()})
    jsonl, csv_path = self._paths(name)
    with open(jsonl, 'a') as f:
      f.write(json.dumps(row) + '\n')
    rows = self.read(name)
    atomic_write(csv_path, _csv_text(rows))
    tb = self.tensorboard()
    for k, v in row.items():
      if k != 'step' and isinstance(v, (int, float)) and not isinstance(v, bool):
        tb.add_scalar(f'{name}/{k}', v, row['step'])
    tb.flush()

  def close(self):
    if self._tb is not None:
      tb, self._tb = self._tb, None
      tb.close()


def _csv_text(rows):
  if not rows:
    return ''
  keys = []
  for r in rows:
    keys += [k for k in r if k not in keys]
  out = io.StringIO()
  writer = csv.DictWriter(out, keys)
  writer.writeheader()
  writer.writerows(rows)
  return out.getvalue()


class Checkpointer:
  """``checkpoint(state)`` saves a run: its RunState, the replay, the online normalization
  statistics, the numpy generator, and the hash of the gin config and the seed of the run it
  belongs to."""

  def __init__(self, workdir, replay, running_stats, rng, config_hash, seed):
    self.workdir, self.replay, self.running_stats = workdir, replay, running_stats
    self.rng, self.config_hash, self.seed = rng, config_hash, seed

  def __call__(self, state):
    save_checkpoint(self.workdir, {
        'state': state.to_dict(), 'replay': self.replay.state_dict(),
        'running_stats': self.running_stats.state_dict(),
        'rng': self.rng.bit_generator.state, 'config_hash': self.config_hash,
        'seed': self.seed})


class Recorder:
  """What a run writes as it trains: train and eval rows (``MetricsWriter``), the progress line,
  the update counts, and the operative gin config once every configurable has been called.

  Args: ``discriminator_ratio`` is C44 (discriminator steps per RL step), 0 without imitation.
  """

  def __init__(self, writer, task, num_env_steps, discriminator_ratio, progress):
    self.writer, self.task, self.num_env_steps = writer, task, num_env_steps
    self.discriminator_ratio, self.progress = discriminator_ratio, progress
    self._last_print = 0.0

  def update(self, state, info, rl_updates):
    """Keeps an update's logged values and counts its RL and discriminator gradient steps."""
    first_update = not state.last_info
    state.last_info = info
    state.rl_updates += rl_updates
    state.discriminator_updates += rl_updates * self.discriminator_ratio
    if first_update:  # Every configurable has been called by now (the per-run record).
      atomic_write(os.path.join(self.writer.workdir, 'operative_config.gin'),
                   gin.operative_config_str())

  def evaluation(self, result):
    self.writer.write('eval', result)

  def train_row(self, state, steps_per_sec):
    """Writes a train row (the episodes ended since the last one) and, every few seconds, the
    progress line."""
    ended, state.episodes = state.episodes, []
    row = {'step': state.step, 'episode': state.episode, 'episode_return': state.last_return,
           'mean_episode_return': float(np.mean([r for r, _ in ended])) if ended else None,
           'mean_episode_length': float(np.mean([n for _, n in ended])) if ended else None,
           'steps_per_sec': steps_per_sec, 'rl_updates': state.rl_updates,
           'discriminator_updates': state.discriminator_updates, **state.last_info}
    self.writer.write('train', row)
    if self.progress and time.time() - self._last_print > 5:
      self._print_progress(state.step, row, state.evals[-1] if state.evals else None)
      self._last_print = time.time()

  def _print_progress(self, step, row, last):
    """One line: progress, speed, the last evaluation, and the signs of an AIL failure (episode
    length, the absorbing self-loop's reward against the ordinary ones', the logits)."""
    parts = [f'[{self.task}] step {step}/{self.num_env_steps}',
             f'{row["steps_per_sec"]:.0f} steps/s']
    if last:
      norm = last['normalized_return']
      parts.append(f'last eval {last["return"]:.1f}'
                   + (f' ({norm:.2f} normalized)' if norm is not None else ''))
    else:
      parts.append('no evaluation yet')
    if row['mean_episode_length'] is not None:
      parts.append(f'episode length {row["mean_episode_length"]:.0f}')
    fmt = {'reward_ordinary': 'reward {:.2f}', 'reward_absorbing': 'absorbing {:.2f}',
           'disc_expert_logit': 'logit expert {:.2f}', 'disc_policy_logit': 'policy {:.2f}'}
    parts += [f.format(row[k]) for k, f in fmt.items() if k in row]
    print(' | '.join(parts), file=sys.stderr, flush=True)


class NonFiniteLossError(RuntimeError):
  """A loss became NaN or infinite; the last good checkpoint is kept."""


def check_finite(info, step, workdir):
  """Raises NonFiniteLossError naming the non-finite logged values of an update."""
  bad = [k for k, v in info.items() if not math.isfinite(v)]
  if bad:
    raise NonFiniteLossError(f'Non-finite {", ".join(bad)} at env step {step}; the last good '
                             f'checkpoint in {workdir} is kept.')
