"""Resampled quantiles of a claim's runs: the permutation nulls and bootstrap draws behind the
claims' tests (ailgin.study.verdicts), vectorised over the resamples.

The unit that is resampled is the configuration, not the run: a sweep runs every configuration
on every task, so a configuration's runs share its values and (a good configuration is often
good everywhere) much of its score. A permutation reassigns the choice's values among the
configurations, the same on every task; a bootstrap redraws each value's configurations with
replacement, each bringing its runs on every task. Shuffling each task's runs on its own would
count three correlated runs as three independent ones and find effects that are not there.

``Runs`` holds, per task, the scores in ascending order and where each configuration's run is
among them (-1: none, or not read). A draw is then, per value, a [draws, configurations] array
of positions, and a quantile is read off the positions' order statistics (``np.partition``,
numpy's linear interpolation): no sort, and no pass over the runs of other values. Draws are
made in blocks of ``BLOCK`` rows so that a task of 25,000 runs needs tens of MB.
"""
import dataclasses
from typing import Iterator, List, Optional, Sequence, Tuple

import numpy as np

BLOCK = 256


@dataclasses.dataclass(frozen=True)
class Runs:
  """A claim's runs: per task, ascending ``scores`` and ``positions[t][k]``, the indices of
  unit k's runs there (a row of ``runs_per_unit``, -1 padded: a configuration, or a seed of
  one); ``config_codes[k]`` is unit k's value code (-1: not read)."""
  scores: Tuple[np.ndarray, ...]
  positions: Tuple[np.ndarray, ...]
  config_codes: np.ndarray
  num_values: int

  def restricted(self, codes: Sequence[int]) -> 'Runs':
    """The runs of the values ``codes`` only, recoded 0, 1, ... in that order."""
    remap = np.full(self.num_values, -1, np.int64)
    remap[list(codes)] = np.arange(len(codes))
    cc = np.where(self.config_codes >= 0, remap[np.maximum(self.config_codes, 0)], -1)
    return Runs(self.scores, self.positions, cc, len(codes))

  def members(self) -> List[np.ndarray]:
    """The configurations of each value."""
    return [np.flatnonzero(self.config_codes == v) for v in range(self.num_values)]

  def counts(self) -> np.ndarray:
    """[tasks, values] runs of each value on each task."""
    return np.array([[int((pos[m] >= 0).sum()) for m in self.members()]
                     for pos in self.positions]).reshape(len(self.scores), self.num_values)


def subset_quantile(sorted_scores: np.ndarray, positions: np.ndarray, q: float) -> np.ndarray:
  """[rows] quantile ``q`` (linear interpolation) of ``sorted_scores`` at each row of
  ``positions`` [rows, m] (indices into the ascending scores, repeats allowed; -1 entries left
  out); nan where a row has none. A high quantile needs only each row's top entries: one
  partition puts the largest K of every row last (the -1 entries sort first), and only those
  are sorted."""
  rows, m = positions.shape
  valid = (positions >= 0).sum(axis=1)
  out = np.full(rows, np.nan)
  if not m or not valid.any():
    return out
  h = np.maximum(valid - 1, 0) * q
  lo = np.floor(h).astype(np.int64)
  hi = np.minimum(lo + 1, np.maximum(valid - 1, 0))
  from_top = np.maximum(valid - lo, 1)  # Rank of the lower order statistic from the top.
  k = int(from_top.max())
  p = positions.astype(np.int32)
  top = np.sort(p if k >= m else np.partition(p, m - k, axis=1)[:, m - k:], axis=1)
  r = np.arange(rows)
  a = sorted_scores[top[r, k - from_top]]
  b = sorted_scores[top[r, k - np.maximum(valid - hi, 1)]]
  ok = valid > 0
  out[ok] = (a + (h - lo) * (b - a))[ok]
  return out


def _at(positions: np.ndarray, units: np.ndarray) -> np.ndarray:
  """[rows, m * runs_per_unit] the run positions of ``units`` [rows, m]."""
  return positions[units].reshape(len(units), -1)


def _blocks(num: int) -> Iterator[Tuple[slice, int]]:
  for start in range(0, num, BLOCK):
    stop = min(start + BLOCK, num)
    yield slice(start, stop), stop - start


def observed(runs: Runs, q: float) -> np.ndarray:
  """[tasks, values] quantile ``q`` of each value's runs on each task."""
  members = runs.members()
  return np.array([[subset_quantile(s, _at(pos, m[None]), q)[0] for m in members]
                   for s, pos in zip(runs.scores, runs.positions)]).reshape(
                       len(runs.scores), runs.num_values)


def average_ranks(x: np.ndarray) -> np.ndarray:
  """Ranks 1..n of ``x``, ties given their average rank (as the Mann-Whitney test has them)."""
  order = np.argsort(x, kind='stable')
  xs = x[order]
  first = np.concatenate([[True], xs[1:] != xs[:-1]])
  group = np.cumsum(first) - 1
  starts = np.flatnonzero(first)
  ends = np.concatenate([starts[1:], [len(x)]])
  out = np.empty(len(x))
  out[order] = ((starts + ends + 1) / 2.0)[group]
  return out


def _auc(runs: Runs, t: int, configs_a: np.ndarray) -> np.ndarray:
  """[rows] P(a run of the configurations ``configs_a`` [rows, m] scores above one of the other
  read configurations on task t), ties counting half: Mann-Whitney U / (n_a n_b)."""
  pos = runs.positions[t]
  pool = pos[runs.config_codes >= 0]
  pool = pool[pool >= 0]
  ranks = np.zeros(len(runs.scores[t]))
  ranks[pool] = average_ranks(runs.scores[t][pool])
  p = _at(pos, configs_a)
  n_a = (p >= 0).sum(axis=1)
  n_b = len(pool) - n_a
  with np.errstate(all='ignore'):
    return ((np.where(p >= 0, ranks[p], 0.0)).sum(axis=1) - n_a * (n_a + 1) / 2.0) / (n_a * n_b)


def auc(runs: Runs) -> np.ndarray:
  """[tasks] the observed rank statistic of value 0 over value 1 (``Runs.restricted``)."""
  a = runs.members()[0][None]
  return np.array([_auc(runs, t, a)[0] for t in range(len(runs.scores))])


def permuted(runs: Runs, q: float, num: int, rng: np.random.Generator,
             ranks: bool = False) -> Tuple[np.ndarray, Optional[np.ndarray]]:
  """The null where the values do nothing: the values reassigned among the read configurations
  ``num`` times. Returns the [num, tasks, values] quantiles and, with ``ranks`` (two values),
  the [num, tasks] rank statistic of value 0 over value 1 of each draw."""
  members = runs.members()
  active = np.concatenate(members)
  offsets = np.cumsum([0] + [len(m) for m in members])
  tasks = len(runs.scores)
  quant = np.full((num, tasks, runs.num_values), np.nan)
  rank = np.full((num, tasks), np.nan) if ranks else None
  for rows, r in _blocks(num):
    perm = active[rng.permuted(np.broadcast_to(np.arange(len(active)), (r, len(active))), axis=1)]
    for v in range(runs.num_values):
      mine = perm[:, offsets[v]:offsets[v + 1]]  # The configurations that draw value v.
      for t, (s, pos) in enumerate(zip(runs.scores, runs.positions)):
        quant[rows, t, v] = subset_quantile(s, _at(pos, mine), q)
        if rank is not None and v == 0:
          rank[rows, t] = _auc(runs, t, mine)
  return quant, rank


def bootstrap(runs: Runs, q: float, num: int, rng: np.random.Generator) -> np.ndarray:
  """[num, tasks, values] quantile ``q`` of each value's runs when its configurations are drawn
  with replacement (as many as it has), each bringing its runs on every task."""
  out = np.full((num, len(runs.scores), runs.num_values), np.nan)
  for v, mine in enumerate(runs.members()):
    if not len(mine):
      continue
    for rows, r in _blocks(num):
      draw = mine[rng.integers(0, len(mine), (r, len(mine)))]
      for t, (s, pos) in enumerate(zip(runs.scores, runs.positions)):
        out[rows, t, v] = subset_quantile(s, _at(pos, draw), q)
  return out
