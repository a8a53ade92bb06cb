"""The Python API (ailgin.api): its documented examples run, and a loaded run's policy acts as
the run's own evaluation did."""
import os
import re

import gin
import numpy as np
import pytest

import ailgin
from ailgin import config
from ailgin.run import evaluation
from ailgin.tasks import envs
from test_train import FILES, TINY


def test_the_documented_examples_run(tmp_path, monkeypatch, capsys):
  """docs/python-api.md's code blocks, in order, in a fresh directory (the committed export
  reached through a link to bench/)."""
  with open(os.path.join(config.REPO_ROOT, 'docs', 'python-api.md')) as f:
    blocks = re.findall(r'```python\n(.*?)```', f.read(), flags=re.S)
  assert len(blocks) == 5
  monkeypatch.chdir(tmp_path)
  os.symlink(os.path.join(config.REPO_ROOT, 'bench'), tmp_path / 'bench')
  namespace: dict = {}
  for block in blocks:
    exec(compile(block, 'docs/python-api.md', 'exec'), namespace)  # pylint: disable=exec-used
  run = namespace['run']
  assert run.choices['C45']['value'] == 'gp' and run.step == 600 and len(run.eval) == 2
  assert os.path.getsize('runs/api_gp.gif') > 0 and len(namespace['filmed']) == 1
  assert len(namespace['episodes']) == 3 and set(namespace['table']['choice']) >= {
      'obs_normalization', 'gail_reward'}
  assert list(namespace['tables'].importance['choice']) == ['obs_normalization', 'gail_reward']
  assert os.path.exists('analysis/percentiles.csv') and not os.path.exists('analysis/report.md')
  with pytest.raises(ValueError, match=r"no option \['min_run'\]; options: score, failed"):
    ailgin.analyze(namespace['frame'], 'analysis', min_run=5)
  assert ailgin.train(['launch/quickstart.gin'], {**namespace['tiny'], 'regularizer': 'gp',
                                                  'gp_coef': 10.0},
                      workdir='runs/api_gp') == namespace['result']  # Finished: as it was.
  capsys.readouterr()


@pytest.mark.parametrize('normalization', ['fixed', 'online', 'none'])
def test_a_loaded_policy_replays_the_runs_last_evaluation(tmp_path, normalization):
  """The mode policy of the last checkpoint, with the statistics load_run rebuilds (fixed: the
  demonstrations the run selected; online: the checkpoint's), gives the last evaluation's
  return on its episode seeds: the run's own policy, bit for bit."""
  ailgin.train(FILES, TINY + [f"obs_normalization = '{normalization}'",
                              "eval_behavior_policy_type = 'mode'"], workdir=str(tmp_path))
  run = ailgin.load_run(str(tmp_path))
  last = run.eval.iloc[-1]
  episodes = 2  # TINY's eval_episodes.
  seeds = [evaluation.episode_seed(run.seed, evaluation.EVAL_STREAM, int(last['eval_index']), e)
           for e in range(episodes)]
  returns = evaluation.run_episodes([envs.make_env(run.task) for _ in range(episodes)],
                                    run.policy, seeds)
  assert float(np.mean(returns)) == last['return']
  assert run.policy(np.zeros(4)).shape == (1,) and run.policy(np.zeros((3, 4))).shape == (3, 1)
  gin.clear_config()


def test_a_run_folder_that_would_import_a_module_is_refused_unless_trusted(tmp_path):
  ailgin.train(FILES, TINY, workdir=str(tmp_path / 'run'))
  path = tmp_path / 'run' / 'config.gin'
  path.write_text('import not_a_module_anyone_imported\n' + path.read_text())
  with pytest.raises(config.ConfigError, match="would import module "
                     "'not_a_module_anyone_imported'.*Pass trust=True"):
    ailgin.load_run(str(tmp_path / 'run'))
