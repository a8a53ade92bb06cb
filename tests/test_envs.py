import gymnasium as gym
import numpy as np
import pytest

from ailgin.tasks import envs


@pytest.mark.parametrize('task', envs.PAPER_TASKS + envs.SMALL_TASKS)
def test_every_task_constructs_steps_and_resets(task):
  env = envs.make_env(task, seed=0)
  obs, _ = env.reset(seed=1)
  assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
  obs2, reward, terminated, truncated, _ = env.step(env.action_space.sample())
  assert obs2.shape == obs.shape and np.isfinite(reward)
  assert isinstance(terminated, bool) and isinstance(truncated, bool)
  again, _ = env.reset(seed=1)
  np.testing.assert_array_equal(again, obs)  # Seeded resets are reproducible.
  env.close()


def test_actions_are_rescaled_to_the_task_bounds():
  env = envs.make_env('InvertedPendulum-v5')  # Native bounds [-3, 3].
  np.testing.assert_allclose(env.action(np.array([-1.0])), [-3.0])
  np.testing.assert_allclose(env.action(np.array([0.5])), [1.5])
  np.testing.assert_allclose(env.action(np.array([7.0])), [3.0])  # Clipped first.


def test_time_limit_is_truncation_not_termination():
  env = envs.make_env('Pendulum-v1')  # Never terminates; 200-step limit.
  env.reset(seed=0)
  for t in range(200):
    _, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
    assert not terminated
  assert truncated


def test_unknown_task_lists_the_known_ones():
  with pytest.raises(ValueError, match="Unknown task 'Hoper-v5'. Did you mean 'Hopper-v5'"):
    envs.make_env('Hoper-v5')


def test_a_module_env_id_imports_its_module_and_registers_the_env(tmp_path, monkeypatch):
  """gymnasium's "module:EnvId" form: the module is imported (here from the working directory's
  path entry) and registers the id; a missing module is one line naming it."""
  (tmp_path / 'my_tiny_env.py').write_text(
      'import gymnasium as gym\n'
      "gym.register('mine/Tiny-v0', entry_point='gymnasium.envs.classic_control:PendulumEnv',\n"
      '             max_episode_steps=5)\n')
  monkeypatch.syspath_prepend(str(tmp_path))
  env = envs.make_env('my_tiny_env:mine/Tiny-v0', seed=0)
  assert env.action_space.low[0] == -1.0 and env.unwrapped.max_torque == 2.0
  record = envs.import_record('my_tiny_env:mine/Tiny-v0', ['numpy', 'my_tiny_env'])
  assert record['modules'] == {'my_tiny_env': str(tmp_path / 'my_tiny_env.py')}  # Not numpy.
  assert record['paths'] == [str(tmp_path)]
  with pytest.raises(ValueError, match="cannot import module 'not_a_module_x'"):
    envs.check_task('not_a_module_x:Foo-v0')
  with pytest.raises(ValueError, match=r"Unknown task 'my_tiny_env:mine/Tny-v0' \(module "
                     r"'my_tiny_env' did not register it\). Did you mean 'mine/Tiny-v0'"):
    envs.check_task('my_tiny_env:mine/Tny-v0')


def test_spaces_the_agent_cannot_act_in_are_refused_naming_the_space():
  with pytest.raises(ValueError, match=r"Task 'CartPole-v1': its action space is Discrete\(2\)"):
    envs.make_env('CartPole-v1')
  spaces = lambda obs, act: type('Env', (), {'observation_space': obs, 'action_space': act})()
  with pytest.raises(ValueError, match="its observation space is Box.*1-D"):
    envs.check_spaces('T', spaces(gym.spaces.Box(0, 1, (2, 3)), gym.spaces.Box(-1, 1, (1,))))
  with pytest.raises(ValueError, match='needs finite bounds'):
    envs.check_spaces('T', spaces(gym.spaces.Box(0, 1, (2,)), gym.spaces.Box(-np.inf, 1, (1,))))


def test_an_env_without_a_readable_simulator_state_has_none():
  env = envs.make_env('Pendulum-v1')
  env.reset(seed=0)
  assert envs.get_state(env)['state'].shape == (2,)  # Classic control: its state array.
  env.unwrapped.state = None
  assert envs.get_state(env) is None


def test_mujoco_warnings_reach_stderr_once_and_write_no_file_where_the_user_is(tmp_path):
  """HalfCheetah's model warns of a deprecated attribute at every build: one line on stderr,
  and no MUJOCO_LOG.TXT in the working directory."""
  import subprocess  # pylint: disable=import-outside-toplevel
  import sys  # pylint: disable=import-outside-toplevel
  code = ('from ailgin.tasks import envs\n'
          "for _ in range(2): envs.make_env('HalfCheetah-v5').reset(seed=0)\n")
  out = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, capture_output=True, text=True)
  assert out.returncode == 0, out.stderr
  lines = [line for line in out.stderr.splitlines() if 'settotalmass' in line]
  assert len(lines) == 1 and lines[0].startswith('MuJoCo warning: ')
  assert not (tmp_path / 'MUJOCO_LOG.TXT').exists()
