import numpy as np
import pytest

from ailgin.tasks import envs


@pytest.mark.parametrize('task', list(envs.TASKS))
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
