"""ailgin-sweep: run a sweep's (configuration, task, seed) runs, each as its own process.

  ailgin-sweep --sweep=launch/sweeps/smoke.toml --workdir=DIR [--workers=2]
  ailgin-sweep --sweep=... --workdir=DIR --dry_run      # print the commands only
  ailgin-sweep --workdir=DIR --status                   # the index's summary, each running
                                                        # run's progress, each failed run's error
  ailgin-sweep --workdir=DIR --export=results.csv       # the analysis input (or .parquet)
  ailgin-sweep --workdir=DIR --portable_copy=NEW        # the sweep in a few MB, to move
  ailgin-sweep --workdir=DIR --portable_copy=NEW.tar.gz # the same as one archive
  ailgin-sweep --workdir=NEW --unpack=COPY.tar.gz       # an archive back into a directory
  ailgin-sweep --workdir=DIR --portable_copy=P2.tar.gz --since_copies=COPY.tar.gz
                                # only the runs COPY lacks: a sweep kept in parts, each its new runs
  ailgin-sweep --workdir=NEW --unpack=COPY.tar.gz,P2.tar.gz  # the parts back into one directory

  ailgin-sweep --sweep=... --workdir=DIR --backend=ray [--ray_address=auto]

Runs are separate processes (gin state is global) launched by an executor: the local one, a
pool of ``--workers`` concurrent subprocesses, or the Ray one, a Ray task per run (on this
machine, or on a cluster with --ray_address; DIR must then be on storage every node sees).
A run's process is killed with the driver (or Ray worker) that started it. The driver (one
per directory: a second one is refused, DIR/driver.lock) is the only writer of the sweep index,
DIR/index.sqlite (run id, configuration, task, seed, status, error, times, scores). Re-running
the same command skips finished runs and re-queues failed and unfinished ones, which resume from
their own checkpoints (DIR/runs/<run id>/). A run whose directory holds its result.json is
finished: --portable_copy writes those runs without their checkpoints and leaves the started
ones out (they start again, and end as uninterrupted runs would), so the sweep's command with
--workdir=NEW goes on from the finished runs, on any machine. A copy whose name ends in .tar.gz
is one archive of those runs (without their TensorBoard events: train.jsonl and eval.jsonl hold
the same scalars), the same bytes for the same runs; --unpack reads it into a new --workdir. A
long sweep committed as it goes is kept in parts: --since_copies leaves out the runs its earlier
parts hold, and --unpack takes the parts together.
"""
import os
import signal
import sys
from typing import Sequence

from absl import app
from absl import flags

from ailgin.commands import cli

flags.DEFINE_string('sweep', None, 'Sweep file (TOML, e.g. launch/sweeps/main.toml).')
flags.DEFINE_integer('workers', 1, 'Runs at once (local backend).')
flags.DEFINE_enum('backend', 'local', ['local', 'ray'], 'local: a pool of --workers subprocesses; '
                  'ray: one Ray task per run (pip install -e .[ray]).')
flags.DEFINE_string('ray_address', None, 'Ray cluster to join (e.g. "auto" or "ray://host:10001"); '
                    'default: start Ray on this machine.')
flags.DEFINE_integer('cores_per_run', 1, 'CPU cores each run is pinned to (its affinity, which '
                     "also sizes XLA's thread pools), claimed so that no two runs of any sweep on "
                     'a machine share one; a run waits for free cores. 0: no pinning.')
flags.DEFINE_float('ray_cpus_per_run', None, 'CPUs Ray reserves for each run (default: '
                   '--cores_per_run, at least 1).')
flags.DEFINE_float('ray_gpus_per_run', 0, 'GPUs Ray reserves for each run.')
flags.DEFINE_integer('ray_max_retries', 3, 'Retries of a run whose Ray worker or node dies.')
flags.DEFINE_integer('max_runs', None, 'Stop after queueing this many runs (for trying a sweep).')
flags.DEFINE_boolean('dry_run', False, 'Print the commands of the pending runs and exit.')
flags.DEFINE_boolean('status', False, "Print the index summary, each running run's progress and "
                     "each failed run's error, and exit.")
flags.DEFINE_list('unpack', None, 'Unpack this portable copy archive (.tar.gz, written by '
                  '--portable_copy), or its parts (A.tar.gz,B.tar.gz), into the new --workdir and '
                  'exit; the sweep\'s command then goes on from its runs.')
flags.DEFINE_list('since_copies', [], 'With --portable_copy: write only the finished '
                  'runs these earlier archives of the sweep (A.tar.gz,B.tar.gz) do not hold, the '
                  'next part of a sweep kept in parts.')
flags.DEFINE_string('export', None,
                    'Write the results table to this file (.csv or .parquet) and exit.')
FLAGS = flags.FLAGS
DRIVER_STOP = ('stopping: no new run starts, the running ones are passed the signal and write '
               'their checkpoints')


def _unpack(workdir: str) -> None:
  from ailgin.study.exports import unpack  # pylint: disable=import-outside-toplevel
  try:
    count = unpack(FLAGS.unpack, workdir)
  except (OSError, ValueError) as e:
    sys.exit(f'ailgin-sweep: {e}')
  print(f'{workdir}: {count} runs from {",".join(FLAGS.unpack)}; the sweep\'s command with this '
        '--workdir records them and runs the rest')


def _portable_copy(workdir: str, copy: str) -> None:
  from ailgin.study.exports import portable_copy  # pylint: disable=import-outside-toplevel
  try:
    finished, left_out = portable_copy(workdir, copy, since=FLAGS.since_copies)
  except (OSError, ValueError) as e:
    sys.exit(f'ailgin-sweep: {e}')
  earlier = ' not in ' + ','.join(FLAGS.since_copies) if FLAGS.since_copies else ''
  print(f'{copy}: finished runs{earlier} {finished}; started runs left out (they start again) '
        f'{left_out}')


def _status_or_export(workdir: str) -> None:
  """--status: the index's summary, the running runs' progress, the failed runs' errors;
  --export: the results table."""
  # pylint: disable=import-outside-toplevel
  from ailgin.study.exports import export
  from ailgin.study.monitor import attempt_lines, run_lines, summary, unrecorded_finished
  from ailgin.study.store import driver_running, read_index
  try:
    rows = read_index(workdir)
  except RuntimeError as e:
    sys.exit(f'ailgin-sweep: {e}')
  unrecorded = unrecorded_finished(workdir, rows)
  note = (f'{len(unrecorded)} finished runs in {workdir}/runs are not recorded in its index '
          '(a portable copy has none): the sweep\'s command with this --workdir records them')
  if FLAGS.export:
    if unrecorded:
      sys.exit(f'ailgin-sweep: not exported: {note}')
    export(rows, FLAGS.export)
    print(f'wrote {len(rows)} runs to {FLAGS.export}')
    return
  print(summary(rows, workdir))
  for line in run_lines(workdir, rows) + attempt_lines(workdir):
    print(line)
  if unrecorded:
    print(note)
  if any(r['status'] == 'running' for r in rows) and not driver_running(workdir):
    print('no driver is running: the runs marked running were interrupted; the sweep\'s '
          'command resumes them')


def _run(workdir: str) -> None:
  """Runs the sweep's unfinished runs (or, with --dry_run, prints their commands)."""
  # pylint: disable=import-outside-toplevel
  from ailgin import config
  from ailgin.run import runio, stopping
  from ailgin.study import sweeps
  from ailgin.study.executors import RayExecutor
  from ailgin.study.monitor import summary
  from ailgin.study.processes import forward_import_paths
  from ailgin.study.runner import print_commands, run_sweep
  if not FLAGS.sweep:
    raise app.UsageError('--sweep is required (unless --status or --export).')
  try:
    sweep = sweeps.load(FLAGS.sweep)
  except (sweeps.SweepError, config.ConfigError) as e:
    sys.exit(f'ailgin-sweep: {e}')
  forward_import_paths(sweep.path)
  if FLAGS.dry_run:
    try:
      print_commands(sweep, workdir, FLAGS.max_runs)
    except RuntimeError as e:
      sys.exit(f'ailgin-sweep: {e}')
    return
  program = cli.program_name(__name__)

  def handle_signals():
    stopping.install(program, DRIVER_STOP)
    stopping.waiting(True)  # A driver can always stop with its runs' checkpoints.
  executor = None
  if FLAGS.backend == 'ray':
    cpus = FLAGS.ray_cpus_per_run or max(1, FLAGS.cores_per_run)

    def executor(index):  # Ray's init sets handlers of its own: ours go on after it.
      ray = RayExecutor(index, FLAGS.ray_address, cpus, FLAGS.ray_gpus_per_run,
                        FLAGS.ray_max_retries, cores_per_run=FLAGS.cores_per_run)
      handle_signals()
      return ray
  handle_signals()
  try:
    rows = run_sweep(sweep, workdir, FLAGS.workers, FLAGS.max_runs, executor=executor,
                     cores_per_run=FLAGS.cores_per_run)
  except RuntimeError as e:
    sys.exit(f'ailgin-sweep: {e}')
  except stopping.Stopped as e:
    print(f'{program}: stopped by {signal.Signals(e.signum).name}: the runs that were running '
          'wrote their checkpoints and are pending again; the same command resumes the sweep: '
          f'{runio.command_line(sys.argv)}', file=sys.stderr)
    sys.exit(stopping.EXIT_CODES[e.signum])
  print(summary(rows))


def main(argv: Sequence[str]) -> None:
  if len(argv) > 1:
    raise app.UsageError(f'Unexpected arguments: {argv[1:]}')
  # The stack is imported once the flags are parsed, so that --help and --version answer at once.
  # Absolute once, here: runs start in other directories (and on other nodes).
  workdir = os.path.abspath(cli.require_workdir())
  if FLAGS.since_copies and not cli.PORTABLE_COPY.value:
    raise app.UsageError('--since_copies goes with --portable_copy=NEW.tar.gz: the earlier parts '
                         'whose runs the new part leaves out.')
  if FLAGS.unpack:
    _unpack(workdir)
  elif cli.PORTABLE_COPY.value:
    _portable_copy(workdir, cli.PORTABLE_COPY.value)
  elif FLAGS.status or FLAGS.export:
    _status_or_export(workdir)
  else:
    _run(workdir)


def console_main() -> None:
  cli.run(main, __doc__, __name__, shared=('workdir', 'portable_copy'))


if __name__ == '__main__':
  console_main()
