"""Every task env, used directly (without gym.make's order-enforcing wrapper), refuses a step before
its first reset with a clear error instead of an AttributeError from inside the step."""
import numpy as np
import pytest

import promp_gym  # noqa: F401  (registers the tasks)
from promp_gym.tasks import TASKS


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_step_before_reset_says_to_reset(env_id):
    import gymnasium as gym

    env = gym.make(env_id).unwrapped
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(np.zeros(env.action_space.shape))
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape))   # and works once reset
    env.close()


def test_hockey_reference_cannot_be_set_before_reset():
    from promp_gym.tasks.hockey.env import HockeyEnv

    env = HockeyEnv()
    with pytest.raises(RuntimeError, match="set_reference_state"):
        env.set_reference_state(np.zeros(14))
    env.reset(seed=0)
    env.set_reference_state(np.zeros(14))
    env.close()
