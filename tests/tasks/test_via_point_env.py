"""Tests of promp_gym/ViaPoint-v0 (thesis Sec. 2.4.1, Table 2.2) and its LQR demonstrator.

Deterministic checks (dynamics, cost bookkeeping, noise-free optimal control) use round-off
tolerances; Monte-Carlo checks state their seeds and use the standard error of their own sample.
"""

import gymnasium as gym
import numpy as np
import pytest

from _env_checks import assert_passes_env_checker
import promp_gym
from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator

ENV_ID = "promp_gym/ViaPoint-v0"



def run_episode(env, policy, seed):
    """Roll out ``policy(obs, t)``; return observations, actions, rewards, flags and infos."""
    obs, info = env.reset(seed=seed)
    observations, actions, rewards, terms, truncs, infos = [obs], [], [], [], [], [info]
    t, done = 0, False
    while not done:
        a = policy(obs, t)
        obs, r, term, trunc, info = env.step(a)
        observations.append(obs)
        actions.append(np.asarray(a, float))
        rewards.append(r)
        terms.append(term)
        truncs.append(trunc)
        infos.append(info)
        t += 1
        done = term or trunc
        assert t <= 1000, "episode does not end"
    return (np.array(observations), np.array(actions), np.array(rewards), terms, truncs, infos)


# ------------------------------------------------------------------ API conformance
@pytest.mark.parametrize("kwargs", [{}, {"n_dof": 2}, {"n_dof": 3, "via_points": ((0.3, [1.0, 0.0, -1.0]),)}])
def test_passes_gymnasium_env_checker(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    assert_passes_env_checker(env)
    env.close()


def test_spaces_and_reset_state():
    env = gym.make(ENV_ID)
    assert env.observation_space.shape == (3,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (1,) and env.action_space.dtype == np.float64
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0.0, 0.0, 0.0])     # fixed start (q, qdot) = (0, 0), phase 0
    assert info["phase"] == 0.0
    env2 = gym.make(ENV_ID, n_dof=2, start_position=[0.5, -0.5])
    obs, _ = env2.reset(seed=0)
    assert obs.shape == (5,) and env2.action_space.shape == (2,)
    np.testing.assert_array_equal(obs, [0.5, -0.5, 0.0, 0.0, 0.0])


def test_render_rgb_array_draws_the_trajectory():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 50 and first.shape[1] > 50
    for _ in range(60):
        env.step(np.array([20.0]))
    later = env.render()
    assert later.shape == first.shape
    assert np.count_nonzero(np.any(later != first, axis=2)) > 100   # the line so far is drawn
    assert gym.make(ENV_ID).unwrapped.render() is None                # no render_mode: nothing
    env.close()
    fresh = gym.make(ENV_ID, render_mode="rgb_array").unwrapped         # before reset: the empty axes
    assert fresh.render().shape == first.shape
    # one frame per step, so that RecordVideo plays an episode in real time, whatever dt
    assert fresh.metadata["render_fps"] == 100 and gym.make(ENV_ID, dt=0.02).unwrapped.metadata["render_fps"] == 50
    assert fresh.metadata["render_fps"] == 100                          # the class's metadata is not shared


# ------------------------------------------------------------------ episode structure
def test_episode_length_termination_and_infos():
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(0)
    obs, act, rew, terms, truncs, infos = run_episode(env, lambda o, t: rng.uniform(-20, 20, 1), seed=3)
    assert len(act) == 100                                            # T = 1 s at dt = 0.01 s
    assert terms == [False] * 99 + [True] and not any(truncs)
    np.testing.assert_allclose(obs[:, -1], np.arange(101) / 100, atol=1e-15)   # phase observation
    for info in infos[1:-1]:
        assert "is_success" not in info and {"cost", "phase"} <= set(info)
    final = infos[-1]
    for key in ("is_success", "episode_cost", "via_errors", "max_via_error", "action_cost_total", "via_cost_total"):
        assert key in final
    assert isinstance(final["is_success"], bool)
    # via-point errors are q - q* at t = 0.4 s and 0.7 s (steps 40 and 70)
    np.testing.assert_allclose(final["via_errors"], [[obs[40, 0] - 1.0], [obs[70, 0] + 0.5]], rtol=1e-15)
    assert final["max_via_error"] == pytest.approx(np.abs(final["via_errors"]).max(), rel=1e-15)
    assert final["is_success"] == (final["max_via_error"] <= 0.1)


def test_reward_is_minus_cost_of_eq_2_4():
    env = gym.make(ENV_ID)
    obs, act, rew, _, _, infos = run_episode(env, lambda o, t: np.array([10.0 * np.sin(t / 7)]), seed=5)
    final = infos[-1]
    # recomputed from the recorded trajectory: 1e6 * sum_via (q - q*)^2 + 0.5 * sum_t u^2
    via = 1e6 * ((obs[40, 0] - 1.0) ** 2 + (obs[70, 0] + 0.5) ** 2)
    effort = 0.5 * np.sum(act ** 2)
    # sums of 100 terms of size up to ~1e6: round-off ~1e-16 * 100 relative
    assert final["episode_cost"] == pytest.approx(via + effort, rel=1e-12)
    assert final["via_cost_total"] == pytest.approx(via, rel=1e-12)
    assert final["action_cost_total"] == pytest.approx(effort, rel=1e-12)
    assert np.sum(rew) == pytest.approx(-final["episode_cost"], rel=1e-12)
    np.testing.assert_allclose(rew, [-i["cost"] for i in infos[1:]], rtol=1e-15)
    # the via-point cost is charged at the step that reaches the via-point
    assert rew[39] == pytest.approx(-(0.5 * act[39, 0] ** 2 + 1e6 * (obs[40, 0] - 1.0) ** 2), rel=1e-12)


def test_euler_dynamics_with_noise():
    # q' = q + dt qdot exactly; qdot' - qdot - dt u is the (seeded) noise
    env = gym.make(ENV_ID)
    obs, act, *_ = run_episode(env, lambda o, t: np.array([3.0]), seed=11)
    np.testing.assert_allclose(obs[1:, 0], obs[:-1, 0] + 0.01 * obs[:-1, 1], rtol=1e-14, atol=1e-15)
    noise = (obs[1:, 1] - obs[:-1, 1]) / 0.01 - act[:, 0]
    assert np.std(noise) > 1.0          # sigma / sqrt(dt) = 40: the plant is noisy


def test_same_seed_same_episode():
    env = gym.make(ENV_ID)
    demo = LQRDemonstrator(env)
    a = run_episode(env, demo.act, seed=123)
    b = run_episode(env, demo.act, seed=123)
    c = run_episode(env, demo.act, seed=124)
    for x, y in zip(a[:3], b[:3]):
        np.testing.assert_array_equal(x, y)
    assert a[5][-1]["episode_cost"] == b[5][-1]["episode_cost"]
    assert not np.allclose(a[0], c[0])
    # a separately made env with the same seed gives the same episode too
    d = run_episode(gym.make(ENV_ID), LQRDemonstrator(gym.make(ENV_ID)).act, seed=123)
    np.testing.assert_array_equal(a[0], d[0])


def test_clipping_step_after_end_and_nan_action():
    env = gym.make(ENV_ID, max_action=5.0, noise_std=0.0).unwrapped
    env.reset(seed=0)
    obs, r, _, _, info = env.step(np.array([100.0]))
    assert obs[1] == pytest.approx(0.05)                 # clipped to 5 m/s^2 for one step
    assert r == pytest.approx(-0.5 * 25.0)                # the clipped action is charged
    assert info["action_clipped"] is True                 # and the step says so (it was silent)
    _, r, _, _, info = env.step(np.array([-5.0]))         # at the limit: nothing clipped
    assert info["action_clipped"] is False and r == pytest.approx(-0.5 * 25.0)
    for _ in range(98):
        env.step(np.zeros(1))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.array([np.nan]))   # never raises inside step
    assert term and info["sim_unstable"] and not info["is_success"]
    assert np.all(np.isfinite(obs)) and np.isfinite(r)
    # the blow-up is charged the stated penalty, and the episode's totals add up to it
    from promp_gym.tasks.via_point.env import UNSTABLE_COST
    assert r == -UNSTABLE_COST and info["cost"] == UNSTABLE_COST
    assert info["episode_cost"] == -r == info["action_cost_total"] + info["via_cost_total"]
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\) \(joint accelerations\), got shape \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"action must be an array of shape \(1,\) .*got None"):
        env.step(None)   # a caller's mistake, not a blow-up (NaN is one)
    # one entry in another shape, or a bool, ran as a normal step (reshape; True as 1.0)
    for bad in ([[1.0]], True, 1.0, "1"):
        with pytest.raises(ValueError, match=r"action must"):
            env.step(bad)


# ------------------------------------------------------------------ demonstrator
def test_lqr_noise_free_cost_equals_riccati_value_and_is_minimal():
    # without noise the LQR rollout's cost is exactly x0^T P_0 x0 (round-off of 100 steps), and
    # since the cost is a convex quadratic in the actions, any perturbation of them costs more
    env = gym.make(ENV_ID, noise_std=0.0)
    demo = LQRDemonstrator(env)
    assert demo.noise_cost == 0.0
    obs, act, *_, infos = run_episode(env, demo.act, seed=0)
    cost = infos[-1]["episode_cost"]
    assert cost == pytest.approx(demo.expected_cost, rel=1e-9)
    assert infos[-1]["is_success"]
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1e-1, 1.0):
        delta = scale * rng.standard_normal(act.shape)
        *_, pinfos = run_episode(env, lambda o, t: act[t] + delta[t], seed=0)
        assert pinfos[-1]["episode_cost"] > cost


def test_lqr_monte_carlo_cost_matches_expected_cost_and_succeeds():
    # 1000 episodes (seeds 0-999): the sample mean of the episode cost lies within 3 standard
    # errors (SE = sample std / sqrt(1000), ~330 on ~32000) of the exact expected cost of the
    # Riccati recursion.  Success: the env docstring says ~99%; measured 99.2%; 0.97 is ~7
    # binomial SE below.  Uses the unwrapped env (no checker wrappers) to stay fast (~2 s).
    env = gym.make(ENV_ID).unwrapped
    demo = LQRDemonstrator(env)
    costs, success = np.empty(1000), np.empty(1000, bool)
    for i in range(1000):
        obs, _ = env.reset(seed=i)
        for t in range(env.horizon):
            obs, _, term, _, info = env.step(demo.act(obs, t))
        assert term
        costs[i], success[i] = info["episode_cost"], info["is_success"]
    se = costs.std(ddof=1) / np.sqrt(len(costs))
    assert abs(costs.mean() - demo.expected_cost) < 3 * se
    # certainty equivalence: the gains do not depend on the noise, which only adds noise_cost
    quiet = LQRDemonstrator(gym.make(ENV_ID, noise_std=0.0))
    np.testing.assert_allclose(demo.gains, quiet.gains, rtol=1e-12, atol=1e-12)
    assert demo.noise_cost > 0
    assert demo.expected_cost - demo.noise_cost == pytest.approx(quiet.expected_cost, rel=1e-12)
    assert success.mean() >= 0.97


def test_lqr_with_two_dofs_and_bias():
    via = ((0.4, [1.0, -1.0]), (0.7, [-0.5, 0.5]))
    env = gym.make(ENV_ID, n_dof=2, noise_std=0.0, via_points=via)
    demo = LQRDemonstrator(env)
    obs, act, *_, infos = run_episode(env, demo.act, seed=0)
    assert act.shape == (100, 2)
    assert infos[-1]["episode_cost"] == pytest.approx(demo.expected_cost, rel=1e-9)
    assert infos[-1]["via_errors"].shape == (2, 2)
    # the optimal controller trades ~1 cm of accuracy against effort (via_weight 1e6)
    assert np.abs(infos[-1]["via_errors"]).max() < 0.03
    # the DoFs are decoupled: the 2-DoF optimal cost is the sum of the two 1-DoF optimal costs
    one = [LQRDemonstrator(gym.make(ENV_ID, noise_std=0.0, via_points=((0.4, a), (0.7, b)))).expected_cost
           for a, b in ((1.0, -0.5), (-1.0, 0.5))]
    assert demo.expected_cost == pytest.approx(sum(one), rel=1e-9)
    # a biased demonstrator aims 0.2 m off: its via-point errors move by ~0.2
    biased = LQRDemonstrator(env, bias=0.2)
    *_, binfos = run_episode(env, biased.act, seed=0)
    np.testing.assert_allclose(binfos[-1]["via_errors"] - infos[-1]["via_errors"], 0.2, atol=0.01)
    assert not binfos[-1]["is_success"]


def test_collected_demonstrations_fit_a_promp_through_the_via_points():
    # 50 LQR demonstrations (seeds 0-49) -> ProMP.fit.  The fitted mean at t = 0.4 s / 0.7 s is
    # the demonstrations' mean there up to the basis' approximation error (< 1 cm), and that
    # mean is within 5 cm of the via-points (LQR bias <= 1.7 cm + 5 SE of 3.2 cm / sqrt(50)).
    demos = promp_gym.collect_demonstrations(ENV_ID, n=50, seed=0)
    assert len(demos) == 50 and demos.n_dof == 1 and demos.dt == 0.01
    again = promp_gym.collect_demonstrations(ENV_ID, n=3, seed=0)
    np.testing.assert_array_equal(again.positions()[2], demos.positions()[2])
    promp = promp_gym.ProMP.fit(demos, n_basis=20)
    assert promp.duration == pytest.approx(1.0) and promp.n_dof == 1
    pos = np.array(demos.positions())[:, :, 0]                 # (50, 101)
    mean, cov = promp.state_distribution(np.array([0.4, 0.7]))
    np.testing.assert_allclose(mean[:, 0], pos[:, [40, 70]].mean(0), atol=0.01)
    np.testing.assert_allclose(mean[:, 0], [1.0, -0.5], atol=0.05)
    # the spread at the via-points is the demonstrations' spread (ratio within 20%)
    ratio = np.sqrt(cov[:, 0, 0]) / pos[:, [40, 70]].std(0, ddof=1)
    assert np.all((ratio > 0.8) & (ratio < 1.2))


# ------------------------------------------------------------------ arguments
@pytest.mark.parametrize("kwargs, match", [
    ({"n_dof": 0}, "n_dof must be a positive integer"),
    ({"n_dof": 1.5}, "n_dof must be a positive integer"),
    ({"dt": -0.01}, "dt must be a positive number"),
    ({"duration": 0.0}, "duration must be a positive number"),
    ({"duration": 1.005}, r"duration \(1.005\) must be a multiple of dt"),
    ({"noise_std": -1.0}, "noise_std must be a non-negative number"),
    ({"via_weight": np.nan}, "via_weight must be a non-negative number"),
    ({"action_cost": -0.5}, "action_cost must be a non-negative number"),
    ({"tolerance": 0.0}, "tolerance must be a positive number"),
    ({"max_action": -1.0}, "max_action must be a positive number"),
    ({"dt": "a"}, "dt must be a positive number, got 'a'"),
    ({"dt": True}, "dt must be a positive number, got True"),
    ({"noise_std": None}, "noise_std must be a non-negative number, got None"),
    ({"render_mode": "ansi"}, "render_mode must be None or one of"),
    ({"via_points": ((0.405, 1.0),)}, "via-point time 0.405 must be a multiple of dt"),
    ({"via_points": ((1.5, 1.0),)}, r"via-point time 1.5 must be a multiple of dt=0.01 in \(0, 1.0\]"),
    ({"via_points": ((0.4, 1.0), (0.4, 2.0))}, "two via-points at the same time"),
    ({"via_points": ((0.4, np.nan),)}, "via-point position at t=0.4 must be finite"),
    ({"via_points": [1.0, 2.0]}, "via_points must be a sequence of"),
    # cast before: text and bools were numbers
    ({"via_points": (("0.4", "1.0"),)}, "via_points must be a sequence of"),
    ({"via_points": ((0.4, True),)}, "via_points must be a sequence of"),
    ({"start_position": True}, "start_position must be a scalar or 1 values"),
    ({"start_position": "0.5"}, "start_position must be a scalar or 1 values"),
    ({"n_dof": 2, "via_points": ((0.4, [1.0, 2.0, 3.0]),)}, "via_points must be a sequence of"),
    ({"via_points": ((np.nan, 1.0),)}, "via-point time must be finite"),
    ({"via_points": ()}, "via_points must contain at least one"),
    ({"n_dof": 2, "start_position": [0.0, 0.0, 0.0]}, "start_position must be a scalar or 2 values"),
    ({"start_position": np.nan}, "start_position must be finite"),
])
@pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")
def test_bad_kwargs_give_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)


def test_unknown_kwarg_names_itself():
    with pytest.raises(TypeError, match="n_dofs"):
        gym.make(ENV_ID, n_dofs=2)


@pytest.mark.parametrize("target, tolerance, success", [(0.09, 0.1, True), (0.11, 0.1, False), (-0.11, 0.1, False),
                                                         (0.19, 0.2, True), (0.1, 0.1, True)])   # <=, as documented
def test_success_is_every_via_point_within_the_tolerance(target, tolerance, success):
    """Noise-free with zero actions the position stays at the start, 0, so a via-point at ``q*`` is
    missed by ``|q*|``: success exactly when that is within ``tolerance`` (the random-action test
    above could not tell a doubled tolerance)."""
    env = gym.make(ENV_ID, noise_std=0.0, via_points=((0.5, target),), tolerance=tolerance)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(1))
        done = term or trunc
    assert info["max_via_error"] == pytest.approx(abs(target), abs=1e-12)
    assert info["is_success"] is success


def test_the_demonstrators_bias_is_a_number_or_one_per_dof():
    """NaN recorded NaN actions, True aimed 1.0 off (expected cost 32,079 -> 59,337), "0.5" was taken."""
    from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator

    env = gym.make(ENV_ID).unwrapped
    for bias in (float("nan"), True, "0.5", [0.1, 0.2]):
        with pytest.raises(ValueError, match=r"bias must be a finite number or 1 finite numbers \(one per DoF\)"):
            LQRDemonstrator(env, bias=bias)
    assert LQRDemonstrator(env, bias=[0.1]).expected_cost == LQRDemonstrator(env, bias=0.1).expected_cost > \
        LQRDemonstrator(env).expected_cost
