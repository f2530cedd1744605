"""The MuJoCo task envs copy and pickle after rendering, and each renders with its own context
(promp_gym.robots.simulation)."""
import copy
import os
import pickle

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import promp_gym  # noqa: E402,F401

MUJOCO_TASKS = ["promp_gym/QuadLinkViaPoint-v1", "promp_gym/BoxPushing-v1", "promp_gym/Hockey-v0"]


def _same(a, b):
    if isinstance(a, dict):
        return all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


@pytest.mark.parametrize("env_id", MUJOCO_TASKS)
def test_an_env_that_has_rendered_copies_and_pickles_with_its_episode(env_id):
    """``deepcopy`` of a rendered BoxPushing-v1 or Hockey-v0 raised ``ValueError: ctypes objects containing
    pointers cannot be pickled`` (the renderer's OpenGL viewer).  The copies keep the episode: they step
    to the same observation as the original, and draw the same frame."""
    env = gym.make(env_id, render_mode="rgb_array", width=64, height=48)
    try:
        env.reset(seed=3)
        action = np.zeros(env.action_space.shape)
        for _ in range(3):
            env.step(action)
        env.render()
        copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
        obs = env.step(action)[0]
        for c in copies:
            assert _same(c.step(action)[0], obs)
        frame = env.render()
        for c in copies:
            assert np.array_equal(c.render(), frame)
        assert np.array_equal(env.render(), frame)     # the original still draws with its own viewer
        for c in copies:
            c.close()
    finally:
        env.close()


def test_two_envs_render_each_with_its_own_context():
    """gymnasium's renderer makes its context current only when it opens it: a BoxPushing-v1 frame drawn
    after a Hockey-v0 env had rendered differed from the same state's frame before (mean pixel 254.9
    against 245.5)."""
    box = gym.make("promp_gym/BoxPushing-v1", render_mode="rgb_array", width=64, height=48)
    hockey = gym.make("promp_gym/Hockey-v0", render_mode="rgb_array", width=64, height=48)
    try:
        box.reset(seed=0)
        hockey.reset(seed=0)
        first_box = box.render()
        first_hockey = hockey.render()
        assert np.array_equal(box.render(), first_box)
        assert np.array_equal(hockey.render(), first_hockey)
        assert not np.array_equal(first_box, first_hockey)
    finally:
        box.close()
        hockey.close()
