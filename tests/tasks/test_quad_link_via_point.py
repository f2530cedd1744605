"""Tests of promp_gym/QuadLinkViaPoint-v1 (thesis Sec. 3.4.4, Fig. 3.5-3.7) and its demonstrator.

Measured with the default demonstrator: 30 of 30 demonstrations (seeds 0-29) meet both
via-points, distances mean 3.1 mm and at most 9.7 mm for the 0.05 m tolerance (v1's end-effector
reading; v0's stale one gave a mean of 6 mm).
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")


import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from _env_checks import assert_passes_env_checker  # noqa: E402
import promp_gym  # noqa: E402,F401
from promp_gym.robots import forward_kinematics  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402
from promp_gym.tasks.box_pushing import (QUAD_LINK_VIA_POINTS, BoxPushingDemonstrator, BoxPushingEnv,  # noqa: E402
                                         QuadLinkViaPointDemonstrator, QuadLinkViaPointEnv, minimum_jerk_through)

ENV_ID = "promp_gym/QuadLinkViaPoint-v1"


@pytest.fixture(scope="module")
def demos():
    return promp_gym.collect_demonstrations(ENV_ID, n=30, seed=0)


def test_passes_gymnasium_env_checker():
    env = gym.make(ENV_ID)
    assert_passes_env_checker(env)
    env.close()


def test_spaces_and_timing():
    env = gym.make(ENV_ID).unwrapped
    assert env.observation_space.shape == (9,) and env.action_space.shape == (4,)
    assert env.dt == pytest.approx(0.01) and env.horizon == 100
    np.testing.assert_array_equal(env.via_steps, [30, 80])
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(env.state_from_observation(obs), obs[:8])
    assert env.sensor_dim == 0 and env.sensor_from_observation(obs[None]).shape == (1, 0)


def test_renders_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array", width=80, height=60)
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (60, 80, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()


def test_deterministic_with_seeds():
    a = promp_gym.collect_demonstrations(ENV_ID, n=2, seed=11)
    b = promp_gym.collect_demonstrations(ENV_ID, n=2, seed=11)
    for ea, eb in zip(a.episodes, b.episodes):
        np.testing.assert_array_equal(ea["observations"], eb["observations"])
        np.testing.assert_array_equal(ea["actions"], eb["actions"])
    assert not np.allclose(a.episodes[0]["actions"], a.episodes[1]["actions"])


def test_thirty_demonstrations_meet_the_via_points(demos):
    assert len(demos) == 30
    assert demos.success_rate() >= 0.9                        # measured: 30 / 30
    assert max(ep["infos"]["max_via_error"] for ep in demos.episodes) < 0.05
    distances = np.array([ep["infos"]["via_distances"] for ep in demos.episodes])   # (30, 2)
    assert distances.mean() < 0.005 and distances.max() < 0.012    # measured: 3.1 mm and 9.7 mm


def test_wide_in_joint_space_narrow_at_the_task_space_via_points(demos):
    q = np.array(demos.positions())                           # (30, 101, 4)
    ee = forward_kinematics(q)[..., :2]
    for step, target in zip((30, 80), (p for _, p in QUAD_LINK_VIA_POINTS)):
        assert np.max(np.linalg.norm(ee[:, step] - target, axis=1)) < 0.05
        assert np.all(ee[:, step].std(axis=0) < 0.01)         # task space: narrow at the via-points
        assert np.all(q[:, step].std(axis=0) > 0.1)           # joint space: wide (random postures)
    assert np.all(ee[:, 55].std(axis=0) > 2 * ee[:, 30].std(axis=0))   # wider between them (Fig. 3.5)


def test_minimum_jerk_through_knots_is_c4_and_rests_at_the_ends():
    times = [0.0, 0.3, 0.8, 1.0]
    pts = np.array([[0.0, 1.0], [1.0, -1.0], [0.5, 0.5], [2.0, 0.0]])
    f = minimum_jerk_through(times, pts)
    for t, p in zip(times, pts):
        np.testing.assert_allclose(f(t)[0], p, atol=1e-10)
    for end in (0.0, 1.0):
        np.testing.assert_allclose(f(end)[1], 0.0, atol=1e-10)
        np.testing.assert_allclose(f(end)[2], 0.0, atol=1e-8)
    h = 1e-7
    for knot in (0.3, 0.8):                                   # position, velocity, acceleration continuous
        for k in range(3):
            np.testing.assert_allclose(f(knot - h)[k], f(knot + h)[k], rtol=1e-5, atol=1e-4)
    # one segment is the classic minimum-jerk polynomial 10 s^3 - 15 s^4 + 6 s^5
    g = minimum_jerk_through([0.0, 2.0], [[0.0], [1.0]])
    s = 0.3
    assert g(0.6)[0][0] == pytest.approx(10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)


def test_registered():
    assert TASKS[ENV_ID]["demonstrator"].endswith(":make_via_point_demonstrator")
    assert TASKS[ENV_ID]["demonstration_sets"]["default"]["n_demos"] == 30


@pytest.mark.parametrize("kwargs, name", [
    ({"via_points": ((0.3, (9.0, 0.0)),)}, "reach"), ({"via_points": ((0.305, (2.0, -2.0)),)}, "multiple of dt"),
    ({"via_points": ((0.3, (2.0,)),)}, "via_points"), ({"via_points": ()}, "via_points"),
    ({"via_points": "abc"}, "via_points"), ({"tolerance": 0.0}, "tolerance"),
    ({"reset_noise_scale": -1.0}, "reset_noise_scale"), ({"render_mode": "human"}, "render_mode"),
    ({"via_weight": -1.0}, "via_weight"), ({"via_weight": "1e5"}, "via_weight"),
    ({"via_points": ((0.3, (2.0, -2.2)), (0.3, (2.6, -0.8)))}, "same time"),
])
def test_bad_env_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        QuadLinkViaPointEnv(**kwargs)


def test_via_weight_scales_only_the_via_point_terms_of_the_reward():
    """The same episode (seed, actions) with via_weight 100 (default) and 1e5: every step's reward
    differs by (1e5 - 100) |p_ee - p*|^2 at the via-point steps and not at all elsewhere."""
    rewards, infos = {}, {}
    for w in (100.0, 1e5):
        env = QuadLinkViaPointEnv(via_weight=w)
        env.reset(seed=4)
        rs, done, t = [], False, 0
        while not done:
            _, r, term, trunc, info = env.step(np.full(4, 5.0 * np.sin(0.1 * t)))
            rs.append(r)
            t += 1
            done = term or trunc
        rewards[w], infos[w] = np.array(rs), info
    np.testing.assert_array_equal(infos[100.0]["via_errors"], infos[1e5]["via_errors"])
    extra = np.zeros(len(rewards[100.0]))
    env = QuadLinkViaPointEnv()
    for step, err in zip(env.via_steps, infos[100.0]["via_errors"]):
        extra[step - 1] = (1e5 - 100.0) * float(err @ err)
    assert np.all(extra[env.via_steps - 1] > 0)
    np.testing.assert_allclose(rewards[100.0] - rewards[1e5], extra, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kwargs, name", [
    ({"gain": -1.0}, "gain"), ({"posture_noise_std": -0.1}, "posture_noise_std"),
    ({"end_position": (1.0, 2.0, 3.0)}, "end_position"), ({"torque_noise_std": np.inf}, "torque_noise_std"),
    ({"seed": "a"}, "seed"),
])
def test_bad_demonstrator_arguments_name_the_argument(kwargs, name):
    env = QuadLinkViaPointEnv()
    with pytest.raises(ValueError, match=name):
        QuadLinkViaPointDemonstrator(env, **kwargs)


def test_non_finite_action_ends_the_episode_without_raising():
    env = QuadLinkViaPointEnv()
    env.reset(seed=0)
    obs, reward, term, _, info = env.step(np.full(4, np.inf))
    assert term and info["sim_unstable"] and not info["is_success"] and np.all(np.isfinite(obs))


def test_ee_positions_is_the_models_end_effector_site():
    """``ee_positions`` (the figures' task-space row) is where MuJoCo puts the site ``ee`` for those joint
    angles, for a batch of random postures."""
    import mujoco

    env = QuadLinkViaPointEnv()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.5, 1.5, (5, 4))
    got = env.ee_positions(np.hstack([q, np.zeros((5, 4))]))
    data = mujoco.MjData(env.model)
    for qi, g in zip(q, got):
        data.qpos[:4] = qi
        mujoco.mj_kinematics(env.model, data)
        np.testing.assert_allclose(g, data.site_xpos[env.model.site("ee").id][[0, 2]], atol=1e-9)
    assert env.ee_positions(np.zeros((2, 3, 8))).shape == (2, 3, 2)
    with pytest.raises(ValueError, match="states"):
        env.ee_positions(np.zeros(3))


@pytest.mark.parametrize("env_id", [ENV_ID, "promp_gym/BoxPushing-v1"])
def test_info_end_effector_is_where_the_observed_joint_angles_put_it(env_id):
    """v1: after every step, ``info["ee_position"]`` (the position the via-point errors, the box
    path and the rewards use) is the forward kinematics of the observed joint angles.  v0 read
    ``site_xpos``, which ``mj_step`` computes before integrating: one 2-ms substep stale, several mm
    at these speeds (the demonstrator's episode below moves the tip up to 5 m/s)."""
    env = gym.make(env_id)
    base = env.unwrapped
    from promp_gym.demonstrations import make_demonstrator

    demo = make_demonstrator(env_id, base)
    obs, _ = env.reset(seed=3)
    stale, t, done = [], 0, False
    while not done:
        obs, _, term, trunc, info = env.step(demo.act(obs, t))
        t, done = t + 1, term or trunc
        np.testing.assert_allclose(info["ee_position"], base.ee_positions(obs)[:2], atol=1e-9)
        stale.append(np.linalg.norm(base.data.site_xpos[base.model.site("ee").id][[0, 2]] - info["ee_position"]))
    assert max(stale) > 1e-3        # the check above would catch the v0 reading


def _demonstrated_actions(seed):
    """Actions of one default demonstrator episode on the default env (reset seed ``seed``)."""
    env = QuadLinkViaPointEnv()
    demo = QuadLinkViaPointDemonstrator(env)
    obs, _ = env.reset(seed=seed)
    actions, done, t = [], False, 0
    while not done:
        actions.append(demo.act(obs, t))
        obs, _, done, _, info = env.step(actions[-1])
        t += 1
    return actions, info


def test_success_needs_every_via_point():
    """The demonstrator's episode (seed 0, distances 3 mm and 1 mm) replayed action for action on envs whose
    first or second via-point is moved 0.1 m up: the moved one is missed by 0.1 m and the episode fails,
    whichever of the two it is."""
    actions, info = _demonstrated_actions(0)
    assert info["is_success"] and info["max_via_error"] < 0.01
    (t1, p1), (t2, p2) = QUAD_LINK_VIA_POINTS
    for moved in (((t1, (p1[0], p1[1] + 0.1)), (t2, p2)), ((t1, p1), (t2, (p2[0], p2[1] + 0.1)))):
        env = QuadLinkViaPointEnv(via_points=moved)
        env.reset(seed=0)
        for a in actions:
            *_, info = env.step(a)
        assert info["max_via_error"] == pytest.approx(0.1, abs=0.01)
        assert not info["is_success"]


def test_via_points_in_any_order_are_met_in_time_order():
    """Via-points given latest first are sorted by time: the env is the default one (steps 30 and 80, the
    same targets) and the demonstrator meets both (seed 0)."""
    env = QuadLinkViaPointEnv(via_points=QUAD_LINK_VIA_POINTS[::-1])
    np.testing.assert_array_equal(env.via_steps, [30, 80])
    np.testing.assert_array_equal(env.via_targets, [p for _, p in QUAD_LINK_VIA_POINTS])
    demo = QuadLinkViaPointDemonstrator(env)
    obs, _ = env.reset(seed=0)
    for t in range(env.horizon):
        obs, _, _, _, info = env.step(demo.act(obs, t))
    assert info["is_success"]


def test_reset_noise_is_uniform_within_the_scale():
    """1000 resets (seeds 0-999) with ``reset_noise_scale`` 0.05: the joint offsets from ``QUAD_LINK_START``
    lie in [-0.05, 0.05], have mean 0 within 4 standard errors (0.0037 rad) and the uniform's std
    0.05 / sqrt(3) within 6 % (about 4 standard errors); velocities are zero.  Scale 0 starts exactly there."""
    from promp_gym.tasks.box_pushing.via_point_env import QUAD_LINK_START

    c, n = 0.05, 1000
    env = QuadLinkViaPointEnv(reset_noise_scale=c)
    obs = np.array([env.reset(seed=s)[0] for s in range(n)])
    offsets = obs[:, :4] - QUAD_LINK_START
    assert np.all(np.abs(offsets) <= c) and np.all(obs[:, 4:8] == 0.0)
    sd = c / np.sqrt(3.0)
    assert np.all(np.abs(offsets.mean(axis=0)) < 4 * sd / np.sqrt(n))
    np.testing.assert_allclose(offsets.std(axis=0), sd, rtol=0.06)
    quiet = QuadLinkViaPointEnv(reset_noise_scale=0.0)
    np.testing.assert_array_equal(quiet.reset(seed=3)[0][:4], QUAD_LINK_START)


def test_effort_cost_counts_the_clipped_torque():
    """A command ten times the torque limits is clipped before it is applied and before it is charged:
    the first step's reward (no via-point) is -1e-4 ||limits||^2, the applied joint torques are the limits."""
    env = QuadLinkViaPointEnv()
    env.reset(seed=0)
    limits = env.action_space.high
    _, reward, _, _, info = env.step(-10.0 * limits)
    assert reward == pytest.approx(-1e-4 * float(limits @ limits), rel=1e-12)
    np.testing.assert_allclose(env.data.qfrc_actuator, -limits)
    assert info["action_clipped"] is True
    assert env.step(0.5 * limits)[4]["action_clipped"] is False


@pytest.mark.parametrize("make_env, demo_cls", [(QuadLinkViaPointEnv, QuadLinkViaPointDemonstrator),
                                                (lambda: BoxPushingEnv(no_box=True), BoxPushingDemonstrator)])
def test_demonstrator_torque_noise_has_the_given_std_per_joint(make_env, demo_cls):
    """Both quad-link demonstrators command the computed-torque law plus N(0, torque_noise_std^2) per joint:
    1000 commands for one observation at step 1 (reset seed 0, demonstrator seed 7) minus the noise-free
    command of the same episode (same seed, ``torque_noise_std=0``) have mean 0 within 4 standard errors
    and the stds (1, 2, 3, 4) N m within 10 % (about 4.5 standard errors)."""
    env, std, n = make_env(), np.array([1.0, 2.0, 3.0, 4.0]), 1000
    obs, _ = env.reset(seed=0)
    quiet, noisy = demo_cls(env, torque_noise_std=0.0, seed=7), demo_cls(env, torque_noise_std=std, seed=7)
    quiet.act(obs, 0)
    noisy.act(obs, 0)
    eps = np.array([noisy.act(obs, 1) for _ in range(n)]) - quiet.act(obs, 1)
    assert np.all(np.abs(eps.mean(axis=0)) < 4 * std / np.sqrt(n))
    np.testing.assert_allclose(eps.std(axis=0, ddof=1), std, rtol=0.10)


def test_without_posture_noise_every_demonstration_has_the_same_joint_path():
    """``posture_noise_std=0`` on an env without reset noise: two episodes (reset seeds 0 and 1,
    demonstrator seeds 0 and 1) have the same joint reference at 0.3, 0.55, 0.8 and 1.0 s (1e-12)."""
    env = QuadLinkViaPointEnv(reset_noise_scale=0.0)
    paths = []
    for seed in (0, 1):
        demo = QuadLinkViaPointDemonstrator(env, posture_noise_std=0.0, seed=seed)
        obs, _ = env.reset(seed=seed)
        demo.act(obs, 0)
        paths.append([demo.reference(t)[0] for t in (0.3, 0.55, 0.8, 1.0)])
    np.testing.assert_allclose(paths[0], paths[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("end", [None, (2.0, -1.0)])
def test_demonstration_comes_to_rest_at_its_end_position(end):
    """After the last via-point the reference moves on to ``end_position`` (default ``QUAD_LINK_END``) and
    rests there at the end of the episode: at 1.0 s the end-effector of the joint reference is there (1e-9)
    with zero joint velocity and acceleration (1e-9)."""
    from promp_gym.tasks.box_pushing.via_point_env import QUAD_LINK_END

    env = QuadLinkViaPointEnv()
    demo = QuadLinkViaPointDemonstrator(env, end_position=end)
    obs, _ = env.reset(seed=1)
    demo.act(obs, 0)
    q, qd, qdd = demo.reference(env.duration)
    np.testing.assert_allclose(forward_kinematics(q)[:2], QUAD_LINK_END if end is None else end, atol=1e-9)
    np.testing.assert_allclose(np.r_[qd, qdd], 0.0, atol=1e-9)
