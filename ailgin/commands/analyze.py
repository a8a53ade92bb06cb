"""ailgin-analyze: the paper's tables, figures and a report from a sweep's results.

  ailgin-sweep --workdir=/tmp/sweep --export=/tmp/sweep/results.csv
  ailgin-analyze --results=/tmp/sweep/results.csv --out=/tmp/sweep/analysis
  ailgin-analyze --results=/tmp/sweep/results.csv,/tmp/follow_up/results.csv --out=/tmp/both
  ailgin-analyze --results=/tmp/sweep/results.csv,/tmp/rerun/results.csv --reruns --out=/tmp/new

Writes to --out:
  percentiles.csv   choice, value, group, p95_all, p95_mean, p95_std, n_runs, few_runs
  top5.csv          choice, value, task, top5_ratio, n_top, n_runs
  quantiles.csv     task, score, q90, q95, q99, max, n_runs
  importance.csv    choice, importance, best_value, best_p95, worst_value, worst_p95, num_values,
                    set_by (the choice of a --pairs or --best_variant pair that fixes this one's
                    value in these runs; that pair's two-choice analysis is left out)
  interactions.csv  choice_a, value_a, choice_b, value_b, group, p95_all, p95_mean, p95_std,
                    n_runs, few_runs (the pairs of --pairs and the strongest found)
  iqm.csv           choice, value, group, iqm, ci_low, ci_high, n_runs
  budget.csv        choice, value, group, k, expected_best
  best_variants.csv with --best_variant=C:V1,V2: task, C, V1, V2, mean, std, n_runs, norm_eval_*
  cells.csv         with --cells=A,B: task, A, B, eval_index, normalized_return, episode_length,
                    n_runs (means over each cell's runs: the curves of a grid sweep)
  claims.csv        with --claims=FILE: id, statement, quote, choice, given, kind, group,
                    verdict, difference, ci_low, ci_high, p_agree, p_disagree (Holm-adjusted
                    over the file), p_agree_raw, p_disagree_raw, on_the_line, rank_figure,
                    rank_p, second_opinion_differs, configs_to_resolve, resolves_as, figure,
                    min_runs_per_value (ailgin.study.claims)
  spread.csv        with --project_runs=N: fraction, runs_per_task, p95_std, cells (the median
                    spread of the percentile over random subsets of the runs; summary.json's
                    spread: the factor sqrt(n / N) of a sample quantile's std at N runs per
                    task, and the exponent b of the fit std ~ n^b to spread.csv)
  summary.json      run counts, settings
  figures/*.png, report.md, report.html (figures/ keeps the report's figures only: a PNG that an
                    earlier analysis wrote there and this report does not show is removed)

``group`` is a task or a task group (all, Gym, Adroit, Adroit-expert, Adroit-human). Scores are
normalized (0 = random policy, 1 = expert); ``--score`` picks avg (the area under the curve,
the paper's measure) or final, or raw_avg / raw_final of the raw returns (a task without an
expert score). Cells where a task has fewer than --min_runs runs are flagged
(few_runs) and hatched in the figures.
"""
import logging
import sys
import time
from typing import TYPE_CHECKING, Any, List, Optional, Sequence, Tuple

from absl import app
from absl import flags

from ailgin.commands import cli
from ailgin.study import schema

if TYPE_CHECKING:
  from ailgin.study import pipeline

flags.DEFINE_list('results', None, 'The results table of ailgin-sweep --export (.csv or .parquet); '
                  'several, comma-separated, are analysed as one (run ids prefixed with their '
                  "directories' names).")
flags.DEFINE_boolean('reruns', False, 'Each --results file reruns part of the ones before it: its '
                     'runs replace theirs of the same task, seed and choice values.')
flags.DEFINE_enum('score', 'avg', list(schema.SCORES), 'Score analysed: avg (mean of the '
                  'normalized evaluations, the paper\'s) or final (last one); raw_avg or '
                  'raw_final: the same of the raw returns, for a task without an expert score '
                  '(its figures over several tasks then mix their scales).')
flags.DEFINE_enum('failed', 'exclude', list(schema.FAILED), 'Runs not done: exclude, or '
                  'score them 0 (the random policy).')
flags.DEFINE_list('choices', [], 'Choices to analyse (default: every choice column).')
flags.DEFINE_list('pairs', ['regularizer:gail_discriminator_learning_rate'],
                  'Two-choice analyses A:B (A panels, B bars); pairs absent from the results '
                  'are skipped.')
flags.DEFINE_string('best_variant', None, 'C:V1,V2: per task and value of choice C, keep the '
                    'combination of V1, V2... with the best mean score (the paper\'s regularizer '
                    'comparison: regularizer:gail_discriminator_learning_rate,obs_normalization).')
flags.DEFINE_list('cells', [], 'Choices whose value combinations (cells) get their mean curves of '
                  'normalized return and training-episode length (cells.csv, cells.png).')
flags.DEFINE_string('claims', None, 'A claims file (TOML, ailgin.study.claims): the paper\'s '
                    'statements, each read against these runs (claims.csv, the report\'s '
                    'Claims section); the two-choice analyses their `given` needs are added.')
flags.DEFINE_integer('project_runs', 0, 'Runs per task to project the spread of the percentile to '
                     '(e.g. the configurations a sweep will have): measured on random subsets of '
                     'these runs (spread.csv). 0: no projection.', lower_bound=0)
flags.DEFINE_integer('num_interactions', 3, 'How many of the strongest interactions to add.')
flags.DEFINE_integer('num_halves', 20, 'Random halves for the percentile error bars.')
flags.DEFINE_integer('claims_resamples', 3000, 'Permutations and bootstrap samples behind each '
                     "claim's tests.", lower_bound=1000)
flags.DEFINE_integer('bootstrap_reps', 1000, 'Stratified bootstrap samples of the IQM.')
flags.DEFINE_integer('min_runs', 20, 'Cells where a task has fewer runs are flagged.')
flags.DEFINE_integer('num_curves', 5, 'Top configurations per task in the training curves.')
flags.DEFINE_integer('stats_seed', 0, 'Seed of the halves and the bootstrap.')
flags.DEFINE_boolean('figures', True, 'Write the PNG figures and the report.')
FLAGS = flags.FLAGS


class Progress:
  """One line per stage on stderr, rewritten at most twice a second."""

  def __init__(self, stream: Any = sys.stderr):
    self.stream, self.last = stream, 0.0

  def __call__(self, stage, done, total):
    now = time.time()
    if done == total or now - self.last > 0.5:
      end = '\n' if done == total else '\r'
      self.stream.write(f'[analyze] {stage}: {done}/{total}{end}')
      self.stream.flush()
      self.last = now


def _split(text, flag, form):
  head, sep, tail = (text or '').partition(':')
  if not sep or not head or not tail:
    raise app.UsageError(f'--{flag}: {text!r} is not of the form {form}')
  return head, tail


def parse_pairs(pairs: Sequence[str]) -> List[Tuple[str, str]]:
  return [_split(p, 'pairs', 'choice_a:choice_b') for p in pairs]


def parse_best_variant(text: Optional[str]) -> Optional[Tuple[str, List[str]]]:
  choice, variants = _split(text, 'best_variant', 'choice:variant1,variant2')
  return choice, variants.split(',')


def options_from_flags() -> 'pipeline.Options':
  # pylint: disable-next=import-outside-toplevel,redefined-outer-name
  from ailgin.study import claims as claims_lib, pipeline
  return pipeline.Options(
      score=FLAGS.score, failed=FLAGS.failed, choices=FLAGS.choices,
      pairs=parse_pairs(FLAGS.pairs), num_interactions=FLAGS.num_interactions,
      num_halves=FLAGS.num_halves, bootstrap_reps=FLAGS.bootstrap_reps, min_runs=FLAGS.min_runs,
      num_curves=FLAGS.num_curves, seed=FLAGS.stats_seed, figures=FLAGS.figures,
      best_variant=parse_best_variant(FLAGS.best_variant) if FLAGS.best_variant else None,
      cells=FLAGS.cells, reruns=FLAGS.reruns,
      claims=claims_lib.load(FLAGS.claims) if FLAGS.claims else None,
      project_runs=FLAGS.project_runs, claims_resamples=FLAGS.claims_resamples)


def main(argv: Sequence[str]) -> None:
  if len(argv) > 1:
    raise app.UsageError(f'Unexpected arguments: {argv[1:]}')
  if not FLAGS.results:
    raise app.UsageError('--results is required.')
  out = cli.require_out()
  # Before pyplot is imported: its font manager's INFO lines would reach absl's stderr.
  logging.getLogger('matplotlib').setLevel(logging.WARNING)
  # After the flags are parsed, so that --help answers at once.
  # pylint: disable-next=import-outside-toplevel,redefined-outer-name
  from ailgin.study import claims as claims_lib, pipeline, results
  try:
    _, summary = pipeline.run(FLAGS.results, out, options_from_flags(), Progress())
  except (results.ResultsError, claims_lib.ClaimsError) as e:
    sys.exit(f'ailgin-analyze: {e}')
  c = summary['counts']
  treated = 'excluded' if c['failed_treatment'] == 'exclude' else 'scored 0'
  print(f'analysed {c["analysed"]} of {c["runs"]} runs ({c["not_done"]} not done, {treated}; '
        f'{c["unscored"]} without a {FLAGS.score} score) -> {out}/report.html')


def console_main() -> None:
  cli.run(main, __doc__, __name__, shared=('out',))


if __name__ == '__main__':
  console_main()
