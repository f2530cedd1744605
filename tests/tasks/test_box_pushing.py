"""Tests of promp_gym/BoxPushing-v1 (thesis Sec. 3.4.2-3.4.3, Fig. 3.2) and its demonstrator.

Measured with the default demonstrator (see the env docstring): 100% success in 100 episodes
each with the box at 3 m and uniform in [2, 3] m; the tests ask for >= 90% of 20.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")


import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from _env_checks import assert_passes_env_checker  # noqa: E402
import promp_gym  # noqa: E402,F401
from promp_gym.tasks import TASKS  # noqa: E402
from promp_gym.tasks.box_pushing import (BOX_TARGET, HEAVY_BOX_MASS, BoxPushingDemonstrator,  # noqa: E402
                                         BoxPushingEnv)
from promp_gym.tasks.box_pushing.env import initial_posture  # noqa: E402

ENV_ID = "promp_gym/BoxPushing-v1"


def rollout(env, demo, seed, box=None):
    """One demonstrator episode; returns observations (T+1, 11), actions (T, 4) and the infos."""
    obs, info = env.reset(seed=seed, options=None if box is None else {"box_position": box})
    observations, actions, infos = [obs], [], [info]
    for t in range(env.horizon):
        a = demo.act(obs, t)
        obs, _, term, trunc, info = env.step(a)
        observations.append(obs)
        actions.append(a)
        infos.append(info)
        if term or trunc:
            break
    assert term and not trunc
    return np.array(observations), np.array(actions), infos


# ------------------------------------------------------------------ API conformance
@pytest.mark.parametrize("kwargs", [{}, {"no_box": True}, {"box_mass": HEAVY_BOX_MASS}])
def test_passes_gymnasium_env_checker(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    assert_passes_env_checker(env)
    env.close()


def test_spaces_timing_and_model():
    env = gym.make(ENV_ID).unwrapped
    assert env.observation_space.shape == (11,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float64
    np.testing.assert_allclose(env.action_space.high, [300, 200, 120, 60])
    assert env.model.opt.timestep == pytest.approx(0.002) and env.dt == pytest.approx(0.01)
    assert env.horizon == 200 and env.n_dof == 4
    np.testing.assert_allclose(env.model.body_mass[1:5], 1.0)
    assert env.model.body("box").mass[0] == pytest.approx(1.0)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float64 and obs[8] == 0.0
    assert 2.0 <= info["box_position"] <= 3.0
    np.testing.assert_allclose(env.state_from_observation(obs[None])[0], obs[:8])
    np.testing.assert_allclose(env.sensor_from_observation(obs), obs[9:11])
    assert env.sensor_dim == 2
    np.testing.assert_allclose(obs[:4], initial_posture(), atol=0.0100001)


def test_renders_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (64, 96, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()


def test_same_seed_same_episode_other_seed_other_episode():
    env = BoxPushingEnv()
    a = rollout(env, BoxPushingDemonstrator(env), seed=3)
    b = rollout(env, BoxPushingDemonstrator(env), seed=3)
    c = rollout(env, BoxPushingDemonstrator(env), seed=4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2][0]["box_position"] == b[2][0]["box_position"] != c[2][0]["box_position"]
    assert not np.allclose(a[1], c[1])


# ------------------------------------------------------------------ hidden box position
def test_the_box_position_is_drawn_after_the_joint_noise():
    """The documented draw order of ``reset(seed)``: the joint noise U(-c, c)^4, then the box position
    U(box_position_range), always drawn, so a fixed box (option or argument) leaves the posture of the
    seed unchanged."""
    from gymnasium.utils import seeding

    env = BoxPushingEnv()
    for seed in (0, 5):
        rng, _ = seeding.np_random(seed)
        c = env.reset_noise_scale
        posture = env.init_qpos[:4] + rng.uniform(-c, c, 4)
        box = float(rng.uniform(*env.box_position_range))
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(obs[:4], posture)
        assert info["box_position"] == box
        np.testing.assert_array_equal(env.reset(seed=seed, options={"box_position": 2.5})[0][:4], posture)


def test_box_position_is_not_in_the_observation():
    env = BoxPushingEnv()
    inits = [env.reset(seed=7, options={"box_position": x})[0] for x in (2.0, 2.6, 3.0)]
    inits.append(env.reset(seed=7)[0])
    inits.append(BoxPushingEnv(box_position=2.2).reset(seed=7)[0])
    inits.append(BoxPushingEnv(no_box=True).reset(seed=7)[0])
    for obs in inits[1:]:
        np.testing.assert_array_equal(obs, inits[0])
    # and until the fingertip reaches the nearer box, the whole episode is the same
    near = rollout(env, BoxPushingDemonstrator(env), seed=7, box=2.0)
    far = rollout(env, BoxPushingDemonstrator(env), seed=7, box=3.0)
    first_contact = int(np.argmax(np.abs(near[0][:, 9]) > 0.05))   # first reading of the box
    assert 45 < first_contact < 60
    np.testing.assert_array_equal(near[0][:first_contact], far[0][:first_contact])


# ------------------------------------------------------------------ physics
def test_normal_box_is_pushed_to_the_target_heavy_box_does_not_move():
    env = BoxPushingEnv()
    infos = rollout(env, BoxPushingDemonstrator(env), seed=0, box=2.0)[2]
    assert infos[-1]["box_displacement"] == pytest.approx(1.5, abs=0.06)
    assert abs(infos[-1]["box_final_position"] - BOX_TARGET) <= 0.05 and infos[-1]["is_success"]
    heavy = BoxPushingEnv(box_mass=HEAVY_BOX_MASS)
    for gain in (15.0, 2.0):   # stiff default (torque-limited push) and compliant demonstrator
        obs, _, infos = rollout(heavy, BoxPushingDemonstrator(heavy, gain=gain), seed=0, box=2.0)
        assert abs(infos[-1]["box_displacement"]) < 1e-3
        assert infos[-1]["max_push_force"] > 10.0
        assert not infos[-1]["is_success"]


def test_a_torque_beyond_the_motor_limits_is_clipped_and_said():
    """The torques are clipped to the action space (the effort term sees the clipped ones); the step's
    ``action_clipped`` says when (it was silent)."""
    env = BoxPushingEnv()
    env.reset(seed=0)
    limits = env.action_space.high
    assert env.step(3.0 * limits)[4]["action_clipped"] is True
    assert env.step(0.5 * limits)[4]["action_clipped"] is False


def test_a_box_short_of_its_target_fails_as_one_beyond_it(monkeypatch):
    """The box test bounds ``|box - target|``: the demonstrator's push (box 3.0, seed 0) measured against
    a target 0.1 m farther ends 0.1 m short and fails, though its path is followed."""
    import promp_gym.tasks.box_pushing.env as box_env

    monkeypatch.setattr(box_env, "BOX_TARGET", BOX_TARGET + 0.1)
    env = BoxPushingEnv()
    final = rollout(env, BoxPushingDemonstrator(env), seed=0, box=3.0)[2][-1]
    assert final["box_error"] == pytest.approx(-0.1, abs=0.03)
    assert final["max_path_error"] <= 0.05 and final["ee_end_error"] <= 0.05
    assert not final["is_success"]


def test_holding_the_start_pose_stays_on_the_path_and_fails_its_end():
    """The path test also bounds the distance from the path's end: without a box, an arm held at its
    start pose (gravity compensation and PD) stays within the path tolerance all episode but ends 1.9 m
    from the end of the push, and fails."""
    env = BoxPushingEnv(no_box=True)
    env.reset(seed=0)
    base = env.unwrapped
    q0 = base.data.qpos[:4].copy()
    done = False
    while not done:
        d = base.data
        u = d.qfrc_bias[:4] + 400.0 * (q0 - d.qpos[:4]) - 40.0 * d.qvel[:4]
        _, _, term, trunc, info = env.step(u)
        done = term or trunc
    assert info["max_path_error"] <= 0.05 and info["ee_end_error"] > 1.5
    assert not info["is_success"]


def test_force_sensor_reads_the_push_and_nothing_without_a_box():
    env = BoxPushingEnv()
    obs, _, infos = rollout(env, BoxPushingDemonstrator(env), seed=1, box=2.0)
    fx = obs[1:, 9]
    # contact_time is the time of the first step whose push -F_x exceeds 0.5 N (infos[k]: step k, 0 the reset)
    first = 1 + int(np.argmax([-info["force"][0] > 0.5 for info in infos[1:]]))
    assert -infos[first]["force"][0] > 0.5 and infos[-1]["contact_time"] == pytest.approx(first * env.dt)
    contact = int(round(infos[-1]["contact_time"] / env.dt))
    assert np.all(np.abs(obs[: contact - 1, 9:]) < 0.05)       # free motion: ~0 (1 g fingertip)
    assert fx.min() < -5.0 and infos[-1]["max_push_force"] == pytest.approx(-fx.min())
    # while the box is pushed along the table the fingertip feels it push back (-x)
    assert np.mean(fx[contact:contact + 50] < -0.5) > 0.5
    free = BoxPushingEnv(no_box=True)
    obs, _, infos = rollout(free, BoxPushingDemonstrator(free), seed=1)
    assert np.max(np.abs(obs[:, 9:])) < 0.05 and np.isnan(infos[-1]["contact_time"])
    assert "box_position" not in infos[-1] and infos[-1]["is_success"]


# ------------------------------------------------------------------ demonstrations (Sec. 3.4.2)
@pytest.mark.parametrize("env_kwargs", [{"box_position": 2.0}, {"box_position": 3.0}, {"no_box": True}])
def test_demonstration_sets_mostly_succeed(env_kwargs):
    demos = promp_gym.collect_demonstrations(ENV_ID, n=20, seed=100, env_kwargs=env_kwargs)
    assert len(demos) == 20 and demos.n_dof == 4 and demos.dt == pytest.approx(0.01)
    assert demos.success_rate() >= 0.9                         # measured: 1.0
    ep = demos.episodes[0]
    assert ep["observations"].shape == (201, 11) and ep["actions"].shape == (200, 4)
    # states, forces and the commanded torques are all recorded, and the set varies
    spread = np.std([e["observations"][100, :4] for e in demos.episodes], axis=0)
    assert np.all(spread > 1e-3)
    if "box_position" in env_kwargs:
        assert min(e["observations"][:, 9].min() for e in demos.episodes) < -5.0


def test_uniform_box_positions_mostly_succeed():
    env = BoxPushingEnv()
    demo = BoxPushingDemonstrator(env)
    results = [rollout(env, demo, seed=s)[2] for s in range(200, 210)]
    positions = [r[0]["box_position"] for r in results]
    assert min(positions) >= 2.0 and max(positions) <= 3.0 and np.std(positions) > 0.1
    assert np.mean([r[-1]["is_success"] for r in results]) >= 0.9   # measured: 1.0 of 100


def test_registered_with_its_demonstration_sets():
    spec = TASKS[ENV_ID]
    assert spec["demonstrator"].endswith(":make_demonstrator")
    sets = spec["demonstration_sets"]
    assert [sets[k]["n_demos"] for k in ("box_2m", "box_3m", "no_box")] == [20, 20, 20]
    assert sets["box_2m"]["env_kwargs"] == {"box_position": 2.0}


def test_demonstrator_seed_option():
    env = BoxPushingEnv(no_box=True)
    a = rollout(env, BoxPushingDemonstrator(env, seed=5), seed=0)[1]
    b = rollout(env, BoxPushingDemonstrator(env, seed=5), seed=0)[1]
    c = rollout(env, BoxPushingDemonstrator(env, seed=6), seed=0)[1]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_gain_spread_varies_the_push_and_zero_leaves_episodes_unchanged():
    heavy = BoxPushingEnv(box_mass=HEAVY_BOX_MASS)
    base = rollout(heavy, BoxPushingDemonstrator(heavy, gain=2.0), seed=3, box=2.0)[1]
    same = rollout(heavy, BoxPushingDemonstrator(heavy, gain=2.0, gain_spread=0.0), seed=3, box=2.0)[1]
    np.testing.assert_array_equal(base, same)
    pushes = []
    for seed in range(4):
        obs, _, _ = rollout(heavy, BoxPushingDemonstrator(heavy, gain=2.0, gain_spread=0.5), seed=seed, box=2.0)
        pushes.append(obs[80, 9])
    assert np.ptp(pushes) > 2.0      # demonstrations push with different strengths


def test_pressing_mode_pushes_with_its_profile_and_forces_follow_the_torques():
    """The heavy-box demonstrator of TASKS (Sec. 3.4.3): slow approach, then press with ``f(t)``.

    Seeds 0-5, box at 2 m, 1000 kg, ``gain=10``.  The fingertip touches the box before 0.45 s
    (measured 0.40-0.42 s); from 0.05 s after contact the measured push ``-F_x`` follows the
    episode's profile with a median error below 2.5 N (measured 1.09-1.49 N; the torque noise of
    1 N m is part of it); the impact peak is less than half of the one when the approach runs
    at the push reference's speed (``approach_time=None``); across the six episodes the force at
    0.8 s correlates with the first three torques by <= -0.7 (measured -0.96 to -0.98); with
    ``approach_time=None`` the episode is the tracking pusher's, step for step, until contact.
    """
    heavy = BoxPushingEnv(box_mass=HEAVY_BOX_MASS)
    forces, torques = [], []
    for seed in range(6):
        demo = BoxPushingDemonstrator(heavy, gain=10.0, push_force=15.0)
        obs, actions, infos = rollout(heavy, demo, seed=seed, box=2.0)
        t_contact = demo._contact[0]
        assert t_contact < 0.45
        steps = np.arange(int(round((t_contact + 0.05) / heavy.dt)), heavy.horizon + 1)
        profile = np.array([demo.push_profile(k * heavy.dt) for k in steps])
        assert np.median(np.abs(-obs[steps, 9] - profile)) < 2.5
        assert abs(infos[-1]["box_displacement"]) < 1e-3
        fast_demo = BoxPushingDemonstrator(heavy, gain=10.0, push_force=15.0, approach_time=None)
        fast = rollout(heavy, fast_demo, seed=seed, box=2.0)
        tracking = rollout(heavy, BoxPushingDemonstrator(heavy, gain=10.0), seed=seed, box=2.0)[1]
        n_before = int(round(fast_demo._contact[0] / heavy.dt))      # the profile is drawn at contact
        np.testing.assert_array_equal(fast[1][:n_before], tracking[:n_before])
        assert (-obs[:, 9]).max() < 0.5 * (-fast[0][:, 9]).max()
        forces.append(obs[80, 9])
        torques.append(actions[80])
    torques = np.array(torques)
    for j in range(3):
        assert np.corrcoef(forces, torques[:, j])[0, 1] <= -0.7
    with pytest.raises(ValueError, match="push_force"):
        BoxPushingDemonstrator(heavy).push_profile(0.7)
    no_box = BoxPushingEnv(no_box=True)
    with pytest.raises(ValueError, match="approach_time"):
        rollout(no_box, BoxPushingDemonstrator(no_box, push_force=15.0), seed=0)


# ------------------------------------------------------------------ robustness and errors
@pytest.mark.parametrize("kwargs", [{"gain": True}, {"gain": "2.5"}, {"torque_noise_std": [1.0, "2", 1.0, 1.0]},
                                    {"height_noise_std": np.array(True)}, {"torque_noise_std": [1.0, 2.0]}])
def test_demonstrator_settings_are_real_numbers(kwargs):
    """``gain=True`` ran as a gain of 1 and ``gain="2.5"`` as 2.5 (both demonstrators of this folder)."""
    from promp_gym.tasks.box_pushing.demonstrator import QuadLinkViaPointDemonstrator

    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=f"{name} must be a number or"):
        BoxPushingDemonstrator(BoxPushingEnv(), **kwargs)
    if name != "height_noise_std":
        with pytest.raises(ValueError, match=f"{name} must be a number or"):
            QuadLinkViaPointDemonstrator(gym.make("promp_gym/QuadLinkViaPoint-v1").unwrapped, **kwargs)


def test_non_finite_action_ends_the_episode_without_raising():
    env = BoxPushingEnv()
    env.reset(seed=0)
    obs, reward, term, trunc, info = env.step(np.array([np.nan, 0.0, 0.0, 0.0]))
    assert term and info["sim_unstable"] and np.all(np.isfinite(obs)) and np.isfinite(reward)
    assert reward == -1e6            # the documented reward of the step that blew up
    assert info["is_success"] is False
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3))
    # four entries in another shape ran as a normal step; None said "got shape ()"
    with pytest.raises(ValueError, match=r"action must have shape \(4,\) \(joint torques in N m\), got shape \(2, 2\)"):
        env.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="got None"):
        env.step(None)


@pytest.mark.parametrize("kwargs, name", [
    ({"box_mass": 0.0}, "box_mass"), ({"box_mass": "heavy"}, "box_mass"), ({"box_friction": -0.1}, "box_friction"),
    ({"no_box": "yes"}, "no_box"), ({"box_position": 1.0}, "box_position"), ({"box_position": 9.0}, "box_position"),
    ({"box_position_range": (3.0, 2.0)}, "box_position_range"), ({"box_position_range": 2.0}, "box_position_range"),
    ({"box_tolerance": 0.0}, "box_tolerance"), ({"path_tolerance": -1.0}, "path_tolerance"),
    ({"reset_noise_scale": -0.1}, "reset_noise_scale"), ({"contact_solref": (0.04,)}, "contact_solref"),
    ({"contact_solimp": (0.99, 0.9, 0.001)}, "contact_solimp"), ({"render_mode": "human"}, "render_mode"),
    ({"width": 0}, "width"), ({"box_weight": -1.0}, "box_weight"), ({"box_weight": "1e5"}, "box_weight"),
    ({"path_weight": -1.0}, "path_weight"), ({"box_position": 3.5 + 1e-6}, "box_position"),
    ({"box_position": 2.0, "no_box": True}, "box_position=2.0 and no_box=True contradict"),
])
def test_bad_env_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BoxPushingEnv(**kwargs)


def test_box_and_path_weights_scale_only_the_final_terms_of_the_reward():
    """The same episode (seed, actions) with the default weights (box 10, path 0) and with 1e5 and 3e4:
    the rewards differ only on the final step, by (1e5 - 10) (x_box - x*)^2 + 3e4 (e_path^2 + e_end^2)."""
    rewards, infos = {}, {}
    for w in (10.0, 1e5):
        env = BoxPushingEnv(box_weight=w, path_weight=0.0 if w == 10.0 else 3e4, box_position=2.5)
        env.reset(seed=4)
        rs, done, t = [], False, 0
        while not done:
            _, r, term, trunc, info = env.step(np.array([30.0, -10.0, 5.0, 0.0]) * np.sin(0.05 * t))
            rs.append(r)
            t += 1
            done = term or trunc
        rewards[w], infos[w] = np.array(rs), info
    assert infos[10.0]["box_error"] == infos[1e5]["box_error"] and abs(infos[10.0]["box_error"]) > 0
    diff = rewards[10.0] - rewards[1e5]
    np.testing.assert_array_equal(diff[:-1], 0.0)
    path = infos[10.0]["max_path_error"] ** 2 + infos[10.0]["ee_end_error"] ** 2
    assert path > 0 and diff[-1] == pytest.approx((1e5 - 10.0) * infos[10.0]["box_error"] ** 2 + 3e4 * path, rel=1e-9)


def test_bad_reset_options_name_the_option():
    env = BoxPushingEnv()
    with pytest.raises(ValueError, match="box_position"):
        env.reset(seed=0, options={"box_position": 0.5})
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(seed=0, options={"box_pos": 2.0})
    with pytest.raises(ValueError, match="made with no_box=True"):
        BoxPushingEnv(no_box=True).reset(seed=0, options={"box_position": 2.0})


def test_the_documented_limits_of_the_box_position_are_accepted():
    """BOX_POSITION_LIMITS = [1.65, 3.5] m as the docstring prints them; the upper limit is the target,
    which floating point puts at 3.4999999999999996."""
    for x in (1.65, 3.5):
        env = BoxPushingEnv(box_position=x)
        env.reset(seed=0)
        env.reset(seed=0, options={"box_position": x})
    BoxPushingEnv(box_position_range=(2.0, 3.5))


@pytest.mark.parametrize("kwargs, name", [
    ({"gain": 0.0}, "gain"), ({"torque_noise_std": -1.0}, "torque_noise_std"),
    ({"torque_noise_std": [1.0, 2.0]}, "torque_noise_std"), ({"timing_noise_std": np.nan}, "timing_noise_std"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"gain_spread": -0.1}, "gain_spread"),
    ({"push_force": -1.0}, "push_force"), ({"force_variation_time": 0.0}, "force_variation_time"),
    ({"contact_threshold": 0.0}, "contact_threshold"), ({"force_level_spread": np.inf}, "force_level_spread"),
    ({"approach_time": 0.0}, "approach_time"), ({"approach_overshoot": -0.01}, "approach_overshoot"),
])
def test_bad_demonstrator_arguments_name_the_argument(kwargs, name):
    env = BoxPushingEnv()
    with pytest.raises(ValueError, match=name):
        BoxPushingDemonstrator(env, **kwargs)


# ------------------------------------------------------------------ reference push and path
def test_ee_reference_velocity_and_acceleration_are_the_derivatives_of_its_path():
    """``ee_reference``'s second and third outputs are the time derivatives of its first: central
    differences (h = 1e-5 s) inside the movement agree to 1e-5 relative; outside it the path rests."""
    from promp_gym.tasks.box_pushing.env import EE_FINAL_X, EE_START, MOVE_TIME, PUSH_HEIGHT, ee_reference

    t, h = np.linspace(0.05, MOVE_TIME - 0.05, 31), 1e-5
    p, v, a = ee_reference(t)
    np.testing.assert_allclose(v, (ee_reference(t + h)[0] - ee_reference(t - h)[0]) / (2 * h), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a, (ee_reference(t + h)[1] - ee_reference(t - h)[1]) / (2 * h), rtol=1e-5, atol=1e-5)
    p, v, a = ee_reference(np.array([-0.1, 0.0, MOVE_TIME, MOVE_TIME + 0.3]))
    np.testing.assert_allclose(p[:, :2], [EE_START, EE_START, (EE_FINAL_X, PUSH_HEIGHT), (EE_FINAL_X, PUSH_HEIGHT)])
    np.testing.assert_array_equal(np.r_[v.ravel(), a.ravel()], 0.0)


def test_distance_to_path_is_the_distance_to_the_push_segment():
    """The path test's distance: to the segment from (1.4, -1.35) to (3.3, -1.35), so points before its
    start or beyond its end are measured to that end."""
    z = -1.35
    points = np.array([[2.0, z + 0.03], [1.0, z], [3.5, z + 0.1], [1.4, z - 0.02], [3.3, z]])
    np.testing.assert_allclose(BoxPushingEnv.distance_to_path(points), [0.03, 0.4, np.hypot(0.2, 0.1), 0.02, 0.0],
                               atol=1e-12)


def test_tracking_error_is_the_distance_to_the_reference_point_of_the_same_time():
    """After step t, ``info["tracking_error"]`` is |p_ee - p_ref(t dt)| for that step's end-effector and the
    reference at the same time (demonstrator episode without a box, seed 0, all 200 steps, 1e-12), and the
    final info's ``max_tracking_error`` is the largest of them."""
    from promp_gym.tasks.box_pushing.env import ee_reference

    env = BoxPushingEnv(no_box=True)
    infos = rollout(env, BoxPushingDemonstrator(env), seed=0)[2][1:]
    ref = ee_reference(np.arange(1, env.horizon + 1) * env.dt)[0][:, :2]
    got = np.array([info["tracking_error"] for info in infos])
    np.testing.assert_allclose(got, np.linalg.norm([i["ee_position"] for i in infos] - ref, axis=1), atol=1e-12)
    assert infos[-1]["max_tracking_error"] == got.max() > 0.0


# ------------------------------------------------------------------ demonstrator's reference noise
def test_timing_noise_scales_the_reference_velocity_consistently():
    """With timing noise only (std 0.05, demonstrator seed 1: a movement 4 % slower) the joint reference's
    velocity and acceleration are the derivatives of its positions: central differences (h = 20 ms) agree
    within 0.005 rad/s and 0.05 rad/s^2 from 0.1 to 1.4 s (measured 0.001 and 0.008; the 5-ms grid's
    interpolation), against peaks of 1.8 rad/s and 4.6 rad/s^2."""
    env = BoxPushingEnv(no_box=True)
    obs, _ = env.reset(seed=0)
    demo = BoxPushingDemonstrator(env, timing_noise_std=0.05, length_noise_std=0.0, height_noise_std=0.0, seed=1)
    demo.act(obs, 0)
    h = 0.02
    for t in np.arange(0.1, 1.45, 0.05):
        (q_p, qd_p, _), (q_m, qd_m, _) = demo.reference(t + h), demo.reference(t - h)
        _, qd, qdd = demo.reference(t)
        np.testing.assert_allclose(qd, (q_p - q_m) / (2 * h), atol=0.005)
        np.testing.assert_allclose(qdd, (qd_p - qd_m) / (2 * h), atol=0.05)


def test_reference_noise_moves_the_push_height_and_the_push_end():
    """Height and length noise per demonstration: at 1.8 s (the reference at rest at the push's end),
    400 episodes' reference end-effectors (demonstrator seed 3, height std 0.01 m, length std 0.02 m, no
    timing noise) have z - PUSH_HEIGHT ~ N(0, 0.01^2) and x - EE_FINAL_X ~ N(0, 0.02^2): means 0 within
    4 standard errors, stds within 15 % (about 4 standard errors); the last link stays horizontal (1e-9)."""
    from promp_gym.robots import forward_kinematics
    from promp_gym.tasks.box_pushing.env import EE_FINAL_X, PUSH_HEIGHT

    env = BoxPushingEnv(no_box=True)
    obs, _ = env.reset(seed=0)
    demo = BoxPushingDemonstrator(env, timing_noise_std=0.0, height_noise_std=0.01, length_noise_std=0.02, seed=3)
    ends = []
    for _ in range(400):
        demo.act(obs, 0)                     # step 0 starts a new episode
        ends.append(forward_kinematics(demo.reference(1.8)[0]))
    offsets = np.array(ends) - (EE_FINAL_X, PUSH_HEIGHT, 0.0)
    std = np.array([0.02, 0.01])
    assert np.all(np.abs(offsets[:, :2].mean(axis=0)) < 4 * std / np.sqrt(len(ends)))
    np.testing.assert_allclose(offsets[:, :2].std(axis=0, ddof=1), std, rtol=0.15)
    np.testing.assert_allclose(offsets[:, 2], 0.0, atol=1e-9)
