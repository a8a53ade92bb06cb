"""The tests behind a claim's verdict (ailgin.study.claims says which kind reads which).

Each kind gives two p-values, one for "agrees" and one for "disagrees", from permutations of
the claim's values among its configurations (a difference: the null is that the values do
nothing) or from a bootstrap of each value's configurations (a sameness: the null is a
difference of at least the tolerance). ``holm`` corrects a file's p-values together; ``verdict``
reads a pair of adjusted ones. All statistics are the conditional 95th percentile of a value's
runs on each task, averaged over the claim's tasks.
"""
import dataclasses
import itertools
import math
import statistics
import warnings
import zlib
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from ailgin.study import resampling

Q = 0.95
POWER = 0.8
TAIL_COUNT = 5
AGREES, DISAGREES, UNRESOLVED = 'agrees', 'disagrees', 'not resolved'
# The verdicts of each kind that assert a difference between the figure's pair (the rank test's
# second opinion is read against these).
DIFFERENCE = {'better': (AGREES, DISAGREES), 'best_in': (AGREES, DISAGREES),
              'small': (DISAGREES,), 'same': (DISAGREES,), 'matters': (AGREES,),
              'task_dependent': ()}


@dataclasses.dataclass(frozen=True)
class Data:
  """A claim's runs (resampling.Runs) with the names of its tasks and values."""
  tasks: Tuple[str, ...]
  labels: Tuple[Any, ...]
  runs: resampling.Runs

  @property
  def counts(self) -> np.ndarray:
    """[tasks, values] runs of each value on each task."""
    return self.runs.counts()


@dataclasses.dataclass
class ClaimTest:
  """One claim's tests before the file's correction."""
  kind: str
  p_agree: float
  p_disagree: float
  difference: float
  ci: Tuple[float, float]
  figure: str
  rank_p: float = math.nan
  rank_figure: str = ''
  # verdict -> (margin, std): the difference the test must tell from its bound, and the std of
  # its estimate at today's runs (the bootstrap's), for the runs that would resolve it.
  margins: Dict[str, Tuple[float, float]] = dataclasses.field(default_factory=dict)

  def columns(self) -> Dict[str, Any]:
    return dict(difference=self.difference, ci_low=self.ci[0], ci_high=self.ci[1],
                p_agree_raw=self.p_agree, p_disagree_raw=self.p_disagree, figure=self.figure,
                rank_p=self.rank_p, rank_figure=self.rank_figure)

  def verdict_columns(self, p_agree: float, p_disagree: float, alpha: float, resamples: int,
                      family: int, configs_per_task: float) -> Dict[str, Any]:
    """The verdict at the adjusted p-values, whether a resampling seed could flip it, the rank
    test's second opinion and, where not resolved, the configurations that would resolve it."""
    v = verdict(p_agree, p_disagree, alpha)
    line = any(_near(adj, raw, alpha, resamples) for adj, raw in
               ((p_agree, self.p_agree), (p_disagree, self.p_disagree)))
    out: Dict[str, Any] = dict(verdict=v, p_agree=p_agree, p_disagree=p_disagree,
                               on_the_line=line, configs_to_resolve=math.nan, resolves_as='')
    if not math.isnan(self.rank_p):
      out['second_opinion_differs'] = (self.rank_p < alpha) != (v in DIFFERENCE[self.kind])
    if v == UNRESOLVED:
      z = statistics.NormalDist().inv_cdf(1 - alpha / family) + statistics.NormalDist().inv_cdf(
          POWER)
      needed = {k: configs_per_task * (z * sd / m) ** 2 if m > 0 and sd > 0 else math.inf
                for k, (m, sd) in self.margins.items()}
      if needed:
        best = min(needed, key=lambda k: needed[k])
        out.update(configs_to_resolve=math.ceil(needed[best]) if math.isfinite(needed[best])
                   else math.inf, resolves_as=best)
    return out


def _near(adjusted: float, raw: float, alpha: float, resamples: int) -> bool:
  """Whether the resampling's own noise could put ``adjusted`` on either side of ``alpha``: the
  count behind ``raw`` (raw = count / (resamples + 1)) give or take two of its Poisson standard
  deviations, scaled as the correction scaled it."""
  if not 0 < raw < 1 or adjusted >= 1:
    return False
  count, ratio = raw * (resamples + 1), adjusted / raw
  lo, hi = ((count + s * 2 * math.sqrt(count)) / (resamples + 1) * ratio for s in (-1, 1))
  return lo < alpha <= hi


def stable_hash(text: str) -> int:
  return zlib.crc32(text.encode())


def holm(ps: Sequence[float]) -> List[float]:
  """Holm's step-down adjusted p-values (each at most 1, in the order given)."""
  m = len(ps)
  order = sorted(range(m), key=lambda i: ps[i])
  out, running = [1.0] * m, 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, (m - rank) * ps[i]))
    out[i] = running
  return out


def verdict(p_agree: float, p_disagree: float, alpha: float) -> str:
  if p_agree < alpha and p_agree <= p_disagree:
    return AGREES
  return DISAGREES if p_disagree < alpha else UNRESOLVED


def _p_ge(null: np.ndarray, obs: Any, normal_tail: bool = True) -> Any:
  """P(null >= obs) along the first axis: (1 + #{null >= obs}) / (1 + #null), a resampling
  p-value. Where fewer than TAIL_COUNT draws reach ``obs`` the count cannot resolve p below about
  TAIL_COUNT / #null, and (``normal_tail``) a normal fitted to the draws gives the tail instead,
  if smaller: the resampled difference of two percentiles is close to normal, the max-T
  statistic is not (it passes False)."""
  obs = np.asarray(obs, dtype=float)
  count = np.sum(null >= obs - 1e-12, axis=0)
  p = (1 + count) / (len(null) + 1)
  if normal_tail and np.any(count < TAIL_COUNT):
    with np.errstate(all='ignore'), warnings.catch_warnings():
      warnings.simplefilter('ignore', RuntimeWarning)
      z = (obs - np.nanmean(null, axis=0)) / np.nanstd(null, axis=0)
    tail = np.vectorize(lambda x: 0.5 * math.erfc(x / math.sqrt(2)) if math.isfinite(x)
                        else math.nan, otypes=[float])(z)
    p = np.where((count < TAIL_COUNT) & np.isfinite(tail), np.minimum(p, tail), p)
  return p


def _mean(x: np.ndarray, axis: int = 0) -> np.ndarray:
  """Mean ignoring nan (a task without the value), nan where all are."""
  with warnings.catch_warnings():
    warnings.simplefilter('ignore', RuntimeWarning)
    return np.nanmean(x, axis=axis)


def _fmt(v: Any) -> str:
  return f'{v:.3g}' if isinstance(v, float) else str(v)


class _Runs:
  """The claim's data with the resamples it reads, each drawn once."""

  def __init__(self, data: Data, read: Sequence[int], num: int, rng: np.random.Generator):
    """``read``: the value codes the claim compares (the others are left out of the draws)."""
    self.data, self.num, self.rng = data, num, rng
    self.runs = data.runs.restricted(read)
    self.codes = {v: k for k, v in enumerate(read)}
    obs = resampling.observed(self.runs, Q)  # [T, read]
    boot = resampling.bootstrap(self.runs, Q, num, rng)  # [B, T, read]
    v = len(data.labels)
    self.per_task = np.full((obs.shape[0], v), np.nan)
    self.per_task[:, list(read)] = obs
    self.boot_per_task = np.full((num, obs.shape[0], v), np.nan)
    self.boot_per_task[:, :, list(read)] = boot
    self.obs, self.boot = _mean(self.per_task), _mean(self.boot_per_task, axis=1)
    self._pairs: Dict[Tuple[int, int], Tuple[np.ndarray, ...]] = {}

  def label(self, k: int) -> str:
    return _fmt(self.data.labels[k])

  def pair(self, a: int, b: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per task: d = P95(a) - P95(b) [T] and its [B, T] permutation null (a's and b's
    configurations given each other's values), and the same of the rank statistic P(a > b)."""
    if (a, b) not in self._pairs:
      pair = self.data.runs.restricted([a, b])
      q, rank = resampling.permuted(pair, Q, self.num, self.rng, ranks=True)
      assert rank is not None
      self._pairs[(a, b)] = (self.per_task[:, a] - self.per_task[:, b], q[:, :, 0] - q[:, :, 1],
                             resampling.auc(pair), rank)
    d, dn, r, rn = self._pairs[(a, b)]
    return d, dn, r, rn

  def group_pair(self, a: int, b: int) -> Tuple[float, np.ndarray, float, np.ndarray]:
    d, dn, r, rn = self.pair(a, b)
    return float(_mean(d)), _mean(dn, axis=1), float(_mean(r)), _mean(rn, axis=1)

  def boot_diff(self, a: int, b: int) -> np.ndarray:
    return self.boot[:, a] - self.boot[:, b]

  def interval(self, a: int, b: int, alpha: float) -> Tuple[float, float]:
    d = self.boot_diff(a, b)
    d = d[np.isfinite(d)]
    if not len(d):
      return math.nan, math.nan
    lo, hi = np.quantile(d, [alpha, 1 - alpha])
    return float(lo), float(hi)

  def equivalence_p(self, a: int, b: int, tol: float) -> float:
    """Two one-sided tests: the larger of P*(d <= -tol) and P*(d >= tol) over the bootstrap."""
    d = self.boot_diff(a, b)
    return float(max(_p_ge(d, tol), _p_ge(-d, tol)))

  def rank(self, a: int, b: int) -> Tuple[float, str]:
    _, _, r, rn = self.group_pair(a, b)
    p = float(min(1.0, 2 * min(_p_ge(rn, r), _p_ge(-rn, -r))))
    return p, f'P({self.label(a)} > {self.label(b)}) = {r:.2f} (two-sided p = {p:.3g})'

  def sd(self, a: int, b: int) -> float:
    return float(np.nanstd(self.boot_diff(a, b)))


def _pair_text(runs: _Runs, a: int, b: int, alpha: float) -> str:
  lo, hi = runs.interval(a, b, alpha)
  d = runs.obs[a] - runs.obs[b]
  return (f'{runs.label(a)} − {runs.label(b)} = {d:+.3f} '
          f'[{100 * (1 - 2 * alpha):g}%: {lo:+.3f}, {hi:+.3f}]')


def _ordered(kind: str, runs: _Runs, hi: Sequence[int], lo: Sequence[int], tol: float,
             alpha: float) -> ClaimTest:
  """better / best_in: every pair a > b by a one-sided permutation test (the largest p agrees);
  small: every pair inside +-tol (equivalence). Either disagrees where some pair goes the other
  way (Bonferroni over the pairs), a small one also where some gain exceeds tol."""
  pairs = [(a, b) for a in hi for b in lo]
  up, against = [], []
  for a, b in pairs:
    d, dn, _, _ = runs.group_pair(a, b)
    down = float(_p_ge(-dn, -d))
    if kind == 'small':
      large = float(_p_ge(-runs.boot_diff(a, b), -tol))  # P*(d <= tol): small where d > tol.
      up.append(runs.equivalence_p(a, b, tol))
      against.append(min(1.0, 2 * min(down, large)))
    else:
      up.append(float(_p_ge(dn, d)))
      against.append(down)
  p_agree, p_disagree = max(up), min(1.0, len(pairs) * min(against))
  weakest, contrary = pairs[int(np.argmax(up))], pairs[int(np.argmin(against))]
  a, b = weakest if p_agree <= p_disagree else contrary
  wd = float(runs.obs[weakest[0]] - runs.obs[weakest[1]])
  cd = float(runs.obs[contrary[0]] - runs.obs[contrary[1]])
  margins = {AGREES: (tol - abs(wd) if kind == 'small' else wd, runs.sd(*weakest)),
             DISAGREES: (max(-cd, cd - tol) if kind == 'small' else -cd, runs.sd(*contrary))}
  note = f' (the deciding pair of {len(pairs)})' if len(pairs) > 1 else ''
  rank_p, rank_figure = runs.rank(a, b)
  return ClaimTest(kind, p_agree, p_disagree, float(runs.obs[a] - runs.obs[b]),
                   runs.interval(a, b, alpha), _pair_text(runs, a, b, alpha) + note, rank_p,
                   rank_figure, margins)


def _spread(kind: str, runs: _Runs, present: Sequence[int], tol: float,
            alpha: float) -> ClaimTest:
  """same / matters: some pair differs (max-T over the pairs' studentized differences, the
  largest against the permutation distribution of the largest, and by more than tol) or every
  pair is inside +-tol (equivalence)."""
  null = _mean(resampling.permuted(runs.runs, Q, runs.num, runs.rng)[0], axis=1)  # [B, read]
  pairs = list(itertools.combinations(present, 2))
  idx_a, idx_b = [a for a, _ in pairs], [b for _, b in pairs]
  d = runs.obs[idx_a] - runs.obs[idx_b]
  dn = null[:, [runs.codes[a] for a in idx_a]] - null[:, [runs.codes[b] for b in idx_b]]
  sd = np.nanstd(dn, axis=0)
  sd = np.where(sd > 0, sd, np.inf)
  max_t = np.nanmax(np.abs(dn) / sd, axis=1)
  p_pairs = _p_ge(max_t[:, None], np.abs(d) / sd, normal_tail=False)
  big = np.abs(d) > tol
  p_differ = float(np.min(p_pairs[big])) if big.any() else 1.0
  p_eq = [runs.equivalence_p(a, b, tol) for a, b in pairs]
  p_equiv = max(p_eq)
  k = int(np.nanargmax(np.abs(d)))
  a, b = pairs[k] if d[k] >= 0 else pairs[k][::-1]
  e = pairs[int(np.argmax(p_eq))]
  margins = {(AGREES if kind == 'same' else DISAGREES): (tol - abs(runs.obs[e[0]] - runs.obs[e[1]]),
                                                         runs.sd(*e)),
             (DISAGREES if kind == 'same' else AGREES): (abs(float(d[k])) if big[k] else 0.0,
                                                         runs.sd(a, b))}
  p_agree, p_disagree = (p_equiv, p_differ) if kind == 'same' else (p_differ, p_equiv)
  rank_p, rank_figure = runs.rank(a, b)
  return ClaimTest(kind, p_agree, p_disagree, float(abs(d[k])), runs.interval(a, b, alpha),
                   f'largest: {_pair_text(runs, a, b, alpha)} (tolerance {tol:g}; '
                   f'{len(pairs)} pairs)', rank_p, rank_figure, margins)


def _task_dependent(runs: _Runs, present: Sequence[int]) -> ClaimTest:
  """A crossover, a > b significantly on one task and b > a on another (each side Bonferroni
  over the tasks, the claim over the pairs), agrees; one value above every other on every
  task (an intersection over tasks and values, Bonferroni over the values) disagrees."""
  tasks = range(len(runs.data.tasks))
  pairs = list(itertools.combinations(present, 2))
  per = {}
  for a, b in pairs:
    d, dn, _, _ = runs.pair(a, b)
    up = np.array([_p_ge(dn[:, t], d[t]) if np.isfinite(d[t]) else 1.0 for t in tasks])
    down = np.array([_p_ge(-dn[:, t], -d[t]) if np.isfinite(d[t]) else 1.0 for t in tasks])
    per[(a, b)], per[(b, a)] = (d, up), (-d, down)
  t_n = len(tasks)
  cross = {p: max(min(1.0, t_n * per[p][1].min()), min(1.0, t_n * per[p[::-1]][1].min()))
           for p in pairs}
  p_agree = min(1.0, len(pairs) * min(cross.values()))
  dom = {v: max(float(per[(v, u)][1].max()) for u in present if u != v) for v in present}
  p_disagree = min(1.0, len(present) * min(dom.values()))
  best = {}
  for t in tasks:
    vals = [v for v in present if np.isfinite(runs.per_task[t, v])]
    if len(vals) >= 2:
      top = max(vals, key=lambda v: runs.per_task[t, v])
      lead = min(runs.per_task[t, top] - runs.per_task[t, u] for u in vals if u != top)
      best[runs.data.tasks[t]] = f'{runs.label(top)} (lead {lead:+.3f})'
  a, b = min(cross, key=lambda pair: cross[pair])
  d = per[(a, b)][0]
  t1, t2 = int(np.nanargmax(d)), int(np.nanargmin(d))
  sds = np.nanstd(runs.boot_per_task[:, :, a] - runs.boot_per_task[:, :, b], axis=0)
  side = min(((float(d[t1]), float(sds[t1])), (float(-d[t2]), float(sds[t2]))))
  return ClaimTest('task_dependent', p_agree, p_disagree, math.nan, (math.nan, math.nan),
                   'best value per task: ' + '; '.join(f'{t}: {x}' for t, x in best.items()),
                   margins={AGREES: side})


def test_claim(kind: str, data: Data, hi: Sequence[int], lo: Sequence[int], tol: float,
               alpha: float, resamples: int, rng: np.random.Generator) -> ClaimTest:
  """The claim's two raw p-values and its figure. ``hi``/``lo``: the codes an ordered kind
  compares; for the others ``hi`` lists the values present."""
  runs = _Runs(data, list(hi) + list(lo), resamples, rng)
  if kind in ('better', 'best_in', 'small'):
    return _ordered(kind, runs, hi, lo, tol, alpha)
  if kind in ('same', 'matters'):
    return _spread(kind, runs, hi, tol, alpha)
  return _task_dependent(runs, hi)
