"""docs/your-own-task.md's walk, command for command, on a copy of examples/pointmass/ sized
down to seconds: a user's env module, a Minari dataset, a scripted expert, two runs, a sweep of two
configurations, its export and analysis."""
import json
import os
import re
import shutil
import subprocess

import pandas as pd

from ailgin import config

EXAMPLE = os.path.join(config.REPO_ROOT, 'examples', 'pointmass')
TOY = {'num_env_steps': 600, 'min_replay_size': 200, 'bc_steps': 20, 'num_evaluations': 2,
       'eval_episodes': 2}


def walk_commands():
  """The commands of the block marked "your-own-task", without the copy-and-cd line."""
  with open(os.path.join(config.REPO_ROOT, 'docs', 'your-own-task.md')) as f:
    text = f.read()
  block = re.search(r'<!-- your-own-task:.*?-->\n```bash\n(.*?)```', text, re.S).group(1)
  lines = block.strip().replace('\\\n', ' ').splitlines()
  assert lines[0].startswith('cp -r examples/pointmass ')
  return lines[1:]


def toy_launch_file(path):
  """The example's launch file with its run settings sized down."""
  with open(path) as f:
    text = f.read()
  for name, value in TOY.items():
    text, n = re.subn(rf'^{name} = .*$', f'{name} = {value}', text, flags=re.M)
    assert n == 1, name
  with open(path, 'w') as f:
    f.write(text)


def test_the_readme_walk_through_a_users_own_task(tmp_path):
  work = tmp_path / 'pointmass'
  shutil.copytree(EXAMPLE, work)
  toy_launch_file(work / 'pointmass.gin')
  env = {**os.environ, 'MINARI_DATASETS_PATH': str(tmp_path / 'minari'),
         'AILGIN_SCORES': str(tmp_path / 'scores.json')}
  env.pop('PYTHONPATH', None)  # The module is found in the working directory alone.
  for command in walk_commands():
    proc = subprocess.run(['bash', '-c', command], cwd=work, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, f'{command}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}'
  # The scripted expert's row, in the user's table; the two runs normalized by it.
  row = json.loads((tmp_path / 'scores.json').read_text())['pointmass/PointMass-v0']
  assert row['expert'] > row['random'] and 'pointmass:expert' in row['how']
  for name in ('from_minari', 'from_file'):
    result = json.loads((work / 'runs' / name / 'result.json').read_text())
    assert result['normalized_final'] is not None and len(result['evals']) == 2
    imports = json.loads((work / 'runs' / name / 'imports.json').read_text())
    assert imports['modules']['pointmass'] == str(work / 'pointmass.py')
    assert imports['paths'] == [str(work)]
  # Both configurations ran from the launch file beside the sweep file, with short ids.
  runs = sorted(os.listdir(work / 'sweep' / 'runs'))
  assert runs == ['c000000-pointmass-s0', 'c000001-pointmass-s0']
  results = pd.read_csv(work / 'results.csv')
  assert list(results['task']) == ['pointmass', 'pointmass'] and set(results['status']) == {'done'}
  assert set(results['gail_reward']) == {'airl', 'neg_log_one_minus_d'}
  assert (work / 'analysis' / 'report.html').exists()
  assert not any(p.endswith('.json') for p in os.listdir(EXAMPLE))  # Nothing written there.
