"""Evaluation: episodes of the policy's evaluation behaviour (C29) and normalized scores."""
import fcntl
import json
import os
from typing import Any, Callable, Iterator, List, Optional, Sequence

import jax
import numpy as np

from ailgin import absorbing
from ailgin.run import runio
from ailgin.types import Stats

# The score table shipped with ailgin (read-only: ailgin never writes it unless a command is
# given its path) and the user's, where ailgin-demos --update_scores and a run of an unscored task
# write; a row of the user's table replaces the shipped row of the same key.
SHIPPED_SCORES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'data',
                              'scores.json')
SCORES_ENV = 'AILGIN_SCORES'


def user_scores_path() -> str:
  """$AILGIN_SCORES, else $XDG_CONFIG_HOME/ailgin/scores.json (~/.config/ailgin/scores.json)."""
  if os.environ.get(SCORES_ENV):
    return os.path.abspath(os.environ[SCORES_ENV])
  base = os.environ.get('XDG_CONFIG_HOME') or os.path.join(os.path.expanduser('~'), '.config')
  return os.path.join(base, 'ailgin', 'scores.json')


def _read_table(path):
  try:
    with open(path) as f:
      table = json.load(f)
  except FileNotFoundError:
    return {}
  except (OSError, ValueError) as e:
    raise ValueError(f'Score table {path}: not readable JSON ({e}).') from e
  if not isinstance(table, dict):
    raise ValueError(f'Score table {path}: a JSON object of rows is needed.')
  return table


def load_scores() -> dict:
  """The shipped rows, each field of them replaced by the user table's, which adds rows too."""
  table = _read_table(SHIPPED_SCORES)
  for key, row in _read_table(user_scores_path()).items():
    table[key] = {**table.get(key, {}), **row}
  return table


def update_scores(key: str, entry: dict, path: Optional[str] = None) -> str:
  """Merges ``entry`` into row ``key`` of the score table ``path`` (the user's by default),
  under a lock, so that runs scoring tasks at once do not lose each other's rows."""
  path = path or user_scores_path()
  os.makedirs(os.path.dirname(path), exist_ok=True)
  with open(path + '.lock', 'a') as lock:
    fcntl.flock(lock, fcntl.LOCK_EX)
    table = _read_table(path)
    table[key] = {**table.get(key, {}), **entry}
    runio.write_json(path, table)
  return path


def expert_score(key: str) -> Optional[dict]:
  """The score-table row ``key`` (a task, or "<task>/<dataset>"), or None where it has no expert
  score yet (an Adroit dataset before its file was scored)."""
  entry = load_scores().get(key)
  if entry is None or entry.get('expert') is None:
    return None
  return entry


def normalize(key: str, raw: float) -> Optional[float]:
  """(raw - random) / (expert - random) from the score table's row ``key``; None without one.

  Rows are keyed by task for the project's own demonstrations and by "<task>/<dataset>" where
  the datasets of one task come from different experts (door-human and door-expert, App. E).
  """
  entry = expert_score(key)
  if entry is None or entry.get('random') is None or entry['expert'] == entry['random']:
    return None
  return (raw - entry['random']) / (entry['expert'] - entry['random'])


def random_returns(task: str, episodes: int, seed: int) -> np.ndarray:
  """Returns of a uniform random policy on ``task``: one episode per env, each reset with a seed
  of (``seed``, SCORE_STREAM, i) and sampling actions from its own seeded action space."""
  from ailgin.tasks import envs  # pylint: disable=import-outside-toplevel
  score_envs = [envs.make_env(task) for _ in range(episodes)]
  seeds = [episode_seed(seed, SCORE_STREAM, i) for i in range(episodes)]
  for e, s in zip(score_envs, seeds):
    e.action_space.seed(s)
  random_policy = lambda obs: np.stack([e.action_space.sample() for e in score_envs])
  return run_episodes(score_envs, random_policy, seeds)


# Seed streams: the second part of an episode_seed, one per kind of episode. The run's streams
# (training, evaluation, refill) and ailgin-demos' (its --rollout_seed's) never share a base seed.
TRAIN_STREAM, EVAL_STREAM, DEMO_STREAM, SCORE_STREAM, SELECTION_STREAM = range(5)
REFILL_STREAM = 4  # A run's refill of a portable copy's replay (offpolicy.refill).


def episode_seed(*parts: int) -> int:
  """A reset seed determined by the run seed and the episode's position, nothing else."""
  return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def play(env: Any, policy: Callable[[np.ndarray], np.ndarray], episodes: int, seed: int,
         stats: List[dict]) -> Iterator[None]:
  """Plays ``episodes`` episodes of ``policy`` (one observation -> one action) on ``env``,
  episode i reset with seed (``seed``, SCORE_STREAM, i), yielding after each reset and each step
  (where a caller films the env, or stops); appends one {episode, return, length} to ``stats``
  per episode played whole (ailgin.rollout, ailgin.video)."""
  for i in range(episodes):
    obs, _ = env.reset(seed=episode_seed(seed, SCORE_STREAM, i))
    yield
    total, length, done = 0.0, 0, False
    while not done:
      obs, reward, terminated, truncated, _ = env.step(np.asarray(policy(obs)))
      total, length, done = total + float(reward), length + 1, terminated or truncated
      yield
    stats.append({'episode': i, 'return': total, 'length': length})


def run_episodes(envs: Sequence[Any], policy_fn: Callable, seeds: Sequence[int]) -> np.ndarray:
  """Runs one episode in each env in lockstep; ``policy_fn(raw obs [E, d]) -> actions [E, a]``.

  Returns the undiscounted environment returns, one per env.
  """
  obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds)])
  returns = np.zeros(len(envs))
  alive = np.ones(len(envs), bool)
  while alive.any():
    actions = np.asarray(policy_fn(obs))
    for i, env in enumerate(envs):
      if not alive[i]:
        continue
      o, r, terminated, truncated, _ = env.step(actions[i])
      obs[i] = o
      returns[i] += r
      alive[i] = not (terminated or truncated)
  return returns


class Evaluator:
  """Evaluations of a run's policy (C29 ``behavior``) over one episode per env of ``envs``,
  normalized with the score table's row ``score_key``; ``snapshot(state, stats, result)``, where
  given, keeps each evaluated policy (expert runs, ailgin.run.expert_policy)."""

  def __init__(self, envs: Sequence[Any], seed: int, behavior: str, score_key: str, act: Callable,
               snapshot: Optional[Callable] = None):
    self.envs, self.seed, self.behavior, self.score_key = envs, seed, behavior, score_key
    self.act = act  # act(policy_params, stats, obs with flag, key, behavior) -> actions.
    self.snapshot = snapshot

  def evaluate(self, state: Any, stats: Stats) -> dict:
    """Evaluates ``state``'s policy, appends the result to ``state.evals`` and returns it."""
    index = len(state.evals)
    key = jax.random.fold_in(jax.random.PRNGKey(self.seed), 1_000_000 + index)
    counter = [0]

    def policy_fn(obs):
      counter[0] += 1
      return self.act(state.rl.policy_params, stats, jax.numpy.asarray(absorbing.add_flag(obs)),
                      jax.random.fold_in(key, counter[0]), self.behavior)

    seeds = [episode_seed(self.seed, EVAL_STREAM, index, e) for e in range(len(self.envs))]
    returns = run_episodes(self.envs, policy_fn, seeds)
    raw = float(np.mean(returns))
    lengths, state.since_eval = state.since_eval, []
    result = {'step': state.step, 'eval_index': index, 'return': raw,
              'return_std': float(np.std(returns)),
              'normalized_return': normalize(self.score_key, raw),
              # Mean length of the training episodes ended since the previous evaluation.
              'train_episode_length': float(np.mean(lengths)) if lengths else None}
    if self.snapshot is not None:
      self.snapshot(state, stats, result)
    state.evals.append(result)
    return result


def run_scores(task: str, score_key: str, evals: List[dict]) -> dict:
  """A run's result (result.json): the area under the curve (mean of the evaluations) and the
  final evaluation, raw and normalized."""
  raw = [e['return'] for e in evals]
  norm = [e['normalized_return'] for e in evals]
  has_norm = bool(norm) and all(v is not None for v in norm)
  return {'task': task, 'score_key': score_key, 'evals': raw,
          'eval_steps': [e['step'] for e in evals],
          'normalized_evals': norm if has_norm else None,
          'avg': float(np.mean(raw)) if raw else None, 'final': raw[-1] if raw else None,
          'normalized_avg': float(np.mean(norm)) if has_norm else None,
          'normalized_final': norm[-1] if has_norm else None,
          'train_episode_lengths': [e.get('train_episode_length') for e in evals]}
