"""EpisodicWeightSpace: a task episode per step, weights in whitened coordinates (issue 3)."""
import warnings

import gymnasium as gym
import numpy as np
import pytest

import promp_gym
from _episodes import own_episode
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import EpisodicWeightSpace
from promp_gym import policy as policy_module

ENV_ID = "promp_gym/ViaPoint-v0"


@pytest.fixture(scope="module")
def policy():
    demos = promp_gym.collect_demonstrations(ENV_ID, n=60, seed=11)
    return ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=20, width_factor=1.5), ENV_ID, seed=0)


def _env(policy, **kw):
    return EpisodicWeightSpace(gym.make(ENV_ID), policy, **kw)


def test_passes_gymnasium_and_sb3_env_checkers_without_warnings(policy):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(_env(policy), skip_render_check=True)
        sb3_check_env(_env(policy))
    assert [str(w.message) for w in caught] == []


def test_sb3_ppo_trains_on_it_without_warnings(policy):
    from stable_baselines3 import PPO
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = PPO("MlpPolicy", _env(policy, action_scale=3.0), n_steps=16, batch_size=16, n_epochs=2, seed=0,
                    device="cpu", verbose=0)
        model.learn(32)
    assert [str(w.message) for w in caught] == []
    act, _ = model.predict(np.ones(1, dtype=np.float32), deterministic=True)
    assert act.shape == (policy.promp.dim,)


def test_zero_action_is_the_imitation_policy_and_whitening_is_exact(policy):
    env = _env(policy, action_scale=2.0)
    np.testing.assert_allclose(env.weights(np.zeros(env.promp.dim)), policy.promp.weight_mean)
    np.testing.assert_allclose(env.chol @ env.chol.T, policy.promp.weight_cov, rtol=1e-9,
                               atol=1e-12 * np.abs(policy.promp.weight_cov).max())
    a = np.random.default_rng(0).standard_normal((5, env.promp.dim))
    np.testing.assert_allclose(env.action_of(env.weights(a)), a, rtol=1e-6, atol=1e-6)
    # a ~ N(0, I / scale^2) draws weights from the demonstrations' distribution: the via-point
    # position's spread matches the ProMP's (20000 draws: SE of a std ratio 0.005; 3%)
    draws = np.random.default_rng(1).standard_normal((20000, env.promp.dim)) / env.action_scale
    phi = policy.promp.position_basis(np.array([0.4]))[0]
    q = env.weights(draws) @ phi.T
    expected = np.sqrt(phi @ policy.promp.weight_cov @ phi.T)[0, 0]
    assert abs(q.std() / expected - 1) < 0.03


def test_an_episode_is_the_controller_on_the_task(policy):
    """With a = 0 the step's reward is the return of the imitation policy on the same task seed."""
    env = _env(policy)
    _, info0 = env.reset(seed=3)
    _, reward, terminated, truncated, info = env.step(np.zeros(env.promp.dim, dtype=np.float32))
    assert terminated and not truncated and info["episode_return"] == reward
    ret, last = own_episode(policy, gym.make(ENV_ID), info0["task_seed"])
    # the via-point controller injects no noise (the plant's is larger), so both are the same
    assert reward == pytest.approx(ret, rel=1e-9)
    assert info["is_success"] == last["is_success"] and "max_via_error" in info
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.promp.dim))


def _returns_without_plant_noise(policy, deterministic, seeds=(1, 2, 1)):
    """The returns at a = 0 of episodes reset with ``seeds`` on the task with its plant noise off: only the
    controller's injected noise can make them differ."""
    env = EpisodicWeightSpace(gym.make(ENV_ID, noise_std=0.0), policy, deterministic=deterministic)
    returns = []
    for seed in seeds:
        env.reset(seed=seed)
        returns.append(env.step(np.zeros(env.action_space.shape, dtype=np.float32))[1])
    return returns


def test_the_controller_noise_is_drawn_per_episode_from_the_reset_seed(policy):
    """Episodes reset with other seeds got the same controller noise (one fixed generator): the same return."""
    first, other, again = _returns_without_plant_noise(policy, deterministic=False)
    assert first != other and again == first


def test_deterministic_switches_the_controller_noise_off(policy):
    """``deterministic=True`` was ignored: with the plant's noise off the returns still differed between seeds."""
    returns = _returns_without_plant_noise(policy, deterministic=True)
    assert returns[0] == returns[1] == returns[2]
    assert returns[0] != _returns_without_plant_noise(policy, deterministic=False, seeds=(1,))[0]


def test_blow_ups_get_the_stated_penalty_and_never_raise(policy, monkeypatch):
    env = _env(policy, unstable_return=-123.0)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.full(env.promp.dim, np.nan))
    assert reward == -123.0 and info["unstable"] and not info["is_success"]

    class Exploding:
        def __init__(self, *args, **kwargs):
            raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(policy_module, "ModelBasedController", Exploding)
    env.reset(seed=1)
    _, reward, _, _, info = env.step(np.zeros(env.promp.dim))
    assert reward == -123.0 and info["unstable"] and "singular" in info["error"]


def test_a_final_sim_unstable_flag_gets_the_penalty_even_with_a_finite_return(policy):
    """A task that reports ``info["sim_unstable"]`` on its last step (a blow-up the task caught, whose
    return is still finite) is scored ``min(unstable_return, its return)``, marked unstable and never
    a success, even when that step also claims ``is_success``: the penalty when it is the lower, the
    task's own charge when that is (a blow-up never scores better than the task charged it; with the
    penalty alone, -1e7, a NaN action ranked above a finite ViaPoint episode of -2e11)."""

    class BlowsUpAtTheEnd(gym.Wrapper):
        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            if term or trunc:
                info = {**info, "sim_unstable": True, "is_success": True}
            return obs, r, term, trunc, info

    for penalty in (-1e9, -123.0):
        env = EpisodicWeightSpace(BlowsUpAtTheEnd(gym.make(ENV_ID)), policy, unstable_return=penalty)
        env.reset(seed=0)
        _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        ret = info["episode_return"]
        assert terminated and np.isfinite(ret) and -1e9 < ret < -123.0
        assert reward == min(penalty, ret) and info["unstable"] and info["sim_unstable"] and not info["is_success"]


def test_mean_weights_is_a_copy(policy):
    """It handed out the policy's own weight_mean: ``m += 1`` moved the policy and the whitening."""
    env = _env(policy)
    before = policy.promp.weight_mean.copy()
    m = env.mean_weights()
    m += 1.0
    np.testing.assert_array_equal(policy.promp.weight_mean, before)
    np.testing.assert_array_equal(env.mean_weights(), before)


def test_principal_factor_has_reproducible_signs(monkeypatch):
    """``principal_factor(R diag(1, 4, 9) R^T, 2)`` (R a random rotation, seed 0) is ``[3 r_3, 2 r_2]``
    with each column's sign chosen so that its largest-magnitude entry is positive, whatever signs
    the eigensolver returns: the same factor for all 8 sign flips of ``eigh``'s eigenvectors (the
    coordinates of a search, and of a refined policy file, must not depend on them)."""
    from promp_gym.rl.wrapper import principal_factor

    rot, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))
    cov = rot @ np.diag([1.0, 4.0, 9.0]) @ rot.T
    factor = principal_factor(cov, 2)
    expected = rot[:, [2, 1]] * np.array([3.0, 2.0])
    expected *= np.sign(expected[np.argmax(np.abs(expected), axis=0), [0, 1]])
    np.testing.assert_allclose(factor, expected, rtol=0, atol=1e-12)
    assert np.all(factor[np.argmax(np.abs(factor), axis=0), [0, 1]] > 0)
    real_eigh = np.linalg.eigh
    for flips in np.array(np.meshgrid(*[[1.0, -1.0]] * 3)).reshape(3, -1).T:
        monkeypatch.setattr(np.linalg, "eigh", lambda a, flips=flips: (real_eigh(a)[0], real_eigh(a)[1] * flips))
        np.testing.assert_array_equal(principal_factor(cov, 2), factor)


def test_a_policy_that_states_its_horizon_runs_its_episodes(policy):
    """A model-based policy may state the horizon in its controller settings (ProMPPolicy allows it;
    the wrapper requires the env's); the episode's controller raised 'multiple values for keyword
    argument horizon'."""
    stated = ProMPPolicy(policy.promp, ENV_ID, horizon=100, seed=0)
    env = _env(stated)
    env.reset(seed=0)
    assert env.controller_for(np.zeros(env.action_space.shape)).horizon == 100
    _, reward, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert np.isfinite(reward) and not info["unstable"]


def test_bad_arguments(policy):
    with pytest.raises(TypeError, match="policy"):
        EpisodicWeightSpace(gym.make(ENV_ID), "not a policy")
    with pytest.raises(ValueError, match="action_scale"):
        _env(policy, action_scale=0.0)
    env = _env(policy)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(3))
    # a (2, n/2) array has the right number of entries: it was flattened and run
    n = env.action_space.shape[0]
    with pytest.raises(ValueError, match=rf"action must have shape \({n},\) \(whitened weights\), got shape \(2, {n // 2}\)"):
        env.step(np.zeros((2, n // 2)))
    with pytest.raises(ValueError, match="unstable_return must be a finite number, got True"):
        _env(policy, unstable_return=True)     # was a return of 1.0


def test_a_task_of_another_shape_is_refused_at_construction(policy):
    """A 1-DoF, 100-step policy on a 2-DoF or a 200-step ViaPoint task: refused here (every rollout
    was scored as a blow-up, -1e7, and training went on)."""
    with pytest.raises(ValueError, match="env has 2 DoFs but the policy's ProMP has 1"):
        EpisodicWeightSpace(gym.make(ENV_ID, n_dof=2), policy)
    with pytest.raises(ValueError, match="env's horizon 200 differs from the policy controller's 100 steps"):
        EpisodicWeightSpace(gym.make(ENV_ID, duration=2.0), policy)


def test_principal_factor_takes_no_round_off_directions():
    """A rank-3 covariance passed with n_components=5: the check was for eigenvalues <= 0, so two of the
    searched directions were arbitrary eigenvectors of round-off eigenvalues (about 1e-17), and after
    nearest_spd's floor (1e-12 of the largest) of any size.  Refused now, below 1e-10 of the largest."""
    from promp_gym.core.learning import nearest_spd
    from promp_gym.rl.wrapper import principal_factor

    rng = np.random.default_rng(0)
    a = rng.standard_normal((20, 3)) * 0.1
    cov = a @ a.T
    assert principal_factor(cov, 3).shape == (20, 3)
    for c in (cov, nearest_spd(cov)):
        with pytest.raises(ValueError, match=r"has only 3 eigenvalues above 1e-10 of its largest, n_components=5"):
            principal_factor(c, 5)
