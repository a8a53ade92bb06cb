"""The Python API: what the commands do, as functions for notebooks and scripts.

  import ailgin
  ailgin.train(['launch/quickstart.gin'], {'num_env_steps': 2000}, workdir='runs/q')
  run = ailgin.load_run('runs/q')     # its config, metrics as DataFrames, its policy
  ailgin.rollout(run.policy, run.task, episodes=5)
  ailgin.record(run.policy, run.task, 'hopper.mp4')   # a video of it
  ailgin.percentiles(ailgin.read_results('sweep.csv'))

The console commands are built on the same functions (ailgin-train on ``train``, ailgin-demos
--expert_workdir on ``load_run``); docs/python-api.md has the long form.
"""
import dataclasses
import json
import os
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple, Union

import gin
import jax
import numpy as np
import pandas as pd

from ailgin import config, normalization
from ailgin.run import checkpoints, evaluation, expert_policy, metrics
from ailgin.study import analysis, results
from ailgin.tasks import demos, envs

Bindings = Union[Mapping[str, Any], Sequence[str]]


def _binding_lines(bindings: Optional[Bindings]) -> list:
  """Gin binding lines of a {name: value} mapping (values as Python values) or of lines."""
  if bindings is None:
    return []
  if isinstance(bindings, Mapping):
    return [f'{name} = {config.gin_literal(value)}' for name, value in bindings.items()]
  return list(bindings)


def train(gin_files: Sequence[str] = (), bindings: Optional[Bindings] = None, *,
          workdir: str, seed: int = 0, overwrite: bool = False, progress: bool = False,
          wandb: Optional[Mapping[str, Any]] = None) -> dict:
  """Trains one run (as ailgin-train: resumes its checkpoint; a finished run returns its result
  untouched unless ``overwrite``) and returns its result (result.json's scores).

  ``bindings``: {choice or gin parameter: value} (``{'regularizer': 'gp', 'gp_coef': 10.0}``)
  or gin lines (``["regularizer = 'gp'"]``), applied after ``gin_files``. ``wandb``: also log
  to Weights & Biases, ``{'project': ..., 'entity', 'group', 'mode'}`` (ailgin.run.tracking).
  """
  from ailgin.commands import train as command  # pylint: disable=import-outside-toplevel
  try:
    options = command.RunOptions(overwrite=overwrite, wandb=dict(wandb) if wandb else None)
    return command.run(workdir, seed, list(gin_files), _binding_lines(bindings), progress,
                       options)
  finally:
    gin.clear_config()


@dataclasses.dataclass(frozen=True)
class Run:
  """A run directory as data: what ``load_run`` reads."""
  workdir: str
  task: str
  seed: int
  config: str  # The operative gin config (config.gin where the run has not finished).
  choices: dict  # C-number -> {name, value, active} (choices.json).
  train: pd.DataFrame  # train.jsonl, one row per log interval.
  eval: pd.DataFrame  # eval.jsonl, one row per evaluation.
  result: Optional[dict]  # result.json; None while the run has not finished.
  step: int  # The env steps of the checkpoint the policy comes from.
  policy: Callable[[np.ndarray], np.ndarray]  # Observation(s) -> the mode action(s).
  params: Any  # The policy network's parameters.
  stats: dict  # The observation normalization statistics the policy acts with.


def _read(path: str) -> str:
  with open(path) as f:
    return f.read()


def single_or_batch(batch_policy: Callable) -> Callable[[np.ndarray], np.ndarray]:
  """A policy of one observation [d] -> action [a], or of a batch [E, d] -> [E, a]."""
  def policy(obs):
    obs = np.asarray(obs, np.float32)
    return batch_policy(obs[None])[0] if obs.ndim == 1 else batch_policy(obs)
  return policy


def _stats(workdir: str, ckpt: dict, seed: int, env: Any) -> dict:
  """The statistics the run's policy acted with (C55): the fixed ones of its demonstrations as
  the run selected them (the first draws of its numpy generator), the running ones of its
  checkpoint, or none."""
  mode = config.query('%obs_normalization')
  obs_dim = env.observation_space.shape[0]
  demo_obs = None
  if mode == 'fixed' and config.query('%imitation'):
    path = config.find_data_file(config.query('%demonstrations'))
    trajectories, _ = demos.load(path, obs_dim, env.action_space.shape[0],
                                 (env.native_low, env.native_high))
    demo_obs = demos.select(trajectories, np.random.default_rng(seed))['obs']
  elif mode == 'fixed':
    raise config.ConfigError(f'{workdir}: obs_normalization is fixed without demonstrations.')
  normalizer = normalization.Normalizer(mode, obs_dim, demo_obs)
  normalizer.running.load_state_dict(ckpt['running_stats'])
  return normalizer.stats()


def load_run(workdir: str, trust: bool = False) -> Run:
  """The run in ``workdir`` (an imitation or an expert run, finished or not) as a ``Run``.

  Its folder is data: the recorded config is read by config.parse_recorded (no module the caller
  has not imported is imported; ``trust`` lifts that, and accepts a checkpoint no checksum
  covers whole). The policy is the mode of the checkpoint's policy (C29 'mode'), normalized as
  the run was; it needs no training stack. Gin keeps the run's config until the next parse.
  """
  recorded = os.path.join(workdir, 'config.gin')
  if not os.path.isfile(recorded):
    raise demos.DemonstrationError(f'{workdir!r} is not a run directory (no config.gin).')
  if trust:
    envs.add_recorded_paths(workdir)
  config.parse_recorded(recorded, trust, 'trust=True (or --trust_expert)')
  task = gin.query_parameter('%task')
  learner = expert_policy.learner(task)
  ckpt = checkpoints.load_checkpoint(workdir, {'/state/rl': learner.init(jax.random.PRNGKey(0))},
                                     trust)
  if ckpt is None:
    raise checkpoints.CheckpointError(f'No checkpoint in {workdir!r}: the run has not saved one '
                                      'yet.')
  result_path = os.path.join(workdir, 'result.json')
  result = json.loads(_read(result_path)) if os.path.exists(result_path) else None
  seed = ckpt.get('seed')
  if seed is None:  # A checkpoint written before checkpoints kept their seed.
    seed = result['seed'] if result else 0
  env = envs.make_env(task)
  stats = _stats(workdir, ckpt, seed, env)
  params = jax.device_get(ckpt['state']['rl'].policy_params)
  operative = os.path.join(workdir, 'operative_config.gin')
  writer = metrics.MetricsWriter(workdir)
  choices_path = os.path.join(workdir, 'choices.json')
  return Run(workdir=workdir, task=task, seed=int(seed),
             config=_read(operative if os.path.exists(operative) else recorded),
             choices=json.loads(_read(choices_path)) if os.path.exists(choices_path) else {},
             train=pd.DataFrame(writer.read('train')), eval=pd.DataFrame(writer.read('eval')),
             result=result, step=int(ckpt['state']['step']),
             policy=single_or_batch(expert_policy.policy_fn(learner, params, stats)),
             params=params, stats=stats)


def rollout(policy: Callable[[np.ndarray], np.ndarray], task: str, episodes: int = 10,
            seed: int = 0) -> pd.DataFrame:
  """``episodes`` episodes of ``policy`` (one observation -> one action) on ``task``, episode i
  reset with seed (``seed``, evaluation.SCORE_STREAM, i): one row each, its return and length."""
  rows: list = []
  for _ in evaluation.play(envs.make_env(task), policy, episodes, seed, rows):
    pass
  return pd.DataFrame(rows)


def record(policy: Callable[[np.ndarray], np.ndarray], task: str, path: str, episodes: int = 1,
           seed: int = 0, size: Optional[tuple] = None) -> pd.DataFrame:
  """Films ``episodes`` episodes of ``policy`` on ``task``, reset as ``rollout`` resets them, into
  ``path`` (.mp4 or .gif; ``size`` (width, height) or the env's own) with MuJoCo's renderer
  off screen (ailgin.video); returns their returns and lengths as ``rollout`` does."""
  from ailgin import video  # pylint: disable=import-outside-toplevel
  _, rows = video.policy_video(path, policy, task, episodes, seed, size)
  return pd.DataFrame(rows)


def read_results(path: str) -> pd.DataFrame:
  """A sweep's results (the CSV or Parquet of ailgin-sweep --export), checked."""
  return results.read_results(path)


def percentiles(frame: pd.DataFrame, score: str = 'avg', q: float = 0.95, num_halves: int = 20,
                seed: int = 0, choices: Optional[Sequence[str]] = None) -> pd.DataFrame:
  """The paper's conditional percentile of every sampled choice's values (ailgin.study.analysis:
  on all finished runs and over random halves, per task and per task group)."""
  runs, _ = analysis.select_runs(frame, score)
  return analysis.conditional_percentile(analysis.Prepared(runs, score, choices), q, num_halves,
                                         seed)


def analyze(source: Union[str, Sequence[str], pd.DataFrame], out: str,
            **options: Any) -> Tuple[Any, dict]:
  """All of ailgin-analyze on a results file (several, analysed as one) or frame, into directory
  ``out``: returns the tables (ailgin.study.stages.Tables: ``tables.percentiles``,
  ``tables.importance``...) and the summary. ``options``: the fields of
  ailgin.study.pipeline.Options, ailgin-analyze's flags (``min_runs=5``, ``figures=False``,
  ``claims='launch/claims/main_gym.toml'``, a claims file's path or its loaded Claims)."""
  from ailgin.study import claims, pipeline  # pylint: disable=import-outside-toplevel
  known = [f.name for f in dataclasses.fields(pipeline.Options)]
  unknown = sorted(set(options) - set(known))
  if unknown:
    raise ValueError(f'ailgin.analyze: no option {unknown}; options: {", ".join(known)}')
  if isinstance(options.get('claims'), str):
    options['claims'] = claims.load(options['claims'])
  return pipeline.run(source, out, pipeline.Options(**options))
