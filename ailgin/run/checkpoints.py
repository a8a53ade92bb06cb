"""Checkpoints: a run's state as arrays and their JSON description (no pickle: loading one runs no
code), checked on load leaf by leaf and against one SHA-256 of their description and arrays;
portable copies without the replay; ``Checkpointer``, what a run saves."""
import hashlib
import io
import json
import math
import os
import shutil
from typing import Any, Optional, Sequence

import jax
import numpy as np

from ailgin.run import runio


CHECKPOINT = 'checkpoint.npz'


CHECKPOINT_FORMAT = 'ailgin-checkpoint'


CHECKPOINT_VERSION = 2  # Version 1 checksummed the arrays only, not the description.


class CheckpointError(ValueError):
  """A checkpoint that cannot be loaded: truncated, corrupt, changed, or of another format
  version."""


# The flag that loads a checkpoint no checksum covers whole (none, or version 1's of the arrays).
TRUST_FLAG = '--trust_unchecked_checkpoint'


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
      if obj['__array__'] not in arrays:
        raise CheckpointError(f'{where or "the state"} names array {obj["__array__"]!r}, which '
                              'the file does not hold')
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
      leaves = [_decode(v, arrays, structures, f'{where} leaf {i}')
                for i, v in enumerate(obj['leaves'])]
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


def save_checkpoint(workdir: str, tree: Any) -> None:
  """Writes ``tree`` (dicts, lists, numbers, arrays and learner states) as one ``.npz`` of plain
  arrays plus its JSON description; no pickle, so loading runs no code."""
  arrays: dict = {}
  meta = {'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION,
          'tree': _encode(jax.device_get(tree), arrays)}
  _write(workdir, meta, arrays)


def _checksum(meta, arrays):
  """SHA-256 over the description (all of ``meta`` but its checksum, as canonical JSON) and
  every array's name, dtype, shape and bytes: a checkpoint whose arrays or description were
  changed (a same-shape array swapped in, a leaf pointed at another array) does not load."""
  digest = hashlib.sha256()
  described = {k: v for k, v in meta.items() if k != 'checksum'}
  digest.update(json.dumps(described, sort_keys=True).encode())
  for name in sorted(arrays):
    a = np.ascontiguousarray(arrays[name])
    digest.update(f'{name}:{a.dtype.str}:{a.shape};'.encode())
    digest.update(a.tobytes())
  return digest.hexdigest()


def _write(workdir, meta, arrays):
  """Writes a checkpoint's description (with the arrays' checksum) and arrays; returns its size
  in bytes."""
  meta = {**meta, 'version': CHECKPOINT_VERSION, 'checksum': _checksum(meta, arrays)}
  buffer = io.BytesIO()
  np.savez(buffer, __meta__=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
  runio.atomic_write(os.path.join(workdir, CHECKPOINT), buffer.getvalue())
  return len(buffer.getvalue())


def _read(path, with_arrays=True, trust_unchecked=False):
  """(description, arrays) of the checkpoint file ``path`` (no arrays unless ``with_arrays``);
  CheckpointError where it is not one of this format, where its checksum does not match, or,
  unless ``trust_unchecked``, where no checksum covers it whole (none, or version 1's)."""
  try:
    with np.load(path, allow_pickle=False) as f:
      meta = json.loads(f['__meta__'].tobytes().decode())
      arrays = {k: f[k] for k in f.files if k != '__meta__'} if with_arrays else {}
  except Exception as e:  # A truncated or foreign file: zip, key or JSON errors.
    raise CheckpointError(f'{path} is not a readable ailgin checkpoint ({type(e).__name__}: '
                          f'{e}); delete it to start the run afresh.') from e
  if not isinstance(meta, dict) or meta.get('format') != CHECKPOINT_FORMAT or meta.get(
      'version') not in (1, CHECKPOINT_VERSION):
    found = meta if not isinstance(meta, dict) else (meta.get('format'), meta.get('version'))
    raise CheckpointError(f'{path} is not a checkpoint this version of ailgin reads (format, '
                          f'version: {found!r}; it reads {CHECKPOINT_FORMAT!r} version '
                          f'{CHECKPOINT_VERSION}).')
  whole = meta['version'] == CHECKPOINT_VERSION and 'checksum' in meta
  if not whole and not trust_unchecked:
    what = ('has no checksum' if 'checksum' not in meta else
            "is of version 1, whose checksum leaves out the description of which array is which")
    raise CheckpointError(f'{path} {what}: nothing shows it is the state its run wrote. Pass '
                          f'{TRUST_FLAG} to load it anyway (a changed one may train on a wrong '
                          'state), or delete it to start the run afresh.')
  if with_arrays and whole and meta['checksum'] != _checksum(meta, arrays):
    raise CheckpointError(f'{path}: its description or arrays do not match its checksum (changed '
                          'after it was written); delete it to start the run afresh.')
  return meta, arrays


def load_checkpoint(workdir: str, structures: Optional[dict] = None,
                    trust_unchecked: bool = False) -> Optional[dict]:
  """The tree ``save_checkpoint`` wrote, or None where ``workdir`` has no checkpoint.

  ``structures`` maps a path in the tree (``'/state/rl'``) to a pytree of the structure expected
  there (a learner's fresh state); a learner state without one comes back as its list of leaves.
  Raises CheckpointError (naming the file, and the leaf where one is wrong) for a file that is
  not a checkpoint of this format whose checksum matches (``trust_unchecked``: see ``_read``).
  """
  path = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(path):
    return None
  meta, arrays = _read(path, trust_unchecked=trust_unchecked)
  try:
    return _decode(meta['tree'], arrays, structures or {}, '')
  except CheckpointError as e:
    raise CheckpointError(f'{path}: {e}') from e
  except (KeyError, TypeError, ValueError, AttributeError) as e:  # An unchecked, edited one.
    raise CheckpointError(f'{path}: its description does not decode ({type(e).__name__}: '
                          f'{e}).') from e


def checkpoint_fields(workdir: str, names: Sequence[str],
                      trust_unchecked: bool = False) -> Optional[list]:
  """The values of the plain top-level fields ``names`` of the workdir's checkpoint (None for a
  field it lacks), or None where there is no checkpoint; reads its description, not its arrays."""
  path = os.path.join(workdir, CHECKPOINT)
  if not os.path.exists(path):
    return None
  meta, _ = _read(path, with_arrays=False, trust_unchecked=trust_unchecked)
  try:
    return [meta['tree']['__dict__'].get(name) for name in names]
  except (KeyError, TypeError, AttributeError) as e:
    raise CheckpointError(f'{path}: its description has no top-level fields ({e!r}).') from e


def _replay_node(tree):
  """The replay's node in a checkpoint's JSON description (see ``Checkpointer``)."""
  try:
    return tree['__dict__']['replay']['__dict__']
  except (KeyError, TypeError) as e:
    raise CheckpointError('the checkpoint has no replay to leave out') from e


def portable_copy(workdir: str, dst: str, trust_unchecked: bool = False) -> int:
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
  runio.require_new_directory(dst)
  meta, arrays = _read(src, trust_unchecked=trust_unchecked)
  replay = _replay_node(meta['tree'])
  replay['next_index'] = 0
  for field in replay['data']['__dict__'].values():
    name = field['__array__']
    arrays[name] = arrays[name][:0]
  shutil.copytree(workdir, dst, ignore=shutil.ignore_patterns(CHECKPOINT), dirs_exist_ok=True)
  return _write(dst, meta, arrays)


class Checkpointer:
  """``checkpoint(state)`` saves a run: its RunState, the replay, the online normalization
  statistics, the numpy generator, and the hash of the gin config and the seed of the run it
  belongs to."""

  def __init__(self, workdir: str, replay: Any, running_stats: Any, rng: np.random.Generator,
               config_hash: str, seed: int):
    self.workdir, self.replay, self.running_stats = workdir, replay, running_stats
    self.rng, self.config_hash, self.seed = rng, config_hash, seed

  def __call__(self, state):
    save_checkpoint(self.workdir, {
        'state': state.to_dict(), 'replay': self.replay.state_dict(),
        'running_stats': self.running_stats.state_dict(),
        'rng': self.rng.bit_generator.state, 'config_hash': self.config_hash,
        'seed': self.seed})
