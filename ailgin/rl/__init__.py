"""The RL learners (C8): SAC, TD3, D4PG, PPO and their networks, as pure init / update / act
functions. ``ailgin.agent`` puts one of them under the discriminator.

A learner is a class built as ``Learner(config, network_spec, obs_dim, action_dim, discount)``
with ``init(key)``, ``update(state, batch, key) -> (state, info)``, ``act(policy_params, obs,
key, behavior)`` and ``mode(policy_params, obs)``, stochastic ones also ``log_prob(policy_params,
obs, action)``, and the capability flags the run reads: ``on_policy`` (which loop trains it),
``stochastic`` (whether C40 applies) and ``window`` (n-step windows from the replay, or None).
Its hyperparameters are a gin-configurable frozen dataclass: the paper's choices wired by the
registry, the rest dataclass defaults (``TD3.policy_delay = 3``). A new algorithm is its module,
one line of ``LEARNERS`` and its rows in the registry (C8's options and its choices).
"""
from typing import Any, Dict, Tuple
from ailgin.rl import d4pg, ppo, sac, td3

# C8 value -> (hyperparameter configurable, learner).
LEARNERS: Dict[str, Tuple[Any, Any]] = {
    'sac': (sac.SAC, sac.SACLearner), 'td3': (td3.TD3, td3.TD3Learner),
    'd4pg': (d4pg.D4PG, d4pg.D4PGLearner), 'ppo': (ppo.PPO, ppo.PPOLearner)}


def get(name: str) -> Tuple[Any, Any]:
  """(config class, learner class) of C8 value ``name``."""
  if name not in LEARNERS:
    raise ValueError(f'direct_rl_algorithm={name!r} has no learner; available: {sorted(LEARNERS)}')
  return LEARNERS[name]
