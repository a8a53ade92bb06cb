"""Expert policies as files: an expert's policy parameters and normalization statistics as
plain arrays (``<prefix>.npz``, no pickle) beside the gin bindings that build its network
(``<prefix>.gin``, with the provenance as ``# key: json`` comments).

ailgin-demos ships an expert this way (``--policy_out``) and rolls one out (``--expert``); an
expert run (``RunConfig.policy_snapshots``) writes one per evaluation under
``<workdir>/policies/``, so that the demonstrator can be chosen by a many-episode evaluation
rather than be the last checkpoint (``ailgin-demos --pick_snapshot``).
"""
import io
import json
import os
from typing import Any, Callable, Dict, List, Tuple

import flax
import gin
import jax
import jax.numpy as jnp
import numpy as np

from ailgin import absorbing, config, normalization, rl
from ailgin.rl import networks
from ailgin.run import runio
from ailgin.tasks import demos, envs
from ailgin.types import Params, Stats

# What builds an expert's policy network (C8 picks its learner: SAC, TD3, D4PG or PPO).
POLICY_MACROS = ('task', 'direct_rl_algorithm', 'discount', 'num_policy_layers',
                 'policy_layer_size', 'activation')
SNAPSHOT_DIR = 'policies'


def learner(task: str) -> Any:
  """The expert's learner (C8 as bound) for ``task``, its networks from gin's bindings."""
  env = envs.make_env(task)
  obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
  config_cls, learner_cls = rl.get(gin.query_parameter('%direct_rl_algorithm'))
  return learner_cls(config_cls(), networks.NetworkSpec(),  # type: ignore[call-arg]
                     obs_dim + 1, action_dim,
                     gin.query_parameter('%discount'))


def policy_fn(expert_learner: Any, params: Params, stats: Stats) -> Callable:
  """policy_fn(raw obs [E, d]) -> the policy's mode actions (C29 'mode')."""
  act = jax.jit(lambda o: expert_learner.mode(params, normalization.normalize(stats, o)))
  return lambda obs: np.asarray(act(jnp.asarray(absorbing.add_flag(obs))))


def save(prefix: str, params: Params, stats: Stats, metadata: dict) -> None:
  """Writes ``<prefix>.npz`` (``params/<path>``, ``stats/mean``, ``stats/std``) and
  ``<prefix>.gin`` (POLICY_MACROS as bound now, ``metadata`` as comments), atomically."""
  arrays: Dict[str, Any] = {f'params/{"/".join(k)}': np.asarray(v)
            for k, v in flax.traverse_util.flatten_dict(params).items()}
  arrays.update({f'stats/{k}': np.asarray(v) for k, v in stats.items()})
  buffer = io.BytesIO()
  np.savez_compressed(buffer, **arrays)
  os.makedirs(os.path.dirname(os.path.abspath(prefix)), exist_ok=True)
  runio.atomic_write(prefix + '.npz', buffer.getvalue())
  lines = [f'# {k}: {json.dumps(v)}' for k, v in metadata.items()]
  lines += [f'{m} = {gin.query_parameter("%" + m)!r}' for m in POLICY_MACROS]
  runio.atomic_write(prefix + '.gin', '\n'.join(lines) + '\n')


SHIPPED = os.path.join('ailgin', 'data', 'experts')  # The experts the package ships.


def find(prefix: str) -> str:
  """The prefix of an expert's file pair: ``prefix`` as given (absolute, or relative to the
  working directory), else relative to the package's directory (``ailgin/data/experts/X``
  from anywhere, an installed wheel included), else a shipped expert's name (``Hopper-v5``);
  either file's name is taken for the prefix."""
  prefix = prefix[:-len('.npz')] if prefix.endswith(('.npz', '.gin')) else prefix
  for candidate in (prefix, os.path.join(SHIPPED, prefix)):
    found = config.find_data_file(candidate + '.npz')
    if os.path.isfile(found):
      return found[:-len('.npz')]
  return prefix


def load(prefix: str, trust: bool = False, trust_flag: str = '--trust_expert') -> tuple:
  """(task, policy_fn, params, stats) of a policy written by ``save`` (``prefix`` found by
  ``find``); its gin file is read as data (config.parse_recorded) unless ``trust``."""
  prefix = find(prefix)
  for ext in ('.npz', '.gin'):
    if not os.path.isfile(prefix + ext):
      raise demos.DemonstrationError(f'No expert policy {prefix + ext!r}: an expert is a '
                                     '<name>.npz and <name>.gin pair; the shipped ones: '
                                     f'{", ".join(shipped())}.')
  config.parse_recorded(prefix + '.gin', trust, trust_flag, defaults=True)
  params, stats = read_arrays(prefix)
  task = gin.query_parameter('%task')
  return task, policy_fn(learner(task), params, stats), params, stats


def shipped() -> List[str]:
  """The names of the shipped experts (``find`` takes each)."""
  root = config.find_data_file(SHIPPED)
  return sorted(n[:-len('.npz')] for n in os.listdir(root) if n.endswith('.npz'))


def read_arrays(prefix: str) -> Tuple[Params, Stats]:
  """(params, stats) of ``<prefix>.npz``, as ``save`` wrote them."""
  try:
    with np.load(prefix + '.npz', allow_pickle=False) as f:
      arrays = dict(f)
  except (OSError, ValueError) as e:
    raise demos.DemonstrationError(f'{prefix}.npz is not a readable expert: {e}') from e
  params = flax.traverse_util.unflatten_dict(
      {tuple(k.split('/')[1:]): v for k, v in arrays.items() if k.startswith('params/')})
  stats = {k[len('stats/'):]: v for k, v in arrays.items() if k.startswith('stats/')}
  return params, stats


def metadata(prefix: str, key: str) -> Any:
  """A provenance value ``save`` wrote as a ``# key: json`` comment of ``<prefix>.gin``."""
  with open(prefix + '.gin') as f:
    for line in f:
      if line.startswith(f'# {key}: '):
        return json.loads(line[len(f'# {key}: '):])
  return None


def snapshots(workdir: str) -> List[str]:
  """Prefixes of the policy snapshots of an expert run, oldest first."""
  folder = os.path.join(workdir, SNAPSHOT_DIR)
  if not os.path.isdir(folder):
    return []
  return [os.path.join(folder, name[:-len('.gin')]) for name in sorted(os.listdir(folder))
          if name.endswith('.gin') and os.path.isfile(os.path.join(folder, name[:-4] + '.npz'))]


def snapshot_step(prefix: str) -> int:
  """The env step at which the snapshot ``prefix`` was written."""
  return int(os.path.basename(prefix))


def snapshot_prefix(workdir: str, step: int) -> str:
  return os.path.join(workdir, SNAPSHOT_DIR, f'{step:09d}')


def snapshot_writer(workdir: str, eval_episodes: int) -> Callable:
  """snapshot(state, stats, result): writes the evaluated policy under <workdir>/policies/."""
  def snapshot(state, stats, result):
    with open(os.path.join(workdir, 'command.txt')) as f:
      command = f.read().strip()
    save(snapshot_prefix(workdir, state.step), jax.device_get(state.rl.policy_params), stats,
         {'expert_command': command, 'expert_env_steps': state.step,
          'eval_return': result['return'], 'eval_return_std': result['return_std'],
          'eval_episodes': eval_episodes})
  return snapshot
