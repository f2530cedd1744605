"""Weight-space refinement of a mixture of model-free primitives (Sec. 3.3.7) on box pushing (issue 3).

The shipped BoxPushing-v1 mixture (three primitives, one per demonstrated set) is refined for a box it
was not shown (4 kg instead of 1 kg, box and path weights 1e5, ``TASKS[...]["train"]``): the episodic wrapper stacks the
primitives' weights, whitens them with the block-diagonal covariance and runs the policy's
``PrimitiveMixture`` over the moved primitives.
"""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import block_diag

import promp_gym  # noqa: F401
from _episodes import own_episode, shipped_on_train_task
from promp_gym.control.mixture import PrimitiveMixture
from promp_gym.control.model_free import ModelFreeProMP
from promp_gym.evaluation import evaluate
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import EpisodicWeightSpace, refine
from promp_gym.rl.wrapper import principal_factor, weight_distribution, with_mean
from promp_gym.tasks import TASKS

ENV_ID = "promp_gym/BoxPushing-v1"
HEAVY = TASKS[ENV_ID]["train"]["env_kwargs"]
N_PRINCIPAL = TASKS[ENV_ID]["train"]["n_components"]


@pytest.fixture(scope="module")
def heavy():
    """The shipped mixture on the heavy-box task."""
    return shipped_on_train_task(ENV_ID)[1]


def test_the_searched_vector_stacks_the_primitives_with_a_block_diagonal_covariance(heavy):
    prims = heavy.promp
    mean, cov = weight_distribution(prims)
    np.testing.assert_array_equal(mean, np.concatenate([p.weight_mean for p in prims]))
    np.testing.assert_array_equal(cov, block_diag(*[p.weight_cov for p in prims]))
    moved = with_mean(prims, mean + 1.0)
    assert [type(p) for p in moved] == [ModelFreeProMP] * 3
    for p, q in zip(prims, moved):
        np.testing.assert_allclose(q.weight_mean, p.weight_mean + 1.0)
        np.testing.assert_array_equal(q.weight_cov, p.weight_cov)
        assert q.demonstrated is q
    with pytest.raises(ValueError, match=r"weight_mean must have shape \(900,\)"):
        with_mean(prims, mean[:-1])
    # each principal direction of the block-diagonal covariance moves one primitive only: the 57
    # leading ones are the three primitives' 19 demonstrated directions each
    factor = principal_factor(cov, N_PRINCIPAL)
    blocks = np.abs(factor).reshape(3, -1, N_PRINCIPAL).max(axis=1) > 0
    assert np.all(blocks.sum(axis=0) == 1) and list(blocks.sum(axis=1)) == [19, 19, 19]


def test_passes_gymnasium_and_sb3_env_checkers_without_warnings(heavy):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(EpisodicWeightSpace(ENV_ID, heavy, n_components=N_PRINCIPAL), skip_render_check=True)
        sb3_check_env(EpisodicWeightSpace(ENV_ID, heavy, n_components=N_PRINCIPAL))
    assert [str(w.message) for w in caught] == []


def test_zero_action_is_the_policy_and_an_action_moves_every_primitive(heavy):
    """a = 0 gives the return of the policy's own deterministic episode on the same task seed (the
    wrapper runs the policy's mixture, online selection included); an action runs the mixture of the
    moved primitives with the policy's offsets and selection settings."""
    env = EpisodicWeightSpace(ENV_ID, heavy, deterministic=True)
    assert env.action_space.shape == (900,)
    _, info0 = env.reset(seed=3)
    _, reward, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    ret, last = own_episode(heavy, gym.make(ENV_ID, **HEAVY), info0["task_seed"])
    assert reward == pytest.approx(ret, rel=1e-12) and info["is_success"] == last["is_success"]
    assert "box_error" in info and not info["unstable"]

    a = np.random.default_rng(0).standard_normal(env.action_space.shape)
    ctrl = env.controller_for(a)
    assert isinstance(ctrl, PrimitiveMixture) and ctrl.n_primitives == 3
    np.testing.assert_array_equal(ctrl.offsets, heavy.controller.offsets)
    step = env.chol @ a
    for j, (p, q) in enumerate(zip(heavy.promp, ctrl.primitives)):
        np.testing.assert_allclose(q.weight_mean, p.weight_mean + step[300 * j:300 * (j + 1)])


def test_refinement_pushes_the_heavy_box_and_saves_a_mixture(heavy, tmp_path):
    """200 episodes of the task's optimiser (REPS) in the 57 principal directions, refinement seed 1,
    raise the success of the mean from the imitation's (47% of 100 episodes in TASKS' comment; at most
    60% here on 50) to at least 90% of 50 evaluation episodes: the pilot's run with the same seed and
    settings (scripts/pilot_train.py BoxPushing-v1) measured 92% after 100 episodes and 100% after 200
    on these evaluation episodes.  The saved policy is the mixture of the moved primitives, with the
    policy's selection settings, and loads as one."""
    train = TASKS[ENV_ID]["train"]
    result = refine(heavy, algorithm=train["algorithm"], episodes=200, seed=1, eval_every=100, eval_episodes=50,
                    progress=False, n_components=N_PRINCIPAL)
    evals = [c["eval_success"] for c in result.curve if c["eval_success"] is not None]
    start = evaluate(heavy, n_episodes=50, seed=123)["success_rate"]
    assert start <= 0.6 and evals[-1] >= 0.9, (start, evals)
    refined = result.policy
    assert refined.controller_name == "mixture" and refined.env_kwargs == heavy.env_kwargs
    assert refined.controller_kwargs == heavy.controller_kwargs
    # the mean moved in the principal directions only: every primitive along its own demonstrated ones
    mean, cov = weight_distribution(heavy.promp)
    factor = principal_factor(cov, N_PRINCIPAL)
    step = weight_distribution(refined.promp)[0] - mean
    coeff = np.linalg.lstsq(factor, step, rcond=None)[0]
    np.testing.assert_allclose(factor @ coeff, step, atol=1e-9 * np.abs(step).max())
    path = str(tmp_path / "refined.npz")
    refined.save(path)
    loaded = ProMPPolicy.load(path)
    assert loaded.controller_name == "mixture" and len(loaded.promp) == 3
    for p, q in zip(refined.promp, loaded.promp):
        np.testing.assert_array_equal(p.weight_mean, q.weight_mean)
