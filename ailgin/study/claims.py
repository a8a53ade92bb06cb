"""The paper's statements read against a sweep's runs, each by a test with a known error rate
(``ailgin-analyze --claims``).

A claims file (TOML) names the statements a sweep can speak to and those it cannot:

  tolerance = 0.1   # the smallest difference of normalized p95 that counts as one
  alpha = 0.05      # the level of every verdict, after Holm's correction over the file
  [[claim]]
  id = "reward"
  statement = "ln D performs a bit worse than -ln(1-D) and AIRL (Sec. 4)"
  quote = "the ln(D) reward functions performs a bit worse than the other two"   # the paper's
  choice = "gail_reward"
  kind = "better"                       # see KINDS
  better = ["neg_log_one_minus_d", "airl"]
  worse = ["log_d"]
  given = {explicit_absorbing_state = true}   # optional: among the runs with this value
  group = "hopper"                            # optional: a task or group (default all)
  [[unaddressed]]
  statement = "PPO's sample complexity is much worse than the off-policy algorithms'"
  why = "the sweep fixes C8 = sac"

Every claim is read on the conditional 95th percentile of all its runs per task (the mean over
the tasks of ``group``), d = P95(a) - P95(b), with two tests behind it, one for "agrees" and
one for "disagrees", each a p-value (ailgin.study.verdicts; ailgin.study.resampling draws the
resamples, by configuration: a configuration keeps one value on every task):

- a difference (``better``, ``best_in``, a ``matters`` that agrees, a ``same`` or ``small`` that
  disagrees, a ``task_dependent`` crossover or its one value best everywhere): a permutation
  test, the values reassigned among the configurations ``resamples`` times and the statistic
  recomputed; one-sided per pair, and where a claim looks at all its pairs, the largest
  studentized pair against the permutation distribution of the largest (max-T);
- a sameness (a ``same`` that agrees, a ``matters`` that disagrees, a ``small`` that agrees): an
  equivalence test, every pair's 1 - 2 alpha interval (a bootstrap of each value's
  configurations) inside +-tolerance (two one-sided tests); a ``small`` also disagrees where a
  gain exceeds the tolerance by that bootstrap.

An "every pair" reading takes the largest of its pairs' p-values (an intersection-union test);
an "some pair" one the smallest times the number of pairs (Bonferroni). Holm's correction then
runs over the two p-values of every claim of the file that has its runs (not ``few runs``), and
a verdict is ``agrees`` or ``disagrees`` where its adjusted p-value is below alpha, ``not
resolved`` otherwise, ``few runs`` where a value it reads has fewer than --min_runs runs on a
task of its group (the figure then says what the unadjusted tests give). Beside each verdict: a
rank test of the figure's pair (the probability that a run of a scores above one of b, averaged
over the tasks, with its permutation p-value) as a second opinion, whether the p-value is close
enough to alpha that another resampling seed could flip it (``on_the_line``), and for a claim not
resolved, the configurations per task that would resolve it at 80% power.
"""
import dataclasses
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd

from ailgin import registry
from ailgin.study import resampling, sweeps, verdicts
from ailgin.study.analysis import Prepared

AGREES, DISAGREES, UNRESOLVED, FEW = 'agrees', 'disagrees', 'not resolved', 'few runs'

# kind -> the value lists it names. ``better``/``worse``: every value of one above every value of
# the other; ``best_in``: the values ``best`` above every other value; ``small``: every
# ``better`` value within ``tolerance`` of every ``worse`` one and none of them significantly
# below it ("a small gain", "almost as good"); ``same``: no two values differ by ``tolerance``;
# ``matters``: some two values differ by more than ``tolerance``; ``task_dependent``: the best
# value is not the same on every task. The last three read every value of the choice, or those
# of an optional ``values`` list.
KINDS = {'better': ('better', 'worse'), 'best_in': ('best',), 'small': ('better', 'worse'),
         'same': (), 'matters': (), 'task_dependent': ()}

COLUMNS = ['id', 'statement', 'quote', 'choice', 'given', 'kind', 'group', 'verdict',
           'difference', 'ci_low', 'ci_high', 'p_agree', 'p_disagree', 'p_agree_raw',
           'p_disagree_raw', 'on_the_line', 'rank_figure', 'rank_p', 'second_opinion_differs',
           'configs_to_resolve', 'resolves_as', 'figure', 'min_runs_per_value']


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
  quote: str = ''


@dataclasses.dataclass(frozen=True)
class Claims:
  path: str
  tolerance: float
  claims: Tuple[Claim, ...]
  unaddressed: Tuple[Tuple[str, str], ...]  # (statement, why).
  alpha: float = 0.05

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


def _number(data: dict, key: str, default: float, path: str, below_one: bool = False) -> float:
  x = data.get(key, default)
  if (isinstance(x, bool) or not isinstance(x, (int, float)) or x <= 0
      or (below_one and x >= 0.5)):
    allowed = 'a number in (0, 0.5)' if below_one else 'a positive number'
    raise ClaimsError(f'{path}: {key} must be {allowed}, got {x!r}.')
  return float(x)


def _claim(raw: dict, i: int, path: str) -> Claim:
  where = f'{path}: claim {raw.get("id", i)!r}'
  kind = raw.get('kind')
  if kind not in KINDS:
    raise ClaimsError(f'{where}: kind {kind!r}; allowed: {", ".join(KINDS)}.')
  optional = ('quote', 'given', 'group') + (() if KINDS[kind] else ('values',))
  fields = {'id', 'statement', 'choice', 'kind', *optional, *KINDS[kind]}
  if set(raw) - fields or not {'id', 'statement', 'choice'} <= set(raw):
    raise ClaimsError(f'{where}: keys {sorted(raw)}; a {kind} claim has id, statement, choice'
                      f'{"".join(", " + k for k in KINDS[kind])} and optionally '
                      f'{", ".join(optional)}.')
  choice = registry.BY_NAME.get(raw['choice'])
  if choice is None:
    raise ClaimsError(f'{where}: no choice {raw["choice"]!r} (ailgin-choices lists them).')
  values = {}
  for k in KINDS[kind] + (('values',) if 'values' in raw else ()):
    if not isinstance(raw.get(k), list) or len(raw[k]) < (2 if k == 'values' else 1):
      least = 'two' if k == 'values' else 'one'
      raise ClaimsError(f'{where}: {k} must be a list of {least} or more {choice.name} values.')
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
  return Claim(raw['id'], raw['statement'], choice.name, kind, values, given,
               raw.get('group', 'all'), raw.get('quote', ''))


def load(path: str) -> Claims:
  """Reads and checks a claims file (ClaimsError naming what is wrong)."""
  _, data = sweeps.read_toml(path, 'Claims file', ClaimsError)
  unknown = set(data) - {'tolerance', 'alpha', 'claim', 'unaddressed'}
  if unknown:
    raise ClaimsError(f'{path}: unknown keys {sorted(unknown)}; allowed: alpha, claim, '
                      'tolerance, unaddressed.')
  claims, ids = [], set()
  for i, raw in enumerate(data.get('claim', [])):
    claim = _claim(raw, i, path)
    if claim.id in ids:
      raise ClaimsError(f'{path}: claim {claim.id!r}: the id is used twice.')
    ids.add(claim.id)
    claims.append(claim)
  unaddressed = []
  for raw in data.get('unaddressed', []):
    if set(raw) != {'statement', 'why'}:
      raise ClaimsError(f'{path}: an unaddressed entry has statement and why, got {sorted(raw)}.')
    unaddressed.append((raw['statement'], raw['why']))
  return Claims(path, _number(data, 'tolerance', 0.1, path), tuple(claims), tuple(unaddressed),
                _number(data, 'alpha', 0.05, path, below_one=True))


def same_value(a: Any, b: Any) -> bool:
  """Whether a table's value (as the analysis or a CSV holds it) is the claim's value."""
  if isinstance(b, bool) or isinstance(a, bool):
    return str(a) == str(b)
  try:
    return math.isclose(float(a), float(b), rel_tol=1e-9)
  except (TypeError, ValueError):
    return str(a) == str(b)


def _fmt(v: Any) -> str:
  return f'{v:.3g}' if isinstance(v, float) else str(v)


def claim_data(claim: Claim, prep: Prepared, group_tasks: Sequence[str]) -> verdicts.Data:
  """The runs a claim reads and their units: per task of its group, the scores and each unit's
  runs, and each unit's value of the claim's choice (-1 where the choice is inactive or
  ``given`` does not hold). A unit is a configuration (it keeps its value on every task and
  brings all its runs), or a seed of one where every value has a single configuration (a grid's
  cell: its seeds are what varies)."""
  if claim.choice not in prep.choices:
    raise ClaimsError(f'claim {claim.id!r}: no column {claim.choice!r} in these results.')
  j = prep.choices.index(claim.choice)
  hits = None
  if claim.given:
    name, value = claim.given
    if name not in prep.choices:
      raise ClaimsError(f'claim {claim.id!r}: given names {name!r}, not in these results.')
    jg = prep.choices.index(name)
    hits = [k for k, v in enumerate(prep.values[jg]) if same_value(v, value)]
  codes = {}
  for t in group_tasks:
    c = prep.column(t, j).astype(np.int64)
    codes[t] = c if hits is None else np.where(np.isin(prep.column(t, jg), hits), c, -1)
  read = {(cid, int(c)) for t in group_tasks for cid, c in zip(prep.config_ids[t], codes[t])
          if c >= 0}
  per_value = np.bincount([c for _, c in read], minlength=len(prep.values[j]))
  by_seed = len(read) > 0 and per_value.max() == 1
  keys = {t: (np.char.add(np.char.add(prep.config_ids[t].astype(str), '/'),
                          prep.seeds[t].astype(str)) if by_seed else prep.config_ids[t])
          for t in group_tasks}
  ids = np.unique(np.concatenate(list(keys.values())))
  config_codes = np.full(len(ids), -1, np.int64)
  positions = []
  for t in group_tasks:
    k = np.searchsorted(ids, keys[t])
    ok = codes[t] >= 0
    config_codes[k[ok]] = codes[t][ok]  # A unit's value is the same on every task.
    width = int(np.bincount(k, minlength=len(ids)).max(initial=1))
    pos = np.full((len(ids), width), -1, np.int64)
    order = np.argsort(k, kind='stable')
    slot = np.arange(len(k)) - np.searchsorted(k[order], k[order])  # Its unit's n-th run.
    pos[k[order], slot] = order
    positions.append(pos)
  runs = resampling.Runs(tuple(prep.scores[t] for t in group_tasks), tuple(positions),
                         config_codes, len(prep.values[j]))
  return verdicts.Data(tuple(group_tasks), tuple(prep.values[j]), runs)


def _codes(data: verdicts.Data, values: Sequence[Any]) -> Tuple[List[int], List[str]]:
  """The codes of ``values`` among the data's labels, and the values no run has."""
  found: List[int] = []
  absent: List[str] = []
  for v in values:
    hit = [k for k, label in enumerate(data.labels) if same_value(label, v)]
    if hit:
      found.append(hit[0])
    else:
      absent.append(_fmt(v))
  return found, absent


def _read_codes(claim: Claim, data: verdicts.Data) -> Tuple[List[int], List[int], str]:
  """The codes the claim compares (hi, lo; lo empty for the kinds over all values) and why
  there is nothing to compare ('' where there is)."""
  present = [k for k in range(len(data.labels)) if data.counts[:, k].sum() > 0]
  if claim.kind in ('same', 'matters', 'task_dependent'):
    if 'values' in claim.values:
      named, absent = _codes(data, claim.values['values'])
      if absent:
        return named, [], 'no finished run has ' + ', '.join(absent)
      present = [k for k in named if k in present]
    return present, [], '' if len(present) >= 2 else 'fewer than two values in these runs'
  hi_values = claim.values['best'] if claim.kind == 'best_in' else claim.values['better']
  hi, absent = _codes(data, hi_values)
  if claim.kind == 'best_in':
    lo = [k for k in present if k not in hi]
    if not absent and not lo:
      return hi, lo, 'no other value in these runs'
  else:
    lo, absent_lo = _codes(data, claim.values['worse'])
    absent += absent_lo
  return hi, lo, 'no finished run has ' + ', '.join(absent) if absent else ''


def _row(c: Claim, **kw: Any) -> Dict[str, Any]:
  row: Dict[str, Any] = dict.fromkeys(COLUMNS, math.nan)
  row.update(id=c.id, statement=c.statement, quote=c.quote, choice=c.choice, kind=c.kind,
             group=c.group, given=f'{c.given[0]} = {c.given[1]}' if c.given else '',
             rank_figure='', figure='', resolves_as='', on_the_line=False,
             second_opinion_differs=False)
  row.update(kw)
  return row


def evaluate(claims: Claims, prep: Prepared, configs_per_task: float, resamples: int = 3000,
             seed: int = 0, min_runs: int = 20) -> pd.DataFrame:
  """One row per claim (COLUMNS): its verdict, the pair it rests on (difference and 90%
  interval), the tests' p-values (raw and Holm-adjusted over the file), the rank test's second
  opinion, and for a claim not resolved the configurations per task that would resolve it."""
  groups = {**{t: (t,) for t in prep.tasks}, **prep.groups}
  tests: Dict[int, verdicts.ClaimTest] = {}
  few: Dict[int, verdicts.ClaimTest] = {}
  rows: List[Dict[str, Any]] = []
  for c in claims.claims:
    if c.group not in groups:
      raise ClaimsError(f'{claims.path}: claim {c.id!r} reads group {c.group!r}, which these runs '
                        f'do not have; they have: {", ".join(sorted(groups))}.')
    data = claim_data(c, prep, groups[c.group])
    hi, lo, nothing = _read_codes(c, data)
    if nothing:
      rows.append(_row(c, verdict=FEW, figure=nothing, min_runs_per_value=0))
      continue
    fewest = int(data.counts[:, hi + lo].min())
    rng = np.random.default_rng([seed, verdicts.stable_hash(c.id)])
    test = verdicts.test_claim(c.kind, data, hi, lo, claims.tolerance, claims.alpha,
                                  resamples, rng)
    rows.append(_row(c, min_runs_per_value=fewest, **test.columns()))
    (tests if fewest >= min_runs else few)[len(rows) - 1] = test
  family = [p for t in tests.values() for p in (t.p_agree, t.p_disagree)]
  adjusted = verdicts.holm(family)
  for k, (i, test) in enumerate(tests.items()):
    rows[i].update(test.verdict_columns(adjusted[2 * k], adjusted[2 * k + 1], claims.alpha,
                                        resamples, len(family), configs_per_task))
  for i, test in few.items():
    raw = verdicts.verdict(test.p_agree, test.p_disagree, claims.alpha)
    rows[i].update(verdict=FEW, figure=test.figure + f' (unadjusted, on these runs: {raw})')
  return pd.DataFrame(rows, columns=COLUMNS)
