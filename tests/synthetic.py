"""Results tables shaped like a sweep's export, with planted effects, for the analysis' tests
(tests/test_analysis.py) and benchmark (bench/analysis.py)."""
import numpy as np
import pandas as pd

from ailgin.study import sweeps


def synthetic_results(sweep, num_configs, effects=None, noise=0.1, num_evals=10, seed=0,
                      failed_fraction=0.0):
  """A results table shaped like an export of ``sweep`` (its tasks and sampled choices, every
  configuration on every task) whose scores hold planted effects, for tests and benchmarks.

  ``effects``: choice -> {value string: shift of the normalized score}, or (choice, choice) ->
  {(value, value): shift} for an interaction; each run scores 0.3 + the shifts of its
  configuration + N(0, noise), its curve rising linearly to that score.
  """
  rng = np.random.default_rng(seed)
  configs = [sweeps.sample(sweep, k) for k in range(num_configs)]
  names = sorted({n for c in configs for n in c},
                 key=lambda n: sweeps.registry.BY_NAME[n].cnum)
  columns = {n: np.array([str(c.get(n, '')) for c in configs], dtype=object) for n in names}
  shift = np.zeros(num_configs)
  for names_, by_value in (effects or {}).items():
    names_ = names_ if isinstance(names_, tuple) else (names_,)
    for values, delta in by_value.items():
      values = values if isinstance(values, tuple) else (values,)
      shift += delta * np.all([columns[n] == v for n, v in zip(names_, values)], axis=0)
  tasks = list(sweep.tasks)
  n = num_configs * len(tasks)
  config_id = np.tile(np.arange(num_configs), len(tasks))
  score = 0.3 + shift[config_id] + rng.normal(0.0, noise, n)
  df = pd.DataFrame({'run_id': [f'c{k:06d}-{t}-s0' for t in tasks for k in range(num_configs)],
                     'config_id': config_id, 'task': np.repeat(tasks, num_configs),
                     'seed': 0, **{nm: col[config_id] for nm, col in columns.items()}})
  ramp = np.arange(1, num_evals + 1) / num_evals
  curves = score[:, None] * ramp[None]
  for i in range(num_evals):
    df[f'norm_eval_{i}'] = curves[:, i]
  df['avg'] = curves.mean(1)
  df['final'] = curves[:, -1]
  status = np.where(rng.random(n) < failed_fraction, 'failed', 'done')
  df['status'] = status
  df.loc[status != 'done', ['avg', 'final']] = np.nan
  return df
