"""The RL learners (C8): SAC, TD3, D4PG, PPO and their networks, as pure init / update / act
functions. ``ailgin.agent`` puts one of them under the discriminator.

A learner is a class built as ``Learner(config, network_spec, obs_dim, action_dim, discount)``
with ``init(key)``, ``update(state, batch, key) -> (state, info)``, ``act(policy_params, obs,
key, behavior)`` and ``mode(policy_params, obs)``, stochastic ones also ``log_prob(policy_params,
obs, action)``, and ``window`` (n-step windows from the replay, or None). Its hyperparameters are
a gin-configurable frozen dataclass: the paper's choices wired by the registry, the rest
dataclass defaults (``TD3.policy_delay = 3``).

``LEARNERS`` is the catalog the registry reads, without importing JAX: C8's options, which
choices apply to it (C27, C28, C33, C56 to the off-policy ones; C40 to the stochastic ones) and
the loop that trains it come from its entry. A new algorithm is its module, one entry here and
the registry rows of its own hyperparameters (tests/test_config.py checks that nothing else
needs an edit).
"""
import dataclasses
import importlib
from typing import Any, Dict, Tuple


@dataclasses.dataclass(frozen=True)
class Learner:
  """Where a learner lives and what the run needs to know of it before importing it."""
  module: str  # Its module, imported when a run builds it.
  config: str  # Its gin-configurable hyperparameter dataclass, in that module.
  learner: str  # Its learner class, in that module.
  on_policy: bool  # Trained on its own fresh rollouts (ailgin.run.onpolicy), not the replay.
  stochastic: bool  # Has log-probabilities, so C40 (subtract log pi) applies.


# C8 value -> its learner.
LEARNERS: Dict[str, Learner] = {
    'sac': Learner('ailgin.rl.sac', 'SAC', 'SACLearner', on_policy=False, stochastic=True),
    'td3': Learner('ailgin.rl.td3', 'TD3', 'TD3Learner', on_policy=False, stochastic=False),
    'd4pg': Learner('ailgin.rl.d4pg', 'D4PG', 'D4PGLearner', on_policy=False, stochastic=False),
    'ppo': Learner('ailgin.rl.ppo', 'PPO', 'PPOLearner', on_policy=True, stochastic=True),
}


def entry(name: str) -> Learner:
  """The catalog entry of C8 value ``name``."""
  if name not in LEARNERS:
    raise ValueError(f'direct_rl_algorithm={name!r} has no learner; available: {sorted(LEARNERS)}')
  return LEARNERS[name]


def get(name: str) -> Tuple[Any, Any]:
  """(config class, learner class) of C8 value ``name``, importing its module."""
  spec = entry(name)
  module = importlib.import_module(spec.module)
  return getattr(module, spec.config), getattr(module, spec.learner)
