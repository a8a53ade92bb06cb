"""The stages of an analysis, in order: each computes one output from the runs and the outputs
of the stages before it, and most render a section of the report.

A stage is ``Stage(name, compute, section)``: ``compute(inputs, tables)`` returns its output
(None where the options leave it out), which ailgin.study.pipeline stores as the field ``name``
of ``Tables`` and, for a table, writes as ``NAME.csv`` (unless ``csv=False``);
``section(page, tables)`` returns the report's Markdown lines for it (drawing its figures
through ``page``), in the order of ``STAGES``. A new statistic is its function, its field of
``Tables``, its stage here and its test (docs/architecture.md).
"""
import dataclasses
import math
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, TypeVar

import pandas as pd

from ailgin.study import aggregates, analysis, claims as claims_lib, curves, figures, interactions
from ailgin.study.curves import Curves
from ailgin.study.report import Page, md_table

Pair = Tuple[str, str]


@dataclasses.dataclass(frozen=True)
class Options:
  """How to analyse (each field is the ailgin-analyze flag of the same name)."""
  score: str = 'avg'  # avg, final, raw_avg or raw_final (ailgin.study.results.SCORES).
  failed: str = 'exclude'  # Runs not done: exclude, or zero (scored as the random policy).
  choices: Sequence[str] = ()  # The choices to analyse; () for every choice column.
  pairs: Sequence[Tuple[str, str]] = ()  # Two-choice analyses (A panels, B bars).
  num_interactions: int = 3  # The strongest interactions added to the pairs.
  num_halves: int = 20  # Random halves behind the percentiles' error bars.
  bootstrap_reps: int = 1000  # Stratified bootstrap samples of the IQM.
  min_runs: int = 20  # Cells where a task has fewer runs are flagged.
  num_curves: int = 5  # Top configurations per task in the training curves.
  seed: int = 0  # Of the halves, the bootstraps and the permutations.
  figures: bool = True  # The PNG figures and the report.
  best_variant: Optional[Tuple[str, Sequence[str]]] = None  # (C, [V1, V2...]).
  cells: Sequence[str] = ()  # Choices whose cells get their mean curves.
  reruns: bool = False  # Each results file reruns part of the ones before it.
  claims: Optional[claims_lib.Claims] = None  # The paper's statements to read.
  project_runs: int = 0  # Runs per task to project the percentile's spread to (0: none).
  claims_resamples: int = 3000  # Permutations and bootstrap samples of each claim's tests.


@dataclasses.dataclass
class Tables:
  """Every stage's output; None where it was not computed (the options leave it out)."""
  percentiles: Optional[pd.DataFrame] = None  # Conditional 95th percentile per choice value.
  top5: Optional[pd.DataFrame] = None  # Top-5% ratio per choice value and task.
  importance: Optional[pd.DataFrame] = None
  quantiles: Optional[pd.DataFrame] = None  # Score quantiles per task.
  curves: Optional[Curves] = None  # Top configurations' curves (with figures only).
  budget: Optional[pd.DataFrame] = None  # Expected best of k configurations.
  strongest: Optional[pd.DataFrame] = None  # The pairs of choices that interact most.
  pairs: Optional[List[Pair]] = None  # The two-choice analyses made.
  interactions: Optional[pd.DataFrame] = None
  best_variants: Optional[pd.DataFrame] = None
  cells: Optional[pd.DataFrame] = None
  spread: Optional[pd.DataFrame] = None
  claims: Optional[pd.DataFrame] = None
  iqm: Optional[pd.DataFrame] = None


@dataclasses.dataclass(frozen=True)
class Inputs:
  """What every stage reads: the runs analysed and how to analyse them."""
  runs: pd.DataFrame
  counts: Dict[str, Any]  # The runs read, not done, unscored and analysed.
  prep: analysis.Prepared
  options: Options
  requested: List[Pair]  # The --pairs, claims' and --best_variant's pairs present in the runs.
  set_by: Dict[str, str]  # {B: A} where choice A sets B in these runs (interactions.set_by).
  progress: Callable[[str, int, int], None]


Compute = Callable[[Inputs, Tables], Any]
Section = Callable[[Page, Tables], List[str]]


@dataclasses.dataclass(frozen=True)
class Stage:
  name: str  # Its field of Tables and the name of its CSV.
  compute: Compute
  section: Optional[Section] = None  # Its part of the report, if any.
  csv: bool = True  # A table output is written as NAME.csv.


T = TypeVar('T')


def need(value: Optional[T], name: str) -> T:
  """A stage's output that a later one reads."""
  if value is None:
    raise ValueError(f'the {name} stage has not run')
  return value


def _percentiles(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  o = inputs.options
  return analysis.conditional_percentile(inputs.prep, 0.95, o.num_halves, o.seed, o.min_runs,
                                         inputs.progress)


def _per_choice_section(page: Page, tables: Tables) -> List[str]:
  """A choice's figure (percentiles per group and task, top-5% ratios); a choice with one value
  in these runs (a sweep's binding) has nothing to compare."""
  prep = page.prep
  md = ['## Per choice', '']
  for j, choice in enumerate(prep.choices):
    if len(prep.values[j]) > 1:
      body = page.figure(f'choice_{page.slug(choice)}.png', choice, figures.choice_figure,
                         choice, prep.values[j], need(tables.percentiles, 'percentiles'),
                         need(tables.top5, 'top5'), list(prep.groups), prep.tasks)
    elif prep.values[j]:
      body = f'One value in these runs ({prep.values[j][0]}): nothing to compare.'
    else:
      body = 'Inactive in every run (its parent choice never took the value it needs).'
    md += [f'### {choice}', '', body, '']
    page.progress('figures', j + 1, len(prep.choices))
  return md


def _top5(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  return analysis.top_ratio(inputs.prep)


def _importance(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  table = analysis.importance(need(tables.percentiles, 'percentiles'))
  table['set_by'] = [inputs.set_by.get(c, '') for c in table['choice']]
  return table


def _importance_section(page: Page, tables: Tables) -> List[str]:
  set_by = page.summary['set_by']
  md = ['## Choices by importance', '',
        'Spread of the conditional 95th percentile across a choice\'s values (all tasks).', '']
  if set_by:
    md += ['`set_by`: in these runs each value of that choice comes with one value of this one, '
           'so this choice\'s spread repeats that one\'s and the two have no two-choice '
           f'analysis ({"; ".join(f"{a} sets {b}" for b, a in set_by.items())}).', '']
  table = need(tables.importance, 'importance')
  columns = ['choice', 'importance', 'best_value', 'best_p95', 'worst_value', 'worst_p95']
  return md + [page.figure('importance.png', 'importance', figures.importance_figure, table), '',
               md_table(table, columns + (['set_by'] if set_by else [])), '']


def _quantiles(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  return analysis.quantile_table(inputs.runs)


def _quantiles_section(page: Page, tables: Tables) -> List[str]:
  return ['## Score quantiles per task', '',
          md_table(need(tables.quantiles, 'quantiles'),
                   ['task', 'score', 'q90', 'q95', 'q99', 'max', 'n_runs']), '']


def _curves(inputs: Inputs, tables: Tables) -> Optional[Curves]:
  o = inputs.options
  return curves.top_configurations(inputs.runs, o.num_curves, o.score) if o.figures else None


def _curves_section(page: Page, tables: Tables) -> List[str]:
  if not tables.curves:
    return []
  return ['## Training curves of the top configurations', '',
          page.figure('curves.png', 'curves', figures.curves_figure, tables.curves), '']


def _budget(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  return aggregates.expected_best(inputs.prep)


def _budget_section(page: Page, tables: Tables) -> List[str]:
  top_choices = list(need(tables.importance, 'importance')['choice'][:6])
  if not top_choices:
    return []
  return ['## Expected best score of k random configurations', '',
          page.figure('budget.png', 'budget', figures.budget_figure,
                      need(tables.budget, 'budget'), top_choices), '']


def _strongest(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  return interactions.strongest_interactions(inputs.prep, inputs.options.num_interactions, 0.95,
                                             'all', None, inputs.progress)


def _pairs(inputs: Inputs, tables: Tables) -> List[Pair]:
  """The requested pairs where neither choice sets the other, then the strongest."""
  set_by = inputs.set_by
  chosen = [(a, b) for a, b in inputs.requested if set_by.get(a) != b and set_by.get(b) != a]
  strongest = need(tables.strongest, 'strongest')
  return chosen + [p for p in zip(strongest['choice_a'], strongest['choice_b'])
                   if p not in chosen]


def _interactions(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  o = inputs.options
  made = [interactions.interaction(inputs.prep, a, b, 0.95, o.num_halves, o.seed, o.min_runs)
          for a, b in need(tables.pairs, 'pairs')]
  return (pd.concat(made, ignore_index=True) if made else
          pd.DataFrame(columns=interactions.INTERACTION_COLUMNS))


def _interactions_section(page: Page, tables: Tables) -> List[str]:
  pairs = need(tables.pairs, 'pairs')
  if not pairs:
    return []
  prep = page.prep
  strength = {(s['choice_a'], s['choice_b']): s['strength']
              for s in page.summary['strongest_interactions']}
  md = ['## Two-choice analyses', '']
  for a, b in pairs:
    note = f' (interaction strength {strength[(a, b)]:.3f})' if (a, b) in strength else ''
    image = page.figure(f'interaction_{page.slug(a)}__{page.slug(b)}.png', f'{a} x {b}',
                        figures.interaction_figure, need(tables.interactions, 'interactions'),
                        a, b, prep.values[prep.choices.index(a)],
                        prep.values[prep.choices.index(b)], list(prep.groups))
    md += [f'### {a} × {b}{note}', '', image, '']
  return md


def _best_variants(inputs: Inputs, tables: Tables) -> Optional[pd.DataFrame]:
  o = inputs.options
  if not o.best_variant:
    return None
  return curves.best_variants(inputs.runs, o.best_variant[0], o.best_variant[1], o.score)


def _best_variants_section(page: Page, tables: Tables) -> List[str]:
  if tables.best_variants is None:
    return []
  choice, variants = page.summary['best_variant']
  fixed = [v for v in variants if page.summary['set_by'].get(v) == choice]
  note = (f' Here {choice} sets {", ".join(fixed)} (one variant per value): the comparison is '
          'at those variants, not a search for the best.' if fixed else '')
  image = page.figure('best_variants.png', 'best variants', figures.best_variant_figure,
                      tables.best_variants, choice, variants)
  return [f'## {choice} at its best variant of {", ".join(variants)}', '',
          f'Per task and {choice}: the variant with the best mean score over its runs (seeds), '
          f'its mean normalized curve below.{note}', '', image, '',
          md_table(tables.best_variants, ['task', choice, *variants, 'mean', 'std', 'n_runs']), '']


def _cells(inputs: Inputs, tables: Tables) -> Optional[pd.DataFrame]:
  cells = inputs.options.cells
  return curves.cell_curves(inputs.runs, list(cells)) if cells else None


def _cells_section(page: Page, tables: Tables) -> List[str]:
  cells = tables.cells
  if cells is None:
    return []
  choices = curves.cell_choices(cells)
  last = cells[cells['eval_index'] == cells['eval_index'].max()]
  return [f'## Curves per cell of {" × ".join(choices)}', '',
          'Mean over each cell\'s runs of the normalized return and of the length of the '
          'training episodes before each evaluation; the table gives them at the last '
          'evaluation.', '', page.figure('cells.png', 'cells', figures.cells_figure, cells,
                                         choices), '',
          md_table(last, ['task', *choices, 'normalized_return', 'episode_length', 'n_runs']), '']


def _spread(inputs: Inputs, tables: Tables) -> Optional[pd.DataFrame]:
  """A sample quantile's std goes as n^-1/2; spread.csv shows these runs' own."""
  o = inputs.options
  if not o.project_runs:
    return None
  return aggregates.spread_by_runs(inputs.runs, o.score, num_halves=o.num_halves, seed=o.seed,
                                   choices=inputs.prep.choices)


def spread_projection(spread: Optional[pd.DataFrame], project_runs: int) -> Optional[dict]:
  """summary.json's spread: the factor sqrt(n / N) of the std at N = ``project_runs`` runs per
  task, and the measured exponent b of std ~ n^b."""
  if spread is None:
    return None
  now = float(spread['runs_per_task'].max())
  return {'runs_per_task': project_runs, 'runs_per_task_now': now,
          'factor': math.sqrt(now / project_runs),
          'measured_exponent': aggregates.spread_exponent(spread)}


def _spread_section(page: Page, tables: Tables) -> List[str]:
  info = page.summary['spread']
  if tables.spread is None or info is None:
    return []
  return ['## Spread of the 95th percentile', '',
          'The median over the choices\' values (all tasks) of the std over random halves, on '
          'random subsets of each task\'s runs (10 draws per fraction). A sample quantile\'s '
          f'std goes as n^-1/2: at {info["runs_per_task"]} runs per task instead of '
          f'{info["runs_per_task_now"]:g}, the spread would be {info["factor"]:.2f} × today\'s; '
          f'the fit std ∝ n^b to the table gives b = {info["measured_exponent"]:.2f}.', '',
          md_table(tables.spread, ['fraction', 'runs_per_task', 'p95_std', 'cells']), '']


def _claims(inputs: Inputs, tables: Tables) -> Optional[pd.DataFrame]:
  o = inputs.options
  if o.claims is None:
    return None
  per_task = inputs.runs.groupby('task')
  configs = float((per_task['config_id'].nunique() if 'config_id' in inputs.runs else
                   per_task.size()).mean())
  return claims_lib.evaluate(o.claims, inputs.prep, configs, o.claims_resamples, o.seed,
                             o.min_runs)


def _claims_section(page: Page, tables: Tables) -> List[str]:
  info = page.summary['claims']
  if tables.claims is None:
    return []
  md = ['## Claims', '',
        f'Each statement of `{info["file"]}` read on the conditional 95th percentile of all its '
        'runs (the mean over the tasks of its group) by two tests, one for agrees and one for '
        'disagrees (ailgin.study.claims): a permutation test of a difference (the values '
        'reassigned among the configurations, max-T over the pairs a claim looks at all of) or '
        'an equivalence test of a sameness (every pair\'s '
        f'{100 * (1 - 2 * info["alpha"]):g}% bootstrap interval inside '
        f'±{info["tolerance"]:g}), {info["resamples"]} resamples each; p-values '
        f'Holm-adjusted over the file, verdicts at alpha {info["alpha"]:g}. Few runs: a value '
        'it reads has fewer than --min_runs runs on a task. The rank test is a second opinion; '
        'on the line: another resampling seed could flip the verdict.', '',
        md_table(tables.claims, ['id', 'given', 'verdict', 'figure', 'p_agree', 'p_disagree',
                                 'on_the_line', 'rank_figure', 'configs_to_resolve',
                                 'resolves_as']), '']
  if info['unaddressed']:
    md += ['### Not addressed by these runs', '', '| statement | why |', '|---|---|']
    md += [f'| {s} | {w} |' for s, w in info['unaddressed']] + ['']
  return md


def _iqm(inputs: Inputs, tables: Tables) -> pd.DataFrame:
  o = inputs.options
  return aggregates.iqm(inputs.prep, o.bootstrap_reps, o.seed, 50, 0.95, inputs.progress)


def _iqm_section(page: Page, tables: Tables) -> List[str]:
  table = need(tables.iqm, 'iqm')
  return ['## Interquartile mean (stratified bootstrap 95% CI), all tasks', '',
          md_table(table[table['group'] == 'all'],
                   ['choice', 'value', 'iqm', 'ci_low', 'ci_high', 'n_runs']), '']


STAGES: Sequence[Stage] = (
    Stage('percentiles', _percentiles, _per_choice_section),
    Stage('top5', _top5),  # Shown in each choice's figure.
    Stage('importance', _importance, _importance_section),
    Stage('quantiles', _quantiles, _quantiles_section),
    Stage('curves', _curves, _curves_section),
    Stage('budget', _budget, _budget_section),
    Stage('strongest', _strongest, csv=False),  # In summary.json and the two-choice headings.
    Stage('pairs', _pairs),
    Stage('interactions', _interactions, _interactions_section),
    Stage('best_variants', _best_variants, _best_variants_section),
    Stage('cells', _cells, _cells_section),
    Stage('spread', _spread, _spread_section),
    Stage('claims', _claims, _claims_section),
    Stage('iqm', _iqm, _iqm_section),
)
