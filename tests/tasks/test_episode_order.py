"""Every task env, used directly (without gym.make's order-enforcing wrapper), refuses a step before
its first reset with a clear error instead of an AttributeError from inside the step, and a step after
a blow-up ended the episode; the tasks
without reset options refuse unknown ones."""
import gymnasium as gym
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


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_a_step_after_a_blow_up_ended_the_episode_says_to_reset(env_id):
    """A NaN action ends the episode (``sim_unstable``); the next step must not carry on.  ViaPoint-v0
    checked only its horizon and stepped on from the blown-up state (terminated False again, its cost
    totals growing); the MuJoCo tasks already refused."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    *_, terminated, _, info = env.step(np.full(env.action_space.shape, np.nan))
    assert terminated and info["sim_unstable"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.action_space.shape))
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape))   # a new episode steps again
    env.close()


def test_hockey_reference_cannot_be_set_before_reset():
    from promp_gym.tasks.hockey.env import HockeyEnv

    env = HockeyEnv()
    with pytest.raises(RuntimeError, match="set_reference_state"):
        env.set_reference_state(np.zeros(14))
    env.reset(seed=0)
    env.set_reference_state(np.zeros(14))
    env.close()


@pytest.mark.parametrize("env_id", ["promp_gym/ViaPoint-v0", "promp_gym/QuadLinkViaPoint-v1"])
def test_tasks_without_reset_options_refuse_unknown_ones(env_id):
    """Like BoxPushing and Hockey, which name their options: a misspelt option is not silently ignored.
    None and {} (what gymnasium's and SB3's vector envs pass) are accepted."""
    env = gym.make(env_id)
    try:
        env.reset(seed=0, options=None)
        env.reset(seed=0, options={})
        with pytest.raises(ValueError, match="this task has no reset options, got {'box_position': 2.0}"):
            env.reset(seed=0, options={"box_position": 2.0})
    finally:
        env.close()
