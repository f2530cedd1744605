"""Weight-space refinement of a model-free policy (Sec. 3.3 controller) on the quad-link task (issue 3).

The shipped QuadLinkViaPoint-v1 primitive is refined for a task it was not shown (the second via-point
moved 6 cm up, ``TASKS[...]["train"]``): the episodic wrapper runs the model-free controller of the
moved distribution, and the loop improves it.
"""
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import promp_gym
from _episodes import own_episode, shipped_on_train_task
from promp_gym.control.model_free import ModelFreeController, ModelFreeProMP
from promp_gym.evaluation import evaluate
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import EpisodicWeightSpace, refine
from promp_gym.rl.wrapper import principal_factor
from promp_gym.tasks import TASKS

ENV_ID = "promp_gym/QuadLinkViaPoint-v1"
MOVED = TASKS[ENV_ID]["train"]["env_kwargs"]


@pytest.fixture(scope="module")
def moved():
    """The shipped primitive on the moved via-point task."""
    return shipped_on_train_task(ENV_ID)[1]


def test_passes_gymnasium_and_sb3_env_checkers_without_warnings(moved):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(EpisodicWeightSpace(ENV_ID, moved), skip_render_check=True)
        sb3_check_env(EpisodicWeightSpace(ENV_ID, moved, n_components=29))
    assert [str(w.message) for w in caught] == []


def test_sb3_ppo_trains_on_it_without_warnings(moved):
    from stable_baselines3 import PPO
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = PPO("MlpPolicy", EpisodicWeightSpace(ENV_ID, moved, action_scale=3.0, n_components=29), n_steps=16,
                    batch_size=16, n_epochs=2, seed=0, device="cpu", verbose=0)
        model.learn(32)
    assert [str(w.message) for w in caught] == []
    act, _ = model.predict(np.ones(1, dtype=np.float32), deterministic=True)
    assert act.shape == (29,)


def test_zero_action_is_the_policy_and_a_moved_mean_is_a_new_learned_distribution(moved):
    """a = 0 gives the return of the policy's own deterministic episode on the same task seed (the
    wrapper runs the policy's controller and reads the state the policy reads); an action runs the
    model-free controller of N(mu + L a, Sigma_w), whose correction measures against that moved
    distribution (its ``demonstrated`` is itself)."""
    env = EpisodicWeightSpace(ENV_ID, moved, deterministic=True)
    _, info0 = env.reset(seed=5)
    _, reward, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    task = gym.make(ENV_ID, **MOVED)
    ret, last = own_episode(moved, task, info0["task_seed"])
    assert reward == pytest.approx(ret, rel=1e-12) and info["is_success"] == last["is_success"]
    assert "max_via_error" in info and not info["unstable"]

    a = np.random.default_rng(0).standard_normal(env.action_space.shape)
    promp = env.promp_for(a)
    assert isinstance(promp, ModelFreeProMP) and promp.demonstrated is promp
    np.testing.assert_allclose(promp.weight_mean, moved.promp.weight_mean + env.chol @ a)
    np.testing.assert_array_equal(promp.weight_cov, moved.promp.weight_cov)
    ctrl = env.controller_for(a)
    assert isinstance(ctrl, ModelFreeController) and ctrl.horizon == task.unwrapped.horizon
    # the gains are the demonstrations' (Eq. 3.22 depends on Sigma_w only); the feed-forward moves
    np.testing.assert_allclose(ctrl.gains["K"], env.controller_for(np.zeros_like(a)).gains["K"])
    assert not np.allclose(ctrl.gains["k"], env.controller_for(np.zeros_like(a)).gains["k"])


def test_refinement_moves_the_primitive_to_the_moved_via_point_in_the_demonstrated_subspace(moved, tmp_path):
    """300 CMA-ES episodes in the 29 principal directions (seed 1) raise the success of the mean from the
    imitation's (at most 30%) to at least 60% of 50 evaluation episodes (the pilot run of TASKS, the same
    seed: 54% after 140 episodes, 92% after 280; a first version of this test stopped at 210 and
    measured 48%); the refined mean moves only in those directions, and the saved policy runs the
    same model-free controller on the moved task."""
    result = refine(moved, algorithm="cmaes", episodes=300, seed=1, eval_every=100, eval_episodes=50,
                    progress=False, n_components=29)
    evals = [c["eval_success"] for c in result.curve if c["eval_success"] is not None]
    start = evaluate(moved, n_episodes=50, seed=123)["success_rate"]
    assert start <= 0.3 and evals[-1] >= 0.6, (start, evals)
    refined = result.policy
    assert refined.controller_name == "model_free" and refined.env_kwargs == moved.env_kwargs
    assert result.provenance["n_components"] == 29
    factor = principal_factor(moved.promp.weight_cov, 29)
    step = refined.promp.weight_mean - moved.promp.weight_mean
    coeff = np.linalg.lstsq(factor, step, rcond=None)[0]
    np.testing.assert_allclose(factor @ coeff, step, atol=1e-9 * np.abs(step).max())
    path = str(tmp_path / "refined.npz")
    refined.save(path)
    loaded = ProMPPolicy.load(path)
    np.testing.assert_array_equal(loaded.promp.weight_mean, refined.promp.weight_mean)
    assert loaded.controller_name == "model_free"
    assert json.loads(json.dumps(loaded.env_kwargs)) == json.loads(json.dumps(MOVED))   # tuples come back as lists


def test_a_primitive_with_force_sensors_reads_them_in_the_episode():
    """Box pushing's box-at-2-m primitive models the fingertip force (n_sensor = 2): the wrapper's episode
    of a = 0 is the policy's own deterministic episode, so the controller saw [q, qdot, s] as the policy
    reads it."""
    box = ProMPPolicy.load("policies/BoxPushing-v1.npz")
    primitive = box.promp[0]
    assert primitive.n_sensor == 2
    kwargs = {k: v for k, v in box.controller_kwargs.items() if k in ("kp", "kd", "regularization")}
    policy = ProMPPolicy(primitive, "promp_gym/BoxPushing-v1", controller="model_free",
                         env_kwargs={"box_position": 2.0}, seed=0, **kwargs)
    env = EpisodicWeightSpace("promp_gym/BoxPushing-v1", policy, deterministic=True)
    _, info0 = env.reset(seed=3)
    _, reward, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    ret, last = own_episode(policy, gym.make("promp_gym/BoxPushing-v1", box_position=2.0), info0["task_seed"])
    assert reward == pytest.approx(ret, rel=1e-12) and info["is_success"] == last["is_success"]
    assert env.action_space.shape == (primitive.dim,)
