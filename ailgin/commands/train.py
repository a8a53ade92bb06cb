"""ailgin-train and ailgin-expert: one run from gin files and bindings.

  ailgin-train --gin_files=launch/quickstart.gin --workdir=/tmp/run --seed=0
  ailgin-train --gin_files=launch/quickstart.gin --gin_bindings="regularizer='gp'" ...
  ailgin-expert --gin_files=launch/expert_hopper.gin --workdir=/tmp/expert

ailgin-expert trains RL on the environment reward (SAC unless the gin files bind another C8): it
binds gin/expert/sac.gin after the gin files (before the bindings).

Re-running the same command on the same workdir resumes from its last checkpoint, and on a
finished run (its result.json written) says so and leaves it as it is; --overwrite trains it
again from the start. To carry a
long run to another machine (or into a commit), --portable_copy=DIR copies it without its replay
(a few MB); the same command with --workdir=DIR resumes it there, refilling the replay to
min_replay_size transitions before the updates go on, or, with --refill_per_snapshot=N, first
with N env steps of each of its policy snapshots (an expert run's).
"""
import dataclasses
import json
import os
import sys
import time
from typing import Optional, Sequence

from absl import app
from absl import flags

from ailgin.commands import cli

# The training stack (JAX, gymnasium, gin) is imported once the flags are parsed, so that --help
# and --version answer at once.
# pylint: disable=import-outside-toplevel

flags.DEFINE_integer('seed', 0, 'Seed of the run.')
flags.DEFINE_boolean('progress', True, 'Show the run\'s progress on stderr, phase by phase (BC '
                     'pretraining, filling the replay, training, evaluation): a bar with its ETA '
                     'on a terminal, else a line every 30 s.')
flags.DEFINE_integer(
    'refill_per_snapshot', 0, 'Resuming a checkpoint without replay (a --portable_copy) of an '
    'off-policy run: first add this many env steps of each policy snapshot\'s exploration '
    'policy (<workdir>/policies/, up to the checkpoint\'s step) to the replay. A long run\'s '
    'critics are fit to a replay of all its policies, not to its last one\'s transitions.',
    lower_bound=0)
flags.DEFINE_boolean(
    'gin_dynamic_registration', False, "Allow gin's `from __gin__ import dynamic_registration` "
    'in the gin files and bindings, which lets a binding call any Python function: only for '
    'gin input you wrote or trust (refused by default).')
flags.DEFINE_boolean(
    'trust_unchecked_checkpoint', False, 'Resume (or --portable_copy) a checkpoint that no '
    'checksum covers whole (one without a checksum, or of version 1, whose checksum leaves out '
    'which array is which): nothing then shows it is the state its run wrote.')
flags.DEFINE_boolean('overwrite', False, 'Train a finished run (its workdir holds result.json) '
                     'again from the start instead of leaving it as it is.')
flags.DEFINE_string('wandb_project', None, 'Also log the run to this Weights & Biases project '
                    '(pip install "ailgin[wandb]"): the rows of train.jsonl and eval.jsonl under '
                    'the names TensorBoard has, the choices and gin config as its config; a '
                    'resumed run continues the same W&B run (its id in <workdir>/wandb.json).')
flags.DEFINE_string('wandb_entity', None, 'With --wandb_project: the W&B entity (team or user).')
flags.DEFINE_string('wandb_group', None, 'With --wandb_project: the W&B group of the run.')
flags.DEFINE_enum('wandb_mode', None, ['online', 'offline', 'disabled'], 'With --wandb_project: '
                  "W&B's mode (default: its own, WANDB_MODE, else online).")
FLAGS = flags.FLAGS
RESULT = 'result.json'


def write_run_record(workdir: str, choices: dict) -> None:
  import gin
  from ailgin import config, registry
  from ailgin.run import runio
  from ailgin.tasks import envs
  os.makedirs(workdir, exist_ok=True)
  runio.atomic_write(os.path.join(workdir, 'command.txt'), runio.command_line(sys.argv) + '\n')
  runio.atomic_write(os.path.join(workdir, 'config.gin'), gin.config_str())
  runio.write_json(os.path.join(workdir, 'choices.json'), registry.record(choices))
  runio.write_json(os.path.join(workdir, envs.IMPORTS),
                   envs.import_record(config.query('%task'), config.GIN_IMPORTS))


def finished(workdir: str) -> Optional[dict]:
  """The scores of the finished run in ``workdir`` (its result.json), None if it has none."""
  path = os.path.join(workdir, RESULT)
  if not os.path.exists(path):
    return None
  with open(path) as f:
    return json.load(f)


@dataclasses.dataclass(frozen=True)
class RunOptions:
  """What ``run`` does beyond training the configuration (each the flag of the same name)."""
  refill_per_snapshot: int = 0  # A portable copy's replay refilled per policy snapshot.
  overwrite: bool = False  # Train a finished run again from the start.
  allow_dynamic_registration: bool = False  # The gin files may use dynamic registration.
  trust_unchecked_checkpoint: bool = False  # See checkpoints.TRUST_FLAG.
  # The keywords of a W&B tracker (run.tracking.WandbTracker: project, entity, group, mode).
  wandb: Optional[dict] = None


def run(workdir: str, seed: int, gin_files: Sequence[str] = (), gin_bindings: Sequence[str] = (),
        progress: bool = True, options: RunOptions = RunOptions()) -> dict:
  """Parses the configuration, writes the run record, and trains; returns the result (the seed
  and the scores, as result.json). A workdir holding another run's checkpoint is refused before
  its record is overwritten; one holding this run finished returns its recorded scores
  untouched, or with ``options.overwrite`` trains it again from the start."""
  import gin
  from ailgin import config
  from ailgin.run import checkpoints, experiment, runio, tracking
  from ailgin.tasks import envs
  envs.add_recorded_paths(workdir)
  choices = config.parse(gin_files, gin_bindings,
                         allow_dynamic_registration=options.allow_dynamic_registration)
  exp = experiment.Experiment(workdir=workdir, seed=seed, progress=progress,
                              trust_unchecked_checkpoint=options.trust_unchecked_checkpoint)
  exp.check_checkpoint()
  done = finished(workdir)
  if done is not None and not options.overwrite:
    return done
  if done is not None:
    for name in (RESULT, checkpoints.CHECKPOINT):  # A stop between them leaves a run to resume.
      if os.path.exists(os.path.join(workdir, name)):
        os.remove(os.path.join(workdir, name))
  removed = runio.remove_stale_temporaries(workdir)
  if removed and progress:
    print(f'removed {removed} temporary files interrupted writes left in {workdir}',
          file=sys.stderr)
  write_run_record(workdir, choices)
  wandb = options.wandb
  tracker = tracking.WandbTracker(workdir, choices=choices, **wandb) if wandb else None
  try:
    scores = exp.run(options.refill_per_snapshot, tracker)
  except BaseException:
    if tracker is not None:
      tracker.finish()
    raise
  operative = gin.operative_config_str()
  runio.atomic_write(os.path.join(workdir, 'operative_config.gin'), operative)
  result = {'seed': seed, **scores}
  runio.write_json(os.path.join(workdir, RESULT), result)
  if tracker is not None:
    tracker.finish(result, operative)
  return result


EXPERT_FRAGMENT = 'expert/sac.gin'


def wandb_options() -> Optional[dict]:
  """The W&B tracker's keywords the --wandb_* flags give, None without --wandb_project."""
  rest = [n for n in ('wandb_entity', 'wandb_group', 'wandb_mode') if FLAGS[n].value]
  if not FLAGS.wandb_project:
    if rest:
      raise app.UsageError(f'--{rest[0]} applies with --wandb_project.')
    return None
  return {'project': FLAGS.wandb_project, 'entity': FLAGS.wandb_entity,
          'group': FLAGS.wandb_group, 'mode': FLAGS.wandb_mode}


def main(argv: Sequence[str], extra_files: Sequence[str] = ()) -> None:
  if len(argv) > 1:
    raise app.UsageError(f'Unexpected arguments: {argv[1:]}')
  from ailgin import config
  from ailgin.run import checkpoints, metrics, runio, stopping
  from ailgin.study import processes
  from ailgin.tasks import demos, envs
  processes.die_with_parent()
  if cli.PORTABLE_COPY.value:
    try:
      size = checkpoints.portable_copy(cli.require_workdir(), cli.PORTABLE_COPY.value,
                                       FLAGS.trust_unchecked_checkpoint)
    except (checkpoints.CheckpointError, FileExistsError) as e:
      sys.exit(f'ailgin-train: {e}')
    print(f'{cli.PORTABLE_COPY.value}: the run without its replay (checkpoint {size / 1e6:.1f} MB)')
    return
  workdir = cli.require_workdir()
  already, started = finished(workdir) is not None and not FLAGS.overwrite, time.time()
  stopping.install(cli.program_name(__name__))
  try:
    options = RunOptions(FLAGS.refill_per_snapshot, FLAGS.overwrite,
                         FLAGS.gin_dynamic_registration, FLAGS.trust_unchecked_checkpoint,
                         wandb_options())
    scores = run(workdir, FLAGS.seed, cli.GIN_FILES.value + list(extra_files),
                 cli.GIN_BINDINGS.value, FLAGS.progress, options)
  except config.ConfigError as e:
    sys.exit(f'ailgin-train: configuration error: {cli.one_line(e)}')
  except demos.DemonstrationError as e:
    sys.exit(f'ailgin-train: demonstration error: {cli.one_line(e)}')
  except checkpoints.CheckpointError as e:
    sys.exit(f'ailgin-train: checkpoint error: {cli.one_line(e)}')
  except (envs.NonFiniteError, metrics.NonFiniteLossError) as e:
    sys.exit(f'ailgin-train: {cli.one_line(e)}')
  except stopping.Stopped as e:
    print(f'ailgin-train: {e}, its checkpoint written; the same command resumes it: '
          f'{runio.command_line(sys.argv)}', file=sys.stderr)
    sys.exit(stopping.EXIT_CODES[e.signum])
  if already:
    final = scores.get('normalized_final')
    print(f'{workdir} already finished (normalized final '
          f'{"—" if final is None else f"{final:.2f}"}; --overwrite to train again)')
    return
  print(summary_line(workdir, scores, time.time() - started))


def summary_line(workdir: str, scores: dict, seconds: float) -> str:
  """The line a finished run ends with: its task, score and wall time, and where its files are."""
  minutes, secs = divmod(int(round(seconds)), 60)
  evals = len(scores.get('evals', []))
  if scores.get('normalized_final') is not None:
    score = (f'normalized final {scores["normalized_final"]:.3f}, area '
             f'{scores["normalized_avg"]:.3f}')
  else:
    score = f'final return {scores["final"]:.1f}, mean return {scores["avg"]:.1f}'
  return (f'done: {scores["task"]} seed {scores["seed"]} in {minutes}m{secs:02d}s: {score} '
          f'(over {evals} evaluations); files in {workdir}/ (result.json, eval.csv, train.csv, '
          f'tb/; ailgin-render --workdir={workdir} films the policy)')


SHARED_FLAGS = cli.GIN_FLAGS + ('portable_copy',)


def console_main() -> None:
  cli.run(main, __doc__, __name__, SHARED_FLAGS)


def expert_console_main() -> None:
  cli.run(lambda argv: main(argv, (EXPERT_FRAGMENT,)), __doc__, __name__, SHARED_FLAGS)


if __name__ == '__main__':
  console_main()
