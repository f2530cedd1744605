"""The vectorised via-point simulator reproduces ViaPointEnv episode for episode."""
import numpy as np
import pytest

from promp_gym.tasks.via_point.batch import env_noise, rollout_batch
from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator
from promp_gym.tasks.via_point.env import COMBINATION_VIA_POINTS, DEFAULT_VIA_POINTS, ViaPointEnv


def _lqr_policy(lqr, extra_gain=1.0):
    gains = lqr.gains

    def act(y, t):
        return extra_gain * (np.concatenate([y, np.ones((len(y), 1))], axis=1) @ gains[t].T)
    return act


def _env_episode(env, policy, seed):
    """One env episode; returns states, the actions the env applied (clipped) and the final info."""
    obs, _ = env.reset(seed=seed)
    d = env.n_dof
    states, actions, info, done = [obs[:2 * d]], [], {}, False
    t = 0
    while not done:
        a = policy(obs[None, :2 * d], t)[0]
        obs, _, done, _, info = env.step(a)
        states.append(obs[:2 * d])
        actions.append(np.clip(a, -env.max_action, env.max_action))
        t += 1
    return np.array(states), np.array(actions), info


@pytest.mark.parametrize("kwargs, extra_gain", [
    ({}, 1.0),
    ({"n_dof": 2, "via_points": ((0.3, (0.5, -0.2)), (0.8, (-1.0, 0.4))), "via_weight": 3e5,
      "action_cost": 0.1, "noise_std": 2.0, "start_position": (0.1, -0.1)}, 1.0),
    # clipping active: the LQR actions scaled up hit max_action
    ({"max_action": 40.0, "via_points": DEFAULT_VIA_POINTS + COMBINATION_VIA_POINTS}, 3.0),
])
def test_same_noise_gives_the_env_episode_exactly(kwargs, extra_gain):
    env = ViaPointEnv(**kwargs)
    policy = _lqr_policy(LQRDemonstrator(env), extra_gain)
    eps_all, infos, states_all = [], [], []
    for seed in (3, 4, 5):
        states, actions, info = _env_episode(env, policy, seed)
        eps_all.append(env_noise(states, actions, env.dt))
        infos.append(info)
        states_all.append(states)
    out = rollout_batch(policy, 3, env=env, noise=np.array(eps_all))
    np.testing.assert_allclose(out["states"], np.array(states_all), rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["costs"], [i["episode_cost"] for i in infos], rtol=1e-10)
    np.testing.assert_allclose(out["action_costs"], [i["action_cost_total"] for i in infos], rtol=1e-10)
    np.testing.assert_allclose(out["via_costs"], [i["via_cost_total"] for i in infos], rtol=1e-9)
    np.testing.assert_allclose(out["via_errors"], np.array([i["via_errors"] for i in infos]), atol=1e-10)
    assert out["success"].tolist() == [i["is_success"] for i in infos]
    if "max_action" in kwargs:
        assert np.abs(out["actions"]).max() == kwargs["max_action"]   # clipping was exercised


def test_lqr_mean_cost_matches_the_exact_expected_cost():
    env = ViaPointEnv()
    lqr = LQRDemonstrator(env)
    out = rollout_batch(_lqr_policy(lqr), 2000, seed=11, env=env)
    se = out["costs"].std(ddof=1) / np.sqrt(2000)
    assert abs(out["costs"].mean() - lqr.expected_cost) < 3 * se
    assert abs(lqr.expected_cost - 32079) < 1
    assert out["states"].shape == (2000, 101, 2) and out["actions"].shape == (2000, 100, 1)
    assert out["via_errors"].shape == (2000, 2, 1)
    assert 0.97 < out["success"].mean() <= 1.0 and not out["unstable"].any()


def test_parameters_come_from_the_env_and_the_seed_fixes_the_noise():
    env = ViaPointEnv(noise_std=0.0, via_points=((0.5, 2.0),), via_weight=10.0, action_cost=1.0)
    out = rollout_batch(lambda y, t: np.ones((len(y), 1)), 2, seed=0, env=env)
    # noise-free constant acceleration 1: q_50 = dt^2 * sum_{k<50} k = 0.1225
    q50 = env.dt ** 2 * sum(range(50))
    np.testing.assert_allclose(out["states"][:, 50, 0], q50)
    np.testing.assert_allclose(out["costs"], 100 * 1.0 + 10.0 * (q50 - 2.0) ** 2)
    a = rollout_batch(_lqr_policy(LQRDemonstrator(ViaPointEnv())), 5, seed=7)
    b = rollout_batch(_lqr_policy(LQRDemonstrator(ViaPointEnv())), 5, seed=7)
    np.testing.assert_array_equal(a["costs"], b["costs"])


def test_non_finite_actions_are_flagged_unstable():
    env = ViaPointEnv()
    out = rollout_batch(lambda y, t: np.where(np.arange(len(y))[:, None] == 1, np.nan, 0.0), 3, seed=0, env=env)
    assert out["unstable"].tolist() == [False, True, False]
    assert not out["success"][1]
    assert np.all(np.isfinite(out["states"]))


def test_bad_input_names_the_argument():
    env = ViaPointEnv()
    zero = lambda y, t: np.zeros((len(y), 1))  # noqa: E731
    with pytest.raises(ValueError, match="n must be"):
        rollout_batch(zero, 0, env=env)
    with pytest.raises(ValueError, match="noise must have shape"):
        rollout_batch(zero, 2, env=env, noise=np.zeros((2, 5, 1)))
    with pytest.raises(ValueError, match="policy_fn must return"):
        rollout_batch(lambda y, t: np.zeros((len(y), 3)), 2, env=env)
    with pytest.raises(ValueError, match="either env or env_kwargs"):
        rollout_batch(zero, 2, env=env, dt=0.02)
    with pytest.raises(TypeError, match="policy_fn"):
        rollout_batch(None, 2, env=env)


def test_sampled_plant_noise_has_the_env_variance_and_follows_the_seed():
    """Zero actions: the final velocity is dt * sum_t eps_t, whose variance is T dt noise_std^2 (eps ~
    N(0, noise_std^2 / dt)).  4000 episodes (seed 0) match it within 10 % (about 4.5 standard errors,
    sqrt(2 / 4000) relative); seeds 0 and 1 give other noise."""
    env = ViaPointEnv()
    zero = lambda y, t: np.zeros((len(y), 1))  # noqa: E731
    a = rollout_batch(zero, 4000, seed=0, env=env)
    final_velocity = a["states"][:, -1, 1]
    assert final_velocity.var(ddof=1) == pytest.approx(env.horizon * env.dt * env.noise_std ** 2, rel=0.10)
    b = rollout_batch(zero, 4000, seed=1, env=env)
    assert not np.allclose(a["states"][:, -1], b["states"][:, -1])


def test_a_state_that_blows_up_after_the_last_via_point_is_flagged_unstable():
    """Infinite plant noise on the last step of episode 1 (after both via-points, so its cost stays
    finite): that episode is unstable and fails, its non-finite velocity is zeroed, the others are untouched."""
    env = ViaPointEnv()
    noise = np.zeros((3, env.horizon, 1))
    noise[1, -1, 0] = np.inf
    out = rollout_batch(_lqr_policy(LQRDemonstrator(env)), 3, env=env, noise=noise)
    assert env.via_steps.max() < env.horizon and np.all(np.isfinite(out["costs"]))
    assert out["unstable"].tolist() == [False, True, False]
    assert out["success"].tolist() == [True, False, True]
    assert np.all(np.isfinite(out["states"])) and out["states"][1, -1, 1] == 0.0
