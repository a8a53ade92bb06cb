"""An analysis of a sweep's results: its options and its run through the stages
(ailgin.study.stages), in order, into a directory of tables, figures and a report.

  tables, summary = pipeline.run('sweep/results.csv', 'analysis', pipeline.Options(min_runs=5))

``ailgin-analyze`` is this function's command line.
"""
import os
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import pandas as pd

from ailgin.run import runio
from ailgin.study import analysis, interactions, report, results, stages
from ailgin.study.stages import Options

Source = Union[str, Sequence[str], pd.DataFrame]


def _requested_pairs(prep: analysis.Prepared, options: Options) -> List[Tuple[str, str]]:
  """The --pairs, then the pairs the claims' ``given`` needs, present in these runs."""
  wanted = list(options.pairs) + [p for p in (options.claims.pairs() if options.claims else [])
                                  if p not in options.pairs]
  return [(a, b) for a, b in wanted if a in prep.choices and b in prep.choices]


def _inputs(df: pd.DataFrame, options: Options, progress: Callable,
            seconds: Dict[str, float]) -> stages.Inputs:
  """The runs analysed, prepared, and which choice sets which among the pairs looked at."""
  start = time.time()
  runs, counts = analysis.select_runs(df, options.score, options.failed)
  if not len(runs):
    hint = (' (their tasks have no expert score: --score=raw_avg analyses raw returns)'
            if counts['unscored'] and options.score in results.NORMALIZED_SCORES else '')
    raise results.ResultsError(f'No run to analyse: {counts}{hint}')
  seconds['select'] = round(time.time() - start, 2)
  start = time.time()
  prep = analysis.Prepared(runs, options.score, options.choices or None)
  seconds['prepare'] = round(time.time() - start, 2)
  requested = _requested_pairs(prep, options)
  looked_at = list(requested)
  if options.best_variant:
    choice, variants = options.best_variant
    looked_at += [(choice, v) for v in variants if choice in prep.choices and v in prep.choices]
  return stages.Inputs(runs, counts, prep, options, requested, interactions.set_by(runs, looked_at),
                       progress)


def _summary(source: Source, df: pd.DataFrame, inputs: stages.Inputs, tables: stages.Tables,
             seconds: Dict[str, float]) -> Dict[str, Any]:
  o, prep = inputs.options, inputs.prep
  claims = o.claims
  return {'results': None if isinstance(source, pd.DataFrame) else source, 'reruns': o.reruns,
          'replaced_by_reruns': df.attrs.get('replaced', 0), 'score': o.score,
          'counts': inputs.counts, 'tasks': prep.tasks,
          'groups': {g: list(t) for g, t in prep.groups.items()}, 'choices': prep.choices,
          'pairs': [list(p) for p in stages.need(tables.pairs, 'pairs')],
          'set_by': inputs.set_by,
          'strongest_interactions': stages.need(tables.strongest, 'strongest').to_dict('records'),
          'num_halves': o.num_halves, 'bootstrap_reps': o.bootstrap_reps,
          'min_runs': o.min_runs, 'seed': o.seed,
          'best_variant': o.best_variant and [o.best_variant[0], list(o.best_variant[1])],
          'claims': claims and {'file': claims.path, 'tolerance': claims.tolerance,
                                'alpha': claims.alpha, 'resamples': o.claims_resamples,
                                'unaddressed': [list(u) for u in claims.unaddressed]},
          'spread': stages.spread_projection(tables.spread, o.project_runs),
          'stage_seconds': seconds}


def run(source: Source, out: str, options: Options = Options(),
        progress: Optional[Callable[[str, int, int], None]] = None
        ) -> Tuple[stages.Tables, Dict[str, Any]]:
  """Every stage of the analysis of ``source`` (a results file, several analysed as one, or a
  DataFrame) into directory ``out``: each table as NAME.csv, summary.json and, with
  ``options.figures``, figures/ and report.md / report.html. Returns the tables and the summary
  (with each stage's seconds)."""
  say = progress or (lambda *a: None)
  df = (results.clean(source) if isinstance(source, pd.DataFrame) else
        results.read_results(source, options.reruns))
  seconds: Dict[str, float] = {}
  inputs = _inputs(df, options, say, seconds)
  os.makedirs(out, exist_ok=True)
  tables = stages.Tables()
  for stage in stages.STAGES:
    start = time.time()
    setattr(tables, stage.name, stage.compute(inputs, tables))
    seconds[stage.name] = round(time.time() - start, 2)
  for stage in stages.STAGES:
    output = getattr(tables, stage.name)
    if stage.csv and isinstance(output, pd.DataFrame):
      runio.atomic_write(os.path.join(out, f'{stage.name}.csv'), output.to_csv(index=False))
  summary = _summary(source, df, inputs, tables, seconds)
  if options.figures:
    start = time.time()
    page = report.Page(out, inputs.prep, summary, say)
    report.write(page, [stage.section(page, tables) for stage in stages.STAGES if stage.section])
    seconds['figures_and_report'] = round(time.time() - start, 2)
  runio.write_json(os.path.join(out, 'summary.json'), summary)
  return tables, summary
