"""Tests of promp_gym/Hockey-v0 (thesis Sec. 2.5.5, Fig. 2.12) and its scripted-strike demonstrator."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from _env_checks import assert_passes_env_checker  # noqa: E402
import promp_gym  # noqa: E402,F401
from promp_gym.demonstrations import collect_demonstration_sets  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402
from promp_gym.tasks.hockey.demonstrator import HockeyDemonstrator  # noqa: E402
from promp_gym.tasks.hockey.env import HockeyEnv, start_posture  # noqa: E402

ENV_ID = "promp_gym/Hockey-v0"


def _run(env, policy, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    rewards, infos = [], []
    for t in range(env.unwrapped.horizon):
        obs, r, term, trunc, info = env.step(policy(obs, t))
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return obs, rewards, infos


@pytest.fixture(scope="module")
def env():
    e = HockeyEnv()
    yield e
    e.close()


# ------------------------------------------------------------------ API conformance
def test_passes_gymnasium_env_checker():
    env = gym.make(ENV_ID, movement_duration=0.05)
    assert_passes_env_checker(env)
    env.close()


def test_passes_sb3_env_checker():
    """SB3's checker: only its advice on float64 and unbounded / unnormalised boxes (a design choice) may warn."""
    import warnings

    from stable_baselines3.common.env_checker import check_env

    accepted = ("float64", "symmetric and normalized", "unbounded", "infinity", "-inf")
    env = HockeyEnv(movement_duration=0.05)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in accepted)]
    assert not other, other
    env.close()


def test_spaces_timing_and_model(env):
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert env.observation_space["observation"].shape == (19,)
    assert env.action_space.shape == (7,) and env.action_space.dtype == np.float64
    assert env.dt == pytest.approx(0.001) and env.horizon == 1000 and env.n_dof == 7
    assert env.model.nu == 7 and env.model.nq == 11          # arm 7 + puck x, y, z, yaw
    assert int(env.model.opt.cone) == int(__import__("mujoco").mjtCone.mjCONE_ELLIPTIC)
    assert env.model.body("puck").mass[0] == pytest.approx(0.17)
    obs, info = env.reset(seed=3)
    assert obs["observation"][18] == 0.0 and not info["final"]
    np.testing.assert_allclose(obs["observation"][:7], start_posture(), atol=0.005 + 1e-12)
    np.testing.assert_allclose(obs["observation"][14:16], (0.70, 0.0))
    assert -20 <= obs["desired_goal"][0] <= 20 and 1.0 <= obs["desired_goal"][1] <= 2.0
    obs2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["observation"], obs2["observation"])
    np.testing.assert_array_equal(obs["desired_goal"], obs2["desired_goal"])
    obs3, _ = env.reset(seed=4, options={"goal": (5.0, 1.2)})
    np.testing.assert_array_equal(obs3["desired_goal"], (5.0, 1.2))


def test_renders_rgb_array_headless():
    env = HockeyEnv(render_mode="rgb_array", width=96, height=64, movement_duration=0.01)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8 and frame.std() > 1.0
    env.close()


# ------------------------------------------------------------------ physics
@pytest.mark.parametrize("speed, distance", [(2.0, 1.0), (4.0, 3.0)])
def test_struck_puck_stops_at_the_expected_distance(speed, distance):
    """A puck set sliding at 2 (4) m/s, 30 degrees left, rests 1.0 (3.0) m away (measured 1.008, 3.021 m).

    Tolerance 0.05 m; the same distance in every direction (elliptic cone): angle within 0.01 degrees.
    """
    env = HockeyEnv(movement_duration=0.01)
    env.reset(seed=0)
    a = np.radians(30.0)
    adr = env.model.joint("puck_x").dofadr[0]
    env.data.qvel[adr:adr + 2] = speed * np.cos(a), speed * np.sin(a)
    hold = np.zeros(7)
    for t in range(env.horizon):
        obs, r, term, _, info = env.step(hold)
    assert term and info["puck_at_rest"]
    assert info["rest_distance"] == pytest.approx(distance, abs=0.05)
    assert info["rest_angle"] == pytest.approx(30.0, abs=0.01)
    env.close()


def test_zero_action_holds_the_arm_and_misses_the_puck(env):
    obs, rewards, infos = _run(env, lambda o, t: np.zeros(7), seed=1)
    final = infos[-1]
    assert final["final"] and final["puck_at_rest"] and not final["hit"] and not final["is_success"]
    np.testing.assert_allclose(obs["observation"][:7], start_posture(), atol=0.01)
    assert final["n_torque_clipped"] == 0 and all(r == 0.0 for r in rewards[:-1])
    assert not any(info["action_clipped"] for info in infos)


def test_an_acceleration_beyond_the_limit_is_clipped_and_said(env):
    """The commanded joint accelerations are clipped to +-acceleration_limit (documented); the step's
    ``action_clipped`` says when that happened (it was silent), as ``torque_clipped`` does for the motors."""
    env.reset(seed=0)
    a = np.zeros(7)
    a[0] = 2 * env.acceleration_limit
    assert env.step(a)[4]["action_clipped"] is True
    a[0] = env.acceleration_limit
    assert env.step(a)[4]["action_clipped"] is False


def test_a_puck_short_of_its_goal_distance_fails(env):
    """The distance test bounds ``|rest - goal|``: an unhit puck (distance 0, angle 0) against the goal
    (0 deg, 1 m) is 1 m short and fails, although its angle error is 0."""
    _, _, infos = _run(env, lambda o, t: np.zeros(7), seed=0, options={"goal": (0.0, 1.0)})
    final = infos[-1]
    assert final["distance_error"] == pytest.approx(-1.0, abs=0.01) and abs(final["angle_error"]) < 3.0
    assert not final["is_success"]


def test_the_arm_holds_still_while_the_puck_settles(env):
    """After the stroke the reference velocity is zeroed while the puck slides on: the arm ends at rest
    (a reference still moving would keep pulling it along)."""
    demo = HockeyDemonstrator(env, seed=0)
    _run(env, demo.act, seed=2)
    assert np.all(env.reference_state()[7:] == 0.0)
    assert np.linalg.norm(env.data.qvel[:7]) < 1e-2


def test_reset_noise_is_uniform_in_its_scale_and_seeded():
    """Each reset puts the arm at the address posture plus noise in ``[-reset_noise_scale,
    reset_noise_scale]`` per joint, drawn from the reset seed; scale 0 is the posture itself."""
    env = HockeyEnv()
    q = [env.reset(seed=s)[0]["observation"][:7] for s in (0, 1, 0)]
    np.testing.assert_array_equal(q[0], q[2])
    assert np.abs(q[0] - q[1]).max() > 1e-4
    for qs in q:
        assert 0 < np.abs(qs - start_posture()).max() <= 0.005 + 1e-12
    still = HockeyEnv(reset_noise_scale=0.0)
    np.testing.assert_allclose(still.reset(seed=3)[0]["observation"][:7], start_posture(), rtol=0, atol=1e-12)
    env.close()
    still.close()


def test_non_finite_action_ends_the_episode_without_raising(env):
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.full(7, np.nan))
    assert term and info["sim_unstable"] and not info["is_success"]
    assert all(np.all(np.isfinite(v)) for v in obs.values())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7))


# ------------------------------------------------------------------ reward
def test_compute_reward_is_vectorised_and_matches_the_step(env):
    demo = HockeyDemonstrator(env, seed=0)
    obs, rewards, infos = _run(env, demo.act, seed=2)
    final = infos[-1]
    assert rewards[-1] == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], final)
    expected = -((final["angle_error"] / 3.0) ** 2 + (final["distance_error"] / 0.1) ** 2)
    assert rewards[-1] == pytest.approx(expected, rel=1e-12)
    rng = np.random.default_rng(0)
    ach = rng.uniform([-30, 0], [30, 3], (4, 5, 2))
    des = rng.uniform([-30, 0], [30, 3], (4, 5, 2))
    batch = env.compute_reward(ach, des, None)
    assert batch.shape == (4, 5)
    loop = [[env.compute_reward(ach[i, j], des[i, j], {"final": True}) for j in range(5)] for i in range(4)]
    np.testing.assert_allclose(batch, loop, rtol=1e-12)
    # one info per goal, as SB3's HER passes them; non-final steps earn 0
    flags = [{"final": bool(k % 2)} for k in range(5)]
    np.testing.assert_allclose(env.compute_reward(ach[0], des[0], flags), batch[0] * [0, 1, 0, 1, 0])
    # a vector env's info, a dict of per-env arrays, reads the same
    vector_info = {"final": np.array([bool(k % 2) for k in range(5)]), "_final": np.ones(5, dtype=bool)}
    np.testing.assert_allclose(env.compute_reward(ach[0], des[0], vector_info), batch[0] * [0, 1, 0, 1, 0])
    with pytest.raises(ValueError, match=r"info\['final'\] must be one flag or one per goal \(5\), got 3"):
        env.compute_reward(ach[0], des[0], {"final": np.ones(3, dtype=bool)})
    # the angle difference wraps: 179 vs -179 degrees is 2 degrees apart
    assert env.compute_reward([179.0, 1.0], [-179.0, 1.0], None) == pytest.approx(-(2 / 3) ** 2)
    assert np.array_equal(env.compute_terminated(ach[0], des[0], flags), [False, True, False, True, False])
    with pytest.raises(ValueError, match="achieved_goal"):
        env.compute_reward(np.zeros(3), np.zeros(2), None)
    # a non-final step earns 0 even for a goal that is not yet defined (NaN); infos must be dicts
    assert env.compute_reward([[np.nan, 1.0]], [[0.0, 1.5]], [{"final": False}]).tolist() == [0.0]
    with pytest.raises(ValueError, match="one dict per goal"):
        env.compute_reward(ach[0], des[0], ["final"] * 5)
    # SB3's HerReplayBuffer passes empty dicts unless copy_info_dict=True: every reward read 0 (the
    # final step's -247.6 in a probe's SAC+HER run); an info that does not say which step it was is refused
    for infos in ({}, [{}] * 5, flags[:4] + [{"is_success": True}]):
        with pytest.raises(ValueError, match=r"info has no 'final' flag.*copy_info_dict=True"):
            env.compute_reward(ach[0], des[0], infos)


# ------------------------------------------------------------------ arguments
@pytest.mark.parametrize("kwargs, name", [
    ({"angle_tolerance": 0.0}, "angle_tolerance"), ({"distance_tolerance": -1.0}, "distance_tolerance"),
    ({"goal_angle_range": (10.0, -10.0)}, "goal_angle_range"), ({"goal_angle_range": (-100.0, 0.0)}, "goal_angle_range"),
    ({"goal_distance_range": (0.0, 1.0)}, "goal_distance_range"), ({"goal": (0.0, -1.0)}, "goal"),
    ({"movement_duration": 0.0105}, "movement_duration"), ({"timestep": 0.01}, "timestep"),
    ({"puck_position": (2.0, 0.0)}, "puck_position"), ({"puck_mass": 0.0}, "puck_mass"),
    ({"kp": -1.0}, "kp"), ({"render_mode": "human"}, "render_mode"), ({"width": 0}, "width"),
    ({"max_settle_time": "long"}, "max_settle_time"),
])
def test_bad_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        HockeyEnv(**kwargs)


def test_bad_step_and_reset_input(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(6))
    # another shape with seven entries ran as a normal step (reshape); None said "got shape ()"
    with pytest.raises(ValueError, match=r"action must have shape \(7,\) \(joint accelerations in rad/s\^2\), got shape \(7, 1\)"):
        env.step(np.zeros((7, 1)))
    with pytest.raises(ValueError, match="action must be an array of shape \\(7,\\) .*got None"):
        env.step(None)
    with pytest.raises(ValueError, match="goal"):
        env.reset(seed=0, options={"goal": (0.0,)})
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"puck": 1})
    # cast or reshaped before: (True, 1.5) aimed at 1 degree; a (7, 2) reference interleaved q and qd;
    # info {"final": "no"} was scored as final
    with pytest.raises(ValueError, match=r"options\['goal'\] must be \(angle in degrees"):
        env.reset(seed=0, options={"goal": (True, 1.5)})
    env.reset(seed=0)
    y = np.arange(14.0)
    with pytest.raises(ValueError, match=r"y must be 14 numbers \[q, qd\] \(shape \(14,\)\), got \(7, 2\)"):
        env.set_reference_state(np.c_[y[:7], y[7:]])
    env.set_reference_state(y)
    np.testing.assert_array_equal(env.reference_state(), y)
    for final in ("no", 1, [1, 0]):
        with pytest.raises(ValueError, match=r"info\['final'\] must be a bool or one bool per goal"):
            env.compute_reward(np.array([[5.0, 1.0], [0.0, 1.5]]), np.array([[0.0, 1.5], [0.0, 1.5]]), {"final": final})
    with pytest.raises(ValueError, match="each info's 'final' must be a bool"):
        env.compute_reward(np.array([[5.0, 1.0]]), np.array([[0.0, 1.5]]), [{"final": "no"}])


# ------------------------------------------------------------------ demonstrations
def test_demonstration_sets_show_their_spread():
    """The two sets of Sec. 2.5.5 (seeds 0-9 and 1000-1009), recorded through collect_demonstration_sets.

    Measured: distance set angles -1.2 to 1.5 degrees (std 0.83), distances 1.02-1.90 m (std 0.32);
    angle set angles -19.3 to 11.2 degrees (std 10.2), distances 1.45-1.59 m (std 0.048); all 20
    succeed (worst errors 2.0 degrees, 0.087 m).  Asserted: the varied quantity spreads well beyond
    its tolerance (distance std > 0.2 m = 2 x 0.1 m; angle std > 6 degrees = 2 x 3 degrees), the fixed
    one stays inside it (|angle| < 3 degrees, std < 1.5; distance std < 0.1 m), >= 7 of 10 succeed.
    """
    sets = collect_demonstration_sets(ENV_ID)
    assert set(sets) == {"distance", "angle"}
    for name, ds in sets.items():
        assert len(ds) == 10 and ds.n_dof == 7 and ds.dt == pytest.approx(0.001)
        assert ds.episodes[0]["observations"].shape == (1001, 23)       # observation 19 + goals 2 + 2
        assert ds.episodes[0]["actions"].shape == (1000, 7)
        assert not any(ep["infos"].get("sim_unstable", False) for ep in ds.episodes)
    ang = {k: np.array([ep["infos"]["rest_angle"] for ep in ds.episodes]) for k, ds in sets.items()}
    dist = {k: np.array([ep["infos"]["rest_distance"] for ep in ds.episodes]) for k, ds in sets.items()}
    print({k: (ang[k].std().round(2), dist[k].std().round(3), sets[k].success_rate()) for k in sets})
    assert dist["distance"].std() > 0.2 and np.abs(ang["distance"]).max() < 3.0 and ang["distance"].std() < 1.5
    assert ang["angle"].std() > 6.0 and dist["angle"].std() < 0.1
    assert sets["distance"].success_rate() >= 0.7 and sets["angle"].success_rate() >= 0.7


def test_registered_demonstrator_and_sets():
    spec = TASKS[ENV_ID]
    assert spec["demonstrator"].endswith(":make_demonstrator")
    assert {k: v["n_demos"] for k, v in spec["demonstration_sets"].items()} == {"distance": 10, "angle": 10}
    with pytest.raises(TypeError, match="env"):
        HockeyDemonstrator(gym.make("promp_gym/ViaPoint-v0").unwrapped)
    with pytest.raises(ValueError, match="speed_noise_std"):
        HockeyDemonstrator(HockeyEnv(movement_duration=0.01), speed_noise_std=-0.1)


def test_dynamics_model_predicts_the_arm(env):
    """The model-based controller's plant: q̈ = action, stepped velocity first (Euler, dt = 1 ms).

    Seed 0, a 200-step smooth random acceleration (0.2-1 rad/s^2, the blade clear of the floor and the
    puck) from the start posture: the one-step prediction
    ``y' = A_d y + B_d u`` (plus the semi-implicit dt^2 u in the positions, which the explicit
    Eq. 2.27 model omits: at most 1e-6 rad) matches the measured state to 2e-4 rad/s and 2e-6 rad
    (measured 3.1e-6 rad/s and 9.3e-7 rad; with 1-5 rad/s^2 the blade reaches the floor and the
    contact, unknown to the model, breaks the prediction by 0.04 rad/s).
    """
    dyn = env.dynamics_model()
    ad, bd, _ = dyn.discrete()
    assert dyn.velocity == "backward" and ad.shape == (14, 14) and bd.shape == (14, 7)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    amp, freq, phase = rng.uniform(0.2, 1.0, 7), rng.uniform(0.5, 2, 7), rng.uniform(0, 2 * np.pi, 7)
    y = env.state_from_observation(obs)
    worst_q, worst_qd = 0.0, 0.0
    for t in range(200):
        u = amp * np.sin(2 * np.pi * freq * t * env.dt + phase)
        pred = ad @ y + bd @ u
        obs, *_ = env.step(u)
        y = env.state_from_observation(obs)
        worst_q = max(worst_q, float(np.max(np.abs(y[:7] - pred[:7]))))
        worst_qd = max(worst_qd, float(np.max(np.abs(y[7:] - pred[7:]))))
    print(f"one-step prediction error: {worst_q:.2g} rad, {worst_qd:.2g} rad/s")
    assert worst_qd < 2e-4 and worst_q < 2e-6, (worst_q, worst_qd)


def test_reference_state_is_the_integrated_command_and_can_start_elsewhere(env):
    """``reference_state`` is what the computed-torque loop tracks (Sec. 2.5.5: second-order Euler
    integration of the commanded accelerations, velocity first); ``set_reference_state`` moves its start."""
    obs, _ = env.reset(seed=3)
    y0 = env.state_from_observation(obs)
    np.testing.assert_array_equal(env.reference_state(), y0)           # at reset: the measured state
    start = y0 + np.r_[np.full(7, 0.004), np.zeros(7)]
    env.set_reference_state(start)
    rng = np.random.default_rng(0)
    ref = start.copy()
    for _ in range(200):
        u = rng.uniform(-1, 1, 7)
        env.step(u)
        ref[7:] += u * env.dt
        ref[:7] += ref[7:] * env.dt
    np.testing.assert_allclose(env.reference_state(), ref, rtol=0, atol=1e-12)
    # the loop's PD (critically damped at 20 rad/s) pulls the arm from its reset posture onto the
    # moved reference: after 0.2 s a 4-mrad offset has decayed to (1 + 4) e^-4 = 9 % of itself
    y = env.state_from_observation(env._get_obs())
    assert np.max(np.abs(y[:7] - ref[:7])) < 0.25 * 0.004
    with pytest.raises(RuntimeError, match="set_reference_state"):
        env.set_reference_state(start)
    env.reset(seed=3)
    with pytest.raises(ValueError, match="14"):
        env.set_reference_state(np.zeros(7))
    with pytest.raises(ValueError, match="finite"):
        env.set_reference_state(np.full(14, np.nan))


def test_state_and_phase_refuse_a_flattened_observation_they_cannot_read():
    # gymnasium's FlattenObservation sorts the Dict keys (goals first), the demonstration files put the
    # joint state first; reading the first 14 entries of gymnasium's vector as [q, qdot] returned goal
    # and puck values, and a phase of 0.7 at reset
    env = gym.make("promp_gym/Hockey-v0")
    flat_env = gym.wrappers.FlattenObservation(gym.make("promp_gym/Hockey-v0"))
    obs, _ = env.reset(seed=4)
    flat, _ = flat_env.reset(seed=4)
    base = env.unwrapped
    np.testing.assert_array_equal(gym.spaces.flatten(env.observation_space, obs), flat)
    own = base.flatten_observation(obs)
    np.testing.assert_array_equal(own[:19], obs["observation"])
    for view in (obs, obs["observation"], flat[4:], own[None, :19]):
        np.testing.assert_array_equal(np.reshape(base.state_from_observation(view), -1), obs["observation"][:14])
        assert np.all(base.phase_from_observation(view) == 0.0)
    for bad in (flat, own, flat[None]):
        for read in (base.state_from_observation, base.phase_from_observation):
            with pytest.raises(ValueError, match=r"ambiguous.*obs\[\.\.\., 4:\]"):
                read(bad)
    with pytest.raises(ValueError, match="'observation' entry"):
        base.state_from_observation(flat[:-1])
