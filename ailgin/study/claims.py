"""The paper's statements read against a sweep's analysis, one by one (``ailgin-analyze --claims``).

A claims file (TOML) names the statements a sweep can speak to and those it cannot:

  tolerance = 0.1   # the smallest difference of normalized p95 that counts as one ("matters")
  [[claim]]
  id = "reward"
  statement = "ln D performs a bit worse than -ln(1-D) and AIRL (Sec. 4)"
  choice = "gail_reward"
  kind = "better"                       # see KINDS
  better = ["neg_log_one_minus_d", "airl"]
  worse = ["log_d"]
  given = {explicit_absorbing_state = true}   # optional: among the runs with this value
  [[unaddressed]]
  statement = "PPO's sample complexity is much worse than the off-policy algorithms'"
  why = "the sweep fixes C8 = sac"

Each claim is read on the conditional 95th percentile of ``group`` (default all: the mean over
the tasks), as its mean and std over random halves of each task's runs (the percentiles table;
with ``given``, the two-choice table of the pair). Between two values a and b the difference is
d = mean_a - mean_b, and the smallest the runs could tell from noise is 2 sqrt(std_a^2 +
std_b^2) (``detectable``). A verdict is ``agrees``, ``disagrees``, ``not resolved`` (the
difference is within what the runs can detect) or ``few runs`` (some value it reads has fewer
than --min_runs runs on some task, or none: the figure then names the values no run has).
"""
import dataclasses
import itertools
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import pandas as pd

from ailgin import registry
from ailgin.study import sweeps

AGREES, DISAGREES, UNRESOLVED, FEW = 'agrees', 'disagrees', 'not resolved', 'few runs'

# kind -> what it claims. ``better``/``worse``: every value of one above every value of the other;
# ``best_in``: the values ``best`` above every other value; ``same``: no two values differ by
# ``tolerance``; ``matters``: some two values differ by more than ``tolerance``;
# ``task_dependent``: the best value is not the same on every task.
KINDS = {'better': ('better', 'worse'), 'best_in': ('best',), 'same': (), 'matters': (),
         'task_dependent': ()}

COLUMNS = ['id', 'statement', 'choice', 'given', 'kind', 'group', 'verdict', 'difference',
           'detectable', 'figure', 'min_runs_per_value']


class ClaimsError(ValueError):
  """A claims file that cannot be read; its message names the file and what is wrong."""


@dataclasses.dataclass(frozen=True)
class Claim:
  id: str
  statement: str
  choice: str
  kind: str
  values: Dict[str, Tuple[Any, ...]]  # The kind's value lists (better/worse, best).
  given: Optional[Tuple[str, Any]] = None
  group: str = 'all'


@dataclasses.dataclass(frozen=True)
class Claims:
  path: str
  tolerance: float
  claims: Tuple[Claim, ...]
  unaddressed: Tuple[Tuple[str, str], ...]  # (statement, why).

  def pairs(self) -> List[Tuple[str, str]]:
    """The two-choice analyses the claims with ``given`` read: (given choice, claim choice)."""
    out = []
    for c in self.claims:
      if c.given and (c.given[0], c.choice) not in out:
        out.append((c.given[0], c.choice))
    return out


def _value(choice: registry.Choice, value: Any, where: str) -> Any:
  if choice.options is not None and value not in choice.options:
    raise ClaimsError(f'{where}: {choice.name} has no value {value!r}; allowed: '
                      f'{", ".join(repr(o) for o in choice.options)}.')
  return value


def load(path: str) -> Claims:
  """Reads and checks a claims file (ClaimsError naming what is wrong)."""
  data = sweeps.read_toml(path, 'Claims file', ClaimsError)
  unknown = set(data) - {'tolerance', 'claim', 'unaddressed'}
  if unknown:
    raise ClaimsError(f'{path}: unknown keys {sorted(unknown)}; allowed: claim, tolerance, '
                      'unaddressed.')
  claims, ids = [], set()
  for i, raw in enumerate(data.get('claim', [])):
    where = f'{path}: claim {raw.get("id", i)!r}'
    kind = raw.get('kind')
    if kind not in KINDS:
      raise ClaimsError(f'{where}: kind {kind!r}; allowed: {", ".join(KINDS)}.')
    fields = {'id', 'statement', 'choice', 'kind', 'given', 'group', *KINDS[kind]}
    if set(raw) - fields or not {'id', 'statement', 'choice'} <= set(raw):
      raise ClaimsError(f'{where}: keys {sorted(raw)}; a {kind} claim has id, statement, choice'
                        f'{"".join(", " + k for k in KINDS[kind])} and optionally given, group.')
    if raw['id'] in ids:
      raise ClaimsError(f'{where}: the id is used twice.')
    ids.add(raw['id'])
    choice = registry.BY_NAME.get(raw['choice'])
    if choice is None:
      raise ClaimsError(f'{where}: no choice {raw["choice"]!r} (ailgin-choices lists them).')
    values = {}
    for k in KINDS[kind]:
      if not isinstance(raw.get(k), list) or not raw[k]:
        raise ClaimsError(f'{where}: {k} must be a non-empty list of {choice.name} values.')
      values[k] = tuple(_value(choice, v, where) for v in raw[k])
    given = None
    if 'given' in raw:
      if not isinstance(raw['given'], dict) or len(raw['given']) != 1:
        raise ClaimsError(f'{where}: given must be one choice = value, e.g. '
                          '{explicit_absorbing_state = true}.')
      (name, value), = raw['given'].items()
      other = registry.BY_NAME.get(name)
      if other is None:
        raise ClaimsError(f'{where}: given names no choice {name!r}.')
      given = (name, _value(other, value, where))
    claims.append(Claim(raw['id'], raw['statement'], choice.name, kind, values, given,
                        raw.get('group', 'all')))
  unaddressed = []
  for raw in data.get('unaddressed', []):
    if set(raw) != {'statement', 'why'}:
      raise ClaimsError(f'{path}: an unaddressed entry has statement and why, got {sorted(raw)}.')
    unaddressed.append((raw['statement'], raw['why']))
  tolerance = data.get('tolerance', 0.1)
  if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or tolerance <= 0:
    raise ClaimsError(f'{path}: tolerance must be a positive number, got {tolerance!r}.')
  return Claims(path, float(tolerance), tuple(claims), tuple(unaddressed))


def _same_value(a: Any, b: Any) -> bool:
  """Whether a table's value (as the analysis or a CSV holds it) is the claim's value."""
  if isinstance(b, bool) or isinstance(a, bool):
    return str(a) == str(b)
  try:
    return math.isclose(float(a), float(b), rel_tol=1e-9)
  except (TypeError, ValueError):
    return str(a) == str(b)


def cells(claim: Claim, tables: Dict[str, pd.DataFrame], group: str) -> pd.DataFrame:
  """The claim's choice's values in ``group``: value, p95_mean, p95_std, n_runs, few_runs."""
  if claim.given is None:
    t = tables['percentiles']
    t = t[(t['choice'] == claim.choice) & (t['group'] == group)]
  else:
    name, value = claim.given
    t = tables['interactions']
    t = t[(t['choice_a'] == name) & (t['choice_b'] == claim.choice) & (t['group'] == group)]
    t = t[t['value_a'].map(lambda v: _same_value(v, value)).astype(bool)]
    t = t.rename(columns={'value_b': 'value'})
  return t[['value', 'p95_mean', 'p95_std', 'n_runs', 'few_runs']].dropna(subset=['p95_mean'])


def _row(t: pd.DataFrame, value: Any) -> Optional[pd.Series]:
  hit = t[t['value'].map(lambda v: _same_value(v, value)).astype(bool)]
  return hit.iloc[0] if len(hit) else None


def _diff(a: pd.Series, b: pd.Series) -> Tuple[float, float]:
  """The difference of the two cells and the smallest one their halves could detect (nan where
  a cell's std is: a value with a single run on a task has no spread to read it against)."""
  return (float(a['p95_mean'] - b['p95_mean']),
          2.0 * math.sqrt(float(a['p95_std']) ** 2 + float(b['p95_std']) ** 2))


def _det(det: float) -> str:
  return 'undefined (a value has a single run on a task)' if math.isnan(det) else f'{det:.3f}'


def _undefined_or(reduce, xs: Sequence[float]) -> float:
  """``reduce(xs)``, nan if any of ``xs`` is (an undefined margin is neither small nor large)."""
  return math.nan if any(math.isnan(x) for x in xs) else reduce(xs)


def _fmt(v: Any) -> str:
  return f'{v:.3g}' if isinstance(v, float) else str(v)


# A reader's verdict is None where the runs hold nothing to read (a value missing): few runs.
Reading = Tuple[Optional[str], float, float, str]


def _ordered(claim: Claim, t: pd.DataFrame) -> Reading:
  """better / best_in: every listed value above every value it is compared with."""
  if claim.kind == 'better':
    hi, lo = claim.values['better'], claim.values['worse']
  else:
    hi = claim.values['best']
    lo = tuple(v for v in t['value'] if not any(_same_value(v, b) for b in hi))
  absent = [v for v in hi + lo if _row(t, v) is None]
  if absent or not lo:
    return None, math.nan, math.nan, ('no finished run has ' + ', '.join(map(_fmt, absent))
                                      if absent else 'no other value in these runs')
  diffs = [(a, b, *_diff(_row(t, a), _row(t, b))) for a in hi for b in lo]
  # The pair closest to contradicting the claim: one that cannot be read is closest, and among
  # those the smallest difference.
  worst = min(diffs, key=lambda x: (False, x[2]) if math.isnan(x[3]) else (True, x[2] - x[3]))
  if all(d > det for _, _, d, det in diffs):
    verdict = AGREES
  elif any(d < -det for _, _, d, det in diffs):
    verdict = DISAGREES
    worst = min(diffs, key=lambda x: math.inf if math.isnan(x[3]) else x[2] + x[3])
  else:
    verdict = UNRESOLVED
  a, b, d, det = worst
  return verdict, d, det, f'{_fmt(a)} − {_fmt(b)} = {d:+.3f} (detectable {_det(det)})'


def _spread(claim: Claim, t: pd.DataFrame, tolerance: float) -> Reading:
  """same / matters: the largest difference between two values against ``tolerance``."""
  rows = [r for _, r in t.iterrows()]
  if len(rows) < 2:
    return None, math.nan, math.nan, 'fewer than two values in these runs'
  diffs = [(ra['value'], rb['value'], *_diff(ra, rb)) for ra, rb in itertools.combinations(rows, 2)]
  a, b, d, det = max(diffs, key=lambda x: abs(x[2]))
  if d < 0:
    a, b, d = b, a, -d
  worst_det = _undefined_or(max, [x[3] for x in diffs])
  differs = d > max(tolerance, det) and not math.isnan(det)
  alike = d < tolerance and worst_det < tolerance
  if claim.kind == 'same':
    verdict = DISAGREES if differs else AGREES if alike else UNRESOLVED
  else:
    verdict = AGREES if differs else DISAGREES if alike else UNRESOLVED
  figure = (f'largest: {_fmt(a)} − {_fmt(b)} = {d:+.3f} (detectable {_det(det)}; tolerance '
            f'{tolerance:g}' + ('' if math.isnan(det) else
                                f'; largest detectable over the pairs {_det(worst_det)}') + ')')
  return verdict, d, det, figure


def _task_dependent(claim: Claim, tables: Dict[str, pd.DataFrame],
                    tasks: Sequence[str]) -> Reading:
  """The best value on one task beats another task's best there, and the reverse, each by more
  than the runs can detect; disagrees where one value leads on every task by that much."""
  best = {}
  for task in tasks:
    t = cells(claim, tables, task)
    if len(t) < 2:
      continue
    top = t.sort_values('p95_mean', ascending=False)
    best[task] = (top.iloc[0], t)
  if len(best) < 2:
    return None, math.nan, math.nan, 'fewer than two tasks with two values'
  leads = {}
  for task, (top, t) in best.items():
    others = [_diff(top, r) for _, r in t.iterrows() if not _same_value(r['value'], top['value'])]
    leads[task] = (top['value'], _undefined_or(min, [d - det for d, det in others]), others)
  winners = {str(v) for v, _, _ in leads.values()}
  figure = '; '.join(f'{task}: {_fmt(v)} (lead {min(d for d, _ in o):+.3f})'
                     for task, (v, _, o) in leads.items())
  resolved = [task for task, (_, margin, _) in leads.items() if margin > 0]
  if len(winners) > 1 and len({str(leads[t][0]) for t in resolved}) > 1:
    verdict = AGREES
  elif len(winners) == 1 and len(resolved) == len(leads):
    verdict = DISAGREES
  else:
    verdict = UNRESOLVED
  return verdict, math.nan, math.nan, 'best value per task: ' + figure


def evaluate(claims: Claims, tables: Dict[str, pd.DataFrame],
             tasks: Sequence[str]) -> pd.DataFrame:
  """One row per claim (COLUMNS): its verdict, the difference it rests on and the smallest
  difference these runs could detect, and the figure in words."""
  rows = []
  groups = set(tables['percentiles']['group'])
  for c in claims.claims:
    if c.group not in groups:
      raise ClaimsError(f'{claims.path}: claim {c.id!r} reads group {c.group!r}, which these runs '
                        f'do not have; they have: {", ".join(sorted(map(str, groups)))}.')
    t = cells(c, tables, c.group)
    few = bool(t['few_runs'].any())
    if c.kind in ('better', 'best_in'):
      verdict, d, det, figure = _ordered(c, t)
    elif c.kind in ('same', 'matters'):
      verdict, d, det, figure = _spread(c, t, claims.tolerance)
    else:
      verdict, d, det, figure = _task_dependent(c, tables, tasks)
    fewest = int(t['n_runs'].min()) if len(t) else 0
    if verdict is None:  # Nothing to read: a value no run has, or none to compare it with.
      verdict, fewest = FEW, 0
    elif few:
      figure += f' (on these runs: {verdict})'
      verdict = FEW
    given = f'{c.given[0]} = {c.given[1]}' if c.given else ''
    rows.append((c.id, c.statement, c.choice, given, c.kind, c.group, verdict, d, det, figure,
                 fewest))
  return pd.DataFrame(rows, columns=COLUMNS)
