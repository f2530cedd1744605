"""ProMPPolicy: SB3 protocol, batching, save/load and its errors (issue 2, points 4 and 6)."""
import json
import os
import shutil

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import promp_gym
from promp_gym.policy import ProMPPolicy

ENV_ID = "promp_gym/ViaPoint-v0"
SHIPPED = os.path.join(os.path.dirname(__file__), os.pardir, "policies", "ViaPoint-v0.npz")


@pytest.fixture(scope="module")
def promp():
    demos = promp_gym.collect_demonstrations(ENV_ID, n=40, seed=3)
    return promp_gym.ProMP.fit(demos, n_basis=20, width_factor=2.0)


@pytest.fixture()
def policy(promp):
    return ProMPPolicy(promp, gym.make(ENV_ID), seed=0)


def test_shipped_policy_runs_unchanged_with_sb3_evaluate_policy():
    import warnings
    with warnings.catch_warnings():
        # SB3 asks for a Monitor wrapper to report unwrapped returns; the returns are the same here
        warnings.filterwarnings("ignore", message=".*Monitor.*")
        mean, std = evaluate_policy(ProMPPolicy.load(SHIPPED), gym.make(ENV_ID), n_eval_episodes=100)
    # the return is minus the Eq. 2.4 cost: the optimal controller's expected cost is 32079,
    # a reproduction within 1.3x of it and finite is what a working policy gives
    assert np.isfinite(mean) and np.isfinite(std)
    assert -1.3 * 32079 < mean < -32079 * 0.9


def test_shipped_policy_succeeds_on_95_percent():
    from promp_gym.evaluation import evaluate
    row = evaluate(ProMPPolicy.load(SHIPPED), n_episodes=100, seed=123)
    assert row["episodes"] == 100
    assert row["success_rate"] >= 0.95, row


def test_sb3_vector_env_batched_episodes(policy):
    venv = make_vec_env(ENV_ID, n_envs=3, seed=0)
    mean, _ = evaluate_policy(policy, venv, n_eval_episodes=6, warn=False)
    assert np.isfinite(mean)


def test_batched_predict_matches_single_and_carries_time(policy):
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=1)
    obs3 = np.stack([obs, obs + 0.01, obs - 0.02])
    obs3[:, -1] = obs[-1]
    acts, state = policy.predict(obs3, deterministic=True)
    assert acts.shape == (3, 1) and acts.dtype == env.action_space.dtype
    np.testing.assert_array_equal(state[0], [1, 1, 1])
    for i in range(3):
        a, s = policy.predict(obs3[i], deterministic=True)
        assert a.shape == (1,)
        np.testing.assert_allclose(a, acts[i], rtol=1e-6)
    # the time index advances per environment and resets where an episode starts
    _, state = policy.predict(obs3, state=state, deterministic=True)
    _, state = policy.predict(obs3, state=state, episode_start=np.array([False, True, False]), deterministic=True)
    np.testing.assert_array_equal(state[0], [3, 1, 3])
    # the action depends on the time index carried in state: gains change along the movement
    a0, _ = policy.predict(obs3, state=(np.array([0, 0, 0]),), deterministic=True)
    a50, _ = policy.predict(obs3, state=(np.array([50, 50, 50]),), deterministic=True)
    assert not np.allclose(a0, a50)


def test_deterministic_is_repeatable_and_stochastic_is_seeded(policy, promp):
    obs = np.array([0.1, 0.2, 0.3])
    a1, _ = policy.predict(obs, state=(np.array([30]),), deterministic=True)
    a2, _ = policy.predict(obs, state=(np.array([30]),), deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    p1, p2 = ProMPPolicy(promp, ENV_ID, seed=5), ProMPPolicy(promp, ENV_ID, seed=5)
    for t in range(100):
        np.testing.assert_array_equal(p1.predict(obs, state=(np.array([t]),))[0],
                                      p2.predict(obs, state=(np.array([t]),))[0])


def test_predict_takes_booleans_for_its_flags(policy):
    """A truthy string was taken as True (a reset, a deterministic action)."""
    obs = np.zeros((1,) + policy.observation_space.shape)
    with pytest.raises(TypeError, match="deterministic must be True or False"):
        policy.predict(obs, deterministic="no")
    for bad in ("no", [np.nan], [2]):
        with pytest.raises(ValueError, match="episode_start must be booleans"):
            policy.predict(obs, state=(np.array([5]),), episode_start=bad)
    _, state = policy.predict(obs, state=(np.array([5]),), episode_start=np.array([0]))
    assert int(np.asarray(state[0])[0]) == 6


def test_predict_rejects_bad_shapes(policy):
    with pytest.raises(ValueError, match="observation"):
        policy.predict(np.zeros(5))
    with pytest.raises(ValueError, match="state"):
        policy.predict(np.zeros((2, 3)), state=(np.array([0, 1, 2]),))
    with pytest.raises(ValueError, match="episode_start"):
        policy.predict(np.zeros((2, 3)), episode_start=np.array([True]))


def test_predict_names_a_non_finite_observation(policy):
    """A NaN or inf in the state the controller reads is an error naming the environment; before, it
    came back as a NaN action."""
    obs = np.stack([gym.make(ENV_ID).reset(seed=i)[0] for i in range(3)])
    actions, _ = policy.predict(obs)
    assert np.all(np.isfinite(actions))
    for bad in (np.nan, np.inf):
        broken = obs.copy()
        broken[1, 0] = bad
        with pytest.raises(ValueError, match=r"non-finite values in the state the controller reads "
                                             r"\(environment\(s\) \[1\]\)"):
            policy.predict(broken)


def test_dof_mismatch_is_a_clear_error():
    basis = promp_gym.GaussianBasis(5)
    two = promp_gym.ProMP(basis, 2, np.zeros(10), np.eye(10))
    with pytest.raises(ValueError, match="DoFs"):
        ProMPPolicy(two, ENV_ID)
    with pytest.raises(TypeError, match="promp"):
        ProMPPolicy("not a promp", ENV_ID)


def test_save_load_round_trip(policy, tmp_path):
    path = tmp_path / "p.npz"
    policy.save(str(path), metadata={"note": "round trip"})
    back = ProMPPolicy.load(str(path))
    np.testing.assert_array_equal(back.promp.weight_mean, policy.promp.weight_mean)
    np.testing.assert_array_equal(back.promp.weight_cov, policy.promp.weight_cov)
    assert back.promp.basis == policy.promp.basis
    meta = ProMPPolicy.read_metadata(str(path))
    assert meta["task"] == ENV_ID and meta["note"] == "round trip" and meta["env_version"] == "v0"
    obs = np.array([0.3, -0.1, 0.42])
    for t in (0, 41, 99):
        np.testing.assert_array_equal(back.predict(obs, state=(np.array([t]),), deterministic=True)[0],
                                      policy.predict(obs, state=(np.array([t]),), deterministic=True)[0])
    # files are read with allow_pickle=False: nothing in them is an object array
    with np.load(str(path), allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)


def test_metadata_given_to_save_overrides_the_policys_own_entry(policy, tmp_path):
    """``save(path, metadata={"note": "new"})`` on a policy whose metadata has ``"note": "old"`` stored "old"."""
    policy.metadata["note"] = "old"
    path = str(tmp_path / "p.npz")
    policy.save(path, metadata={"note": "new"})
    assert ProMPPolicy.read_metadata(path)["note"] == "new"
    assert ProMPPolicy.load(path).metadata["note"] == "new"


def test_quadratic_context_features_are_the_products_j_le_k_in_row_major_order():
    """``[s, s_j s_k (j <= k)]`` for 3 contexts: s_1 s_2 before s_2 s_2 (a tril order read old weights as others)."""
    from promp_gym.policy import context_feature_vector

    np.testing.assert_array_equal(context_feature_vector([1.0, 2.0, 3.0], "quadratic"), [1, 2, 3, 1, 2, 3, 4, 6, 9])
    np.testing.assert_array_equal(context_feature_vector([[1.0, 2.0, 3.0], [2.0, 0.0, -1.0]], "quadratic"),
                                  [[1, 2, 3, 1, 2, 3, 4, 6, 9], [2, 0, -1, 4, 0, -2, 0, 0, 1]])


def test_truncated_file_is_a_clear_error(policy, tmp_path):
    path = tmp_path / "p.npz"
    policy.save(str(path))
    raw = path.read_bytes()
    for cut in (len(raw) // 2, 100, 0):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(raw[:cut])
        with pytest.raises(ValueError, match="truncated|not a promp-gym policy"):
            ProMPPolicy.load(str(bad))


def test_foreign_files_are_clear_errors(tmp_path):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a promp-gym policy"):
        ProMPPolicy.load(str(foreign))
    text = tmp_path / "text.npz"
    text.write_text("hello, not a zip file")
    with pytest.raises(ValueError, match=r"policy file .*it is not an npz archive \(it begins with b'hello, n'\)"):
        ProMPPolicy.load(str(text))
    pickled = tmp_path / "pickled.npz"
    import pickle
    pickled.write_bytes(pickle.dumps({"weight_mean": [0.0]}))
    with pytest.raises(ValueError, match="it is a Python pickle, which promp-gym never loads"):
        ProMPPolicy.load(str(pickled))
    other_format = tmp_path / "other.npz"
    np.savez(other_format, weight_mean=np.zeros(2), weight_cov=np.eye(2),
             metadata=np.array(json.dumps({"format": "something-else"})))
    with pytest.raises(ValueError, match="not a promp-gym policy"):
        ProMPPolicy.load(str(other_format))


def _rewrite(path, out, **changes):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    for key, value in changes.items():
        if key in ("weight_mean", "weight_cov"):
            arrays[key] = value
        else:
            meta[key] = value
    arrays["metadata"] = np.array(json.dumps(meta))
    np.savez(out, **arrays)


def test_wrong_shapes_and_other_task_are_clear_errors(policy, tmp_path):
    path = tmp_path / "p.npz"
    policy.save(str(path))
    _rewrite(path, tmp_path / "shape.npz", weight_mean=np.zeros(7))
    with pytest.raises(ValueError, match="shape"):
        ProMPPolicy.load(str(tmp_path / "shape.npz"))
    _rewrite(path, tmp_path / "nan.npz", weight_mean=np.full(policy.promp.dim, np.nan))
    with pytest.raises(ValueError, match="non-finite"):
        ProMPPolicy.load(str(tmp_path / "nan.npz"))
    _rewrite(path, tmp_path / "other.npz", task="promp_gym/Hockey-v0")
    with pytest.raises(ValueError, match="is for task 'promp_gym/Hockey-v0'"):
        ProMPPolicy.load(str(tmp_path / "other.npz"), env=gym.make(ENV_ID))
    _rewrite(path, tmp_path / "future.npz", format_version=99)
    with pytest.raises(ValueError, match="format version"):
        ProMPPolicy.load(str(tmp_path / "future.npz"))
    # a missing version read as -1 and loaded, 2.5 as 2, True as 1; a model-free version on this file too
    for bogus in (None, 0, -7, 2.5, True, "1"):
        _rewrite(path, tmp_path / "bogus_version.npz", format_version=bogus)
        with pytest.raises(ValueError, match=r"unreadable policy format version"):
            ProMPPolicy.load(str(tmp_path / "bogus_version.npz"))
    # int() cut an n_dof of 1.5 to 1 and read "1" and True as 1; a float duration string failed without the field
    for key, bogus in (("n_dof", 1.5), ("n_dof", "1"), ("n_dof", True), ("duration", "x"), ("duration", -1.0)):
        _rewrite(path, tmp_path / "field.npz", **{key: bogus})
        with pytest.raises(ValueError, match=rf"stores {key} = .*not a positive"):
            ProMPPolicy.load(str(tmp_path / "field.npz"))
    for bogus in ("v7", None):
        _rewrite(path, tmp_path / "env_version.npz", env_version=bogus)
        with pytest.raises(ValueError, match=r"env_version .* whose version is 'v0'"):
            ProMPPolicy.load(str(tmp_path / "env_version.npz"))
    _rewrite(path, tmp_path / "v2.npz", format_version=2)
    with pytest.raises(ValueError, match=r"format version 2, but a model_based policy is written as version 1"):
        ProMPPolicy.load(str(tmp_path / "v2.npz"))
    _rewrite(path, tmp_path / "bogus.npz", env_kwargs={"bogus": 1})   # (a TypeError of gym.make escaped)
    with pytest.raises(ValueError, match=r"bogus.npz stores env arguments \{'bogus': 1\} that promp_gym/ViaPoint-v0 "
                                         r"does not take"):
        ProMPPolicy.load(str(tmp_path / "bogus.npz"))


def test_corrupted_covariance_and_foreign_promp_gym_files_are_named(tmp_path):
    """A negated weight_cov is refused at load, naming the file (it failed later as numpy's
    LinAlgError "Matrix is not positive definite"); a demonstration file is named as one (its arrays
    were converted to weights first and the error quoted an info blob); a task that is not a string
    is refused."""
    bad = tmp_path / "neg.npz"
    with np.load(SHIPPED, allow_pickle=False) as data:
        cov = data["weight_cov"]
    _rewrite(SHIPPED, bad, weight_cov=-cov)
    with pytest.raises(ValueError, match=r"policy file .*neg.npz: weight_cov must be symmetric positive "
                                         r"semi-definite, got smallest eigenvalue"):
        ProMPPolicy.load(str(bad))
    demos = promp_gym.collect_demonstrations(ENV_ID, n=2, seed=0)
    demos.save(str(tmp_path / "demos.npz"))
    with pytest.raises(ValueError, match=r"demos.npz is not a promp-gym policy file \(format "
                                         r"'promp-gym-demonstrations'\)"):
        ProMPPolicy.load(str(tmp_path / "demos.npz"))
    _rewrite(SHIPPED, tmp_path / "int_task.npz", task=3)
    with pytest.raises(ValueError, match="names its task as 3, not an env ID string"):
        ProMPPolicy.load(str(tmp_path / "int_task.npz"))


def test_a_policy_keeps_the_arguments_of_the_env_it_was_built_with(promp, tmp_path):
    """Built from an env object, the policy saves that env's gym.make arguments and runs on them
    after loading (it saved {} and loaded the default task).  Other env_kwargs beside such an env, user
    metadata that would overwrite the file's own fields, and a file of another task given an env
    made without gym.make are refused."""
    env = gym.make(ENV_ID, noise_std=0.5, via_points=((0.2, 0.5), (0.9, -0.2)), render_mode="rgb_array")
    pol = ProMPPolicy(promp, env, seed=0)
    assert pol.env_kwargs == {"noise_std": 0.5, "via_points": ((0.2, 0.5), (0.9, -0.2))}
    pol.save(str(tmp_path / "kw.npz"))
    back = ProMPPolicy.load(str(tmp_path / "kw.npz"))
    assert back.env_kwargs == {"noise_std": 0.5, "via_points": [[0.2, 0.5], [0.9, -0.2]]}
    made = gym.make(back.env_id, **back.env_kwargs).unwrapped
    assert made.noise_std == 0.5 and np.allclose(made.via_targets.ravel(), [0.5, -0.2])
    with pytest.raises(ValueError, match=r"env_kwargs \{'noise_std': 1.0\} differ from the arguments the given env"):
        ProMPPolicy(promp, env, env_kwargs={"noise_std": 1.0})
    with pytest.raises(ValueError, match=r"metadata must not set the policy file's own fields \['task'\]"):
        pol.save(str(tmp_path / "x.npz"), metadata={"task": "promp_gym/BoxPushing-v1"})
    with pytest.raises(TypeError, match=r"metadata 'run' cannot be written .* \.item\(\) or \.tolist\(\)"):
        pol.save(str(tmp_path / "x.npz"), metadata={"run": {"success": np.float32(0.5)}})
    assert not (tmp_path / "x.npz").exists()
    from promp_gym.tasks.box_pushing.env import BoxPushingEnv
    quad = os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz")
    box = BoxPushingEnv()
    try:
        with pytest.raises(ValueError, match=r"is for task 'promp_gym/QuadLinkViaPoint-v1' \(QuadLinkViaPointEnv\), "
                                             r"not a BoxPushingEnv"):
            ProMPPolicy.load(quad, env=box)
    finally:
        box.close()


def test_numpy_env_arguments_save_as_plain_json(promp, tmp_path):
    """env_kwargs holding numpy values (a researcher's ``np.int64`` or 0-d array) are written as plain
    numbers, and the policy loads back on the same env; they were a bare ``TypeError`` from json."""
    policy = ProMPPolicy(promp, ENV_ID, env_kwargs={"n_dof": np.int64(1), "noise_std": np.array(4.0)}, seed=0)
    policy.save(str(tmp_path / "p.npz"))
    back = ProMPPolicy.load(str(tmp_path / "p.npz"))
    assert back.env_kwargs == {"n_dof": 1, "noise_std": 4.0}
    assert ProMPPolicy.read_metadata(str(tmp_path / "p.npz"))["env_kwargs"] == {"n_dof": 1, "noise_std": 4.0}


def test_predict_state_must_be_what_predict_returned(policy):
    obs, _ = gym.make(ENV_ID).reset(seed=0)
    for bad in ((np.array([-1]),), (np.array([np.nan]),), (np.array([0.5]),)):
        with pytest.raises(ValueError, match="state must hold non-negative integer time indices"):
            policy.predict(obs, state=bad)
    _, state = policy.predict(obs)
    policy.predict(obs, state=state)


def test_a_new_episode_without_episode_start_is_an_error_not_a_run_on_the_last_gains(policy):
    """The step after the last one of an episode (t = horizon, the terminal observation that
    gymnasium's next-step autoreset hands over) is still accepted; one more, a new episode on the old
    clock, raises instead of running the whole episode on the controller's last gains."""
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    state = (np.array([env.unwrapped.horizon]),)
    _, state = policy.predict(obs, state=state)
    with pytest.raises(ValueError, match=r"time index 101 .* past the end of an episode \(100 steps\).*episode_start"):
        policy.predict(obs, state=state)
    policy.predict(obs, state=state, episode_start=[True])
    with pytest.raises(ValueError, match=r"environment\(s\) \[1\]"):
        policy.predict(np.stack([obs, obs]), state=(np.array([3, 101]),))


def _vector_episodes(policy, mode, late: bool, n_envs=2, episodes=2, seed=7):
    """Actions of the first ``episodes`` episodes of each env of a gymnasium SyncVectorEnv in autoreset
    ``mode``, with the done flags passed as ``episode_start`` one step late (``late``) or at once."""
    envs = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode})
    obs, _ = envs.reset(seed=seed)
    runs = [[[]] for _ in range(n_envs)]
    state, start, last_done, acting = None, np.ones(n_envs, bool), np.zeros(n_envs, bool), np.ones(n_envs, bool)
    while min(len(r) for r in runs) <= episodes:
        actions, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        for i in np.flatnonzero(acting):
            runs[i][-1].append(actions[i].copy())
        obs, _, term, trunc, _ = envs.step(actions)
        done = term | trunc
        for i in np.flatnonzero(done):
            runs[i].append([])
        # next-step autoreset ignores the action of the step after a done one
        acting = ~done if mode == gym.vector.AutoresetMode.NEXT_STEP else np.ones(n_envs, bool)
        start, last_done = (last_done, done) if late else (done, done)
    envs.close()
    return [[np.array(ep) for ep in r[:episodes]] for r in runs]


def test_gymnasium_vector_envs_in_the_documented_patterns_act_as_single_envs(policy):
    """Run in a gymnasium vector env as ProMPPolicy's docstring says (same-step autoreset with the done
    flags at once, next-step autoreset with them one step late), each env's episodes get the actions a
    single env gets with the same seeds (its first reset seeded, the later ones not, as autoreset does).
    Next-step autoreset with the flags at once runs the second episode one step ahead: other actions."""
    single = []
    for i in range(2):
        env = gym.make(ENV_ID)
        eps = []
        for k in range(2):
            obs, _ = env.reset(seed=7 + i) if k == 0 else env.reset()
            state, done, acts = None, False, []
            while not done:
                a, state = policy.predict(obs, state=state, deterministic=True)
                acts.append(a)
                obs, _, term, trunc, _ = env.step(a)
                done = term or trunc
            eps.append(np.array(acts))
        single.append(eps)
    for mode, late in ((gym.vector.AutoresetMode.SAME_STEP, False), (gym.vector.AutoresetMode.NEXT_STEP, True)):
        vec = _vector_episodes(policy, mode, late)
        for i in range(2):
            for k in range(2):
                np.testing.assert_allclose(vec[i][k], single[i][k], rtol=0, atol=1e-9, err_msg=f"{mode} env {i} ep {k}")
    wrong = _vector_episodes(policy, gym.vector.AutoresetMode.NEXT_STEP, late=False)
    np.testing.assert_allclose(wrong[0][0], single[0][0], rtol=0, atol=1e-9)
    assert wrong[0][1].shape == single[0][1].shape and np.abs(wrong[0][1] - single[0][1]).max() > 1e-3


def test_controller_settings_may_override_the_env_horizon(promp):
    """horizon=... for the model-based controller overrides the env's (it was a TypeError: "got
    multiple values for keyword argument 'horizon'"); shorter than the episode it is refused (the
    controller would run the rest of the episode on its last step's gains)."""
    pol = ProMPPolicy(promp, ENV_ID, horizon=150)
    assert pol.controller.horizon == 150
    with pytest.raises(ValueError, match=r"horizon=50: .* 100-step episode"):
        ProMPPolicy(promp, ENV_ID, horizon=50)
    # a float passed the episode check and built a 50-step controller
    with pytest.raises(ValueError, match="horizon must be a positive integer, got 50.0"):
        ProMPPolicy(promp, ENV_ID, horizon=50.0)


def test_a_controller_dt_other_than_the_envs_is_refused(box_primitives):
    """dt=0.05 on the 0.01-s box env ran the model-free controller's 2-s movement in 40 of the 200 steps
    (its phases [0, .5, 1, 1, ...]), the outcome the speed check refuses; the env's own dt is accepted."""
    with pytest.raises(ValueError, match=r"dt=0.05: the controller would advance 0.05 s of its movement per env "
                                         r"step of 0.01 s"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", dt=0.05)
    assert ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", dt=0.01).controller.dt == 0.01


def test_a_faster_movement_must_last_the_episode(promp, box_primitives):
    """Eq. 2.5 temporal modulation through the policy: a speed that ends the stroke before the episode
    (its phase would sit at 1, the controllers chasing the end state's velocity with a fixed position)
    is refused, naming the step where it ends, for the model-based and the model-free controllers; a
    slower one, or a faster one in an episode as short as the movement, runs, its phase reaching 1 at
    the last step exactly."""
    with pytest.raises(ValueError, match=r"speed=2.0: the 1-s movement would end at step 50 of the env's 100-step"):
        ProMPPolicy(promp, ENV_ID, speed=2.0)
    with pytest.raises(ValueError, match=r"end at step 83 .* speed <= 1 or an episode of 0.833333 s"):
        ProMPPolicy(promp, ENV_ID, speed=1.2)
    with pytest.raises(ValueError, match=r"speed=1.5: the 2-s movement would end at step 133 of the env's 200-step"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", speed=1.5)
    with pytest.warns(UserWarning, match=r"at phase 0.5 when the env's 100-step episode \(1 s\) ends: the rest of "
                                         r"it does not run.  For the whole movement use speed=1, a primitive of 1 s"):
        assert ProMPPolicy(promp, ENV_ID, speed=0.5).controller.phases()[-1] == pytest.approx(0.5)
    fast = ProMPPolicy(promp, ENV_ID, env_kwargs={"duration": 0.5, "via_points": [(0.15, -0.2), (0.35, 0.3)]},
                       speed=2.0)
    z = fast.controller.phases()
    assert fast.episode_steps == 50 and len(z) == 51 and z[-1] == pytest.approx(1.0) and z[-2] < 1.0


def test_a_time_offset_that_ends_the_movement_early_is_refused(box_primitives):
    """Eq. 3.26's time offset b starts a model-free primitive's phase at b / duration: b = 0.5 s of the
    box task's 2-s movement in its 2-s episode sat the phase at 1 for the last 50 steps, which the
    speed check refused for speed but let through for the offset.  Refused now, naming the step where
    the movement ends; an offset that fits beside a slower speed runs, its phase rising to the last step."""
    with pytest.raises(ValueError, match=r"time_offset=0.5: the 2-s movement started 0.5 s in would end at "
                                         r"step 150 of the env's 200-step episode"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", time_offset=0.5)
    with pytest.warns(UserWarning, match="re-times the states but not the controls"):
        slow = ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", time_offset=0.5, speed=0.75)
    z = slow.controller.phases()     # one phase per step: (0.75 * 0.01 t + 0.5) / 2, t < 200
    assert z[0] == pytest.approx(0.25) and z[-1] == pytest.approx(0.99625) and np.all(np.diff(z) > 0)
    # a negative offset holds the start first; its last 0.2 s then fall after the episode's end: said
    with pytest.warns(UserWarning, match=r"with time_offset=-0.2 is at phase 0.9 when .* speed=1.1 or an episode"):
        late = ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", time_offset=-0.2)
    assert late.controller.phases()[0] == 0
    # ... and that hold lets a faster movement fit: speed 1.25 after -0.5 s ends exactly at the episode's
    # end (refused before: the speed check ignored negative offsets); a faster one still does not fit
    with pytest.warns(UserWarning, match="re-times the states but not the controls"):
        held = ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", time_offset=-0.5, speed=1.25)
    z = held.controller.phases()
    assert z[0] == 0 and z[-1] == pytest.approx((1.25 * 0.01 * 199 - 0.5) / 2) and z[-1] < 1
    with pytest.raises(ValueError, match=r"speed=1.5 with time_offset=-0.5: .* end at step 166 .* use speed <= 1.25"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", time_offset=-0.5, speed=1.5)


def test_a_movement_longer_than_the_episode_is_said_to_be_cut(promp, recwarn):
    """A 2-s primitive on ViaPoint-v0's 1-s episode ran only its first half (phase 0.5 at the end, the
    end state and any later via-point never reached) without a word; now a warning names the phase the
    episode ends at and the speed that runs all of it.  A primitive as long as the episode says nothing."""
    long = promp_gym.ProMP(promp.basis, promp.n_dof, promp.weight_mean, promp.weight_cov, duration=2.0)
    with pytest.warns(UserWarning, match=r"the 2-s movement at speed=1 is at phase 0.5 when the env's 100-step "
                                         r"episode \(1 s\) ends: .* use speed=2, a primitive of 1 s"):
        cut = ProMPPolicy(long, ENV_ID)
    assert cut.controller.phases()[-1] == pytest.approx(0.5)
    recwarn.clear()
    ProMPPolicy(promp, ENV_ID)
    assert not [w for w in recwarn if "does not run" in str(w.message)]


def test_save_is_atomic_and_keeps_the_old_file_on_failure(policy, tmp_path, monkeypatch):
    path = tmp_path / "p.npz"
    policy.save(str(path))
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        policy.save(str(path), metadata={"changed": True})
    assert path.read_bytes() == before
    assert ProMPPolicy.load(str(path)) is not None
    assert [p.name for p in tmp_path.iterdir()] == ["p.npz"]   # no temporary file left behind


# ------------------------------------------------------------------ model-free controllers (issue 4)
BOX_ID = "promp_gym/BoxPushing-v1"


@pytest.fixture(scope="module")
def box_primitives():
    """Two small model-free primitives of the box-pushing task (6 demonstrations each, 10 functions)."""
    from promp_gym.pipelines import fit_primitive

    prims = []
    for k, kwargs in enumerate(({"no_box": True}, {"box_position": 2.0})):
        demos = promp_gym.collect_demonstrations(BOX_ID, n=6, seed=100 * k, env_kwargs=kwargs)
        prims.append(fit_primitive(demos, BOX_ID, n_basis=10, velocity="backward"))
    return prims


def _box_obs(n, seed=0):
    env = gym.make(BOX_ID)
    obs = np.stack([env.reset(seed=seed + i)[0] for i in range(n)])
    env.close()
    return obs


def test_a_loaded_policy_draws_the_noise_of_its_seed(box_primitives, tmp_path):
    """``load(path, seed=s)`` seeds the controller noise as the constructor does: two loads with seed 3
    act alike step by step, seed 4 acts otherwise (an evaluation from a file is reproducible).  The
    model-free controller injects noise on every step (the via-point policy's exact gains need none)."""
    path = str(tmp_path / "p.npz")
    ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", seed=0).save(path)
    obs = _box_obs(1)[0]
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        loaded = ProMPPolicy.load(path, seed=seed)
        runs[name] = np.array([loaded.predict(obs, state=(np.array([t]),))[0] for t in range(20)])
    np.testing.assert_array_equal(runs["a"], runs["b"])
    assert np.abs(runs["a"] - runs["c"]).max() > 1e-6


@pytest.mark.parametrize("kind", ["model_free", "mixture"])
def test_model_free_predict_builds_y_from_state_and_sensors(box_primitives, kind):
    from promp_gym.control.mixture import PrimitiveMixture
    from promp_gym.control.model_free import ModelFreeController

    promp = box_primitives[0] if kind == "model_free" else box_primitives
    policy = ProMPPolicy(promp, BOX_ID, controller=kind, seed=0)
    base = gym.make(BOX_ID).unwrapped
    obs = _box_obs(3)
    obs[:, 9] = [-1.0, -5.0, 0.0]                             # force readings differ per environment
    y = policy.observable_state(obs)
    np.testing.assert_array_equal(y, np.hstack([base.state_from_observation(obs), base.sensor_from_observation(obs)]))
    assert y.shape == (3, 10)
    acts, state = policy.predict(obs, deterministic=True)
    assert acts.shape == (3, 4) and acts.dtype == base.action_space.dtype
    np.testing.assert_array_equal(state[0], [1, 1, 1])
    if kind == "model_free":
        ref = ModelFreeController(box_primitives[0], dt=base.dt, horizon=base.horizon)
    else:
        ref = PrimitiveMixture(box_primitives, dt=base.dt, horizon=base.horizon)
    np.testing.assert_allclose(acts, ref.act(y, np.zeros(3, dtype=int), deterministic=True), rtol=1e-12, atol=1e-12)
    # a single observation gives a single action, equal to its row of the batch
    a1, _ = policy.predict(obs[1], deterministic=True)
    assert a1.shape == (4,)
    np.testing.assert_allclose(a1, acts[1], rtol=1e-12, atol=1e-12)


def test_mixture_history_is_per_environment_and_reset_at_episode_start(box_primitives):
    policy = ProMPPolicy(box_primitives, BOX_ID, controller="mixture", seed=0)
    obs = _box_obs(2)
    state = None
    for _ in range(5):
        _, state = policy.predict(obs, state=state, deterministic=True)
    scores = policy.controller.scores.copy()
    assert scores.shape[0] == 2 and np.all(np.isfinite(scores[scores > -np.inf]))
    # restart environment 1 only: its history is cleared (one step of evidence), environment 0 keeps its own
    _, state = policy.predict(obs, state=state, episode_start=np.array([False, True]), deterministic=True)
    np.testing.assert_array_equal(state[0], [6, 1])
    fresh = ProMPPolicy(box_primitives, BOX_ID, controller="mixture", seed=0)
    fresh.predict(obs[1:], deterministic=True)
    np.testing.assert_allclose(policy.controller.scores[1], fresh.controller.scores[0])
    assert not np.allclose(policy.controller.scores[0], fresh.controller.scores[0])


def test_reset_statistics_restarts_a_mixture_policys_correction_count(box_primitives):
    """After ``reset_statistics()`` a mixture policy still counted the steps before it (evaluate mixed runs)."""
    policy = ProMPPolicy(box_primitives, BOX_ID, controller="mixture", seed=0)
    obs, state = _box_obs(2), None
    for _ in range(3):
        _, state = policy.predict(obs, state=state, deterministic=True)
    assert policy.controller.total_steps == 6
    policy.reset_statistics()
    assert policy.controller.total_steps == 0 and policy.correction_fraction == 0.0
    for _ in range(2):
        _, state = policy.predict(obs, state=state, deterministic=True)
    assert policy.controller.total_steps == 4     # only the steps since the reset


def _assert_same_deterministic_actions(policy, back, steps):
    """A saved and loaded box-pushing policy acts as the original on two environments' observations."""
    obs = _box_obs(2, seed=5)
    s1 = s2 = None
    for _ in range(steps):
        a1, s1 = policy.predict(obs, state=s1, deterministic=True)
        a2, s2 = back.predict(obs, state=s2, deterministic=True)
        np.testing.assert_array_equal(a1, a2)


@pytest.mark.parametrize("kind", ["model_free", "mixture"])
def test_model_free_save_load_round_trip(box_primitives, kind, tmp_path):
    promp = box_primitives[1] if kind == "model_free" else box_primitives
    kwargs = {"kp": [100.0, 100.0, 50.0, 10.0], "kd": [10.0, 10.0, 5.0, 1.0]}
    if kind == "mixture":
        kwargs.update(offset_std=0.05, n_offsets=3)
    policy = ProMPPolicy(promp, BOX_ID, controller=kind, seed=0, env_kwargs={"box_position": 2.5}, **kwargs)
    path = tmp_path / "p.npz"
    policy.save(str(path), metadata={"note": kind})
    back = ProMPPolicy.load(str(path))
    assert back.controller_name == kind and back.env_kwargs == {"box_position": 2.5}
    assert back.controller_kwargs == {k: v for k, v in kwargs.items()}
    prims = [promp] if kind == "model_free" else promp
    for a, b in zip(prims, back.primitives):
        np.testing.assert_array_equal(a.weight_mean, b.weight_mean)
        np.testing.assert_array_equal(a.weight_cov, b.weight_cov)
        np.testing.assert_array_equal(a.observation_noise, b.observation_noise)
        assert a.position_basis == b.position_basis and a.sensor_basis == b.sensor_basis
    meta = ProMPPolicy.read_metadata(str(path))
    assert meta["task"] == BOX_ID and meta["note"] == kind and meta["format_version"] == 2
    assert len(meta["primitives"]) == len(prims)
    _assert_same_deterministic_actions(policy, back, steps=4)
    with np.load(str(path), allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
        assert "p0_weight_mean" in data.files and "weight_mean" not in data.files


def test_controller_settings_save_in_their_documented_numpy_forms(box_primitives, tmp_path):
    """A mixture's ``offsets`` are "a sequence of 1-D arrays" and a horizon may be a numpy integer: both
    save and load back as the same settings; a setting JSON cannot hold is named, and nothing is written."""
    offsets = [np.array([0.0, 0.05]), np.array([-0.05, 0.0, 0.05])]   # one array per primitive (two here)
    policy = ProMPPolicy(box_primitives, BOX_ID, controller="mixture", offsets=offsets, horizon=np.int64(250), seed=0)
    path = tmp_path / "p.npz"
    policy.save(str(path))
    back = ProMPPolicy.load(str(path))
    assert back.controller_kwargs == {"offsets": [o.tolist() for o in offsets], "horizon": 250}
    _assert_same_deterministic_actions(policy, back, steps=3)
    odd = ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", kp=np.array([1.0, 1, 1, 1]), seed=0)
    odd.controller_kwargs["kp"] = {1, 2}   # (a set: no JSON form)
    with pytest.raises(TypeError, match="the controller setting 'kp' cannot be written"):
        odd.save(str(tmp_path / "odd.npz"))
    assert not (tmp_path / "odd.npz").exists()


def test_conditioned_model_free_policy_keeps_its_demonstrated_distribution(box_primitives, tmp_path):
    cond = box_primitives[1].condition(0.3, s=[-5.0], sensors=[0], cov=0.1)
    policy = ProMPPolicy(cond, BOX_ID, controller="model_free")
    policy.save(str(tmp_path / "c.npz"))
    back = ProMPPolicy.load(str(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.promp.weight_mean, cond.weight_mean)
    np.testing.assert_array_equal(back.promp.demonstrated.weight_mean, box_primitives[1].weight_mean)


def test_model_free_files_are_validated(box_primitives, tmp_path):
    policy = ProMPPolicy(box_primitives, BOX_ID, controller="mixture")
    path = tmp_path / "m.npz"
    policy.save(str(path))
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="truncated|not a promp-gym policy"):
        ProMPPolicy.load(str(tmp_path / "cut.npz"))
    with np.load(str(path), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))

    def write(name, arrays=arrays, **changes):
        np.savez(tmp_path / name, **{**arrays, "metadata": np.array(json.dumps({**meta, **changes}))})
        return str(tmp_path / name)

    with pytest.raises(ValueError, match="primitive 1 lacks"):
        ProMPPolicy.load(write("missing.npz", arrays={k: v for k, v in arrays.items() if k != "p1_weight_cov"}))
    with pytest.raises(ValueError, match="primitive 0 does not fit"):
        ProMPPolicy.load(write("shape.npz", arrays={**arrays, "p0_weight_mean": np.zeros(7)}))
    with pytest.raises(ValueError, match="non-finite"):
        ProMPPolicy.load(write("nan.npz", arrays={**arrays, "p0_weight_mean": np.full_like(arrays["p0_weight_mean"], np.nan)}))
    with pytest.raises(ValueError, match="no 'primitives'"):
        ProMPPolicy.load(write("noprims.npz", primitives=[]))
    with pytest.raises(ValueError, match="needs 1"):
        ProMPPolicy.load(write("two.npz", controller={"name": "model_free"}))
    with pytest.raises(ValueError, match="unknown controller"):
        ProMPPolicy.load(write("ctrl.npz", controller={"name": "telepathy"}))
    with pytest.raises(ValueError, match="is for task 'promp_gym/BoxPushing-v1'"):
        ProMPPolicy.load(str(path), env=gym.make("promp_gym/QuadLinkViaPoint-v1"))
    with pytest.raises(ValueError, match="format version"):
        ProMPPolicy.load(write("future.npz", format_version=3))
    # found by an audit: these loaded, silently changed
    with pytest.raises(ValueError, match=r"more primitives than its metadata lists \(1\): \['p1_"):
        ProMPPolicy.load(write("fewer.npz", primitives=meta["primitives"][:1]))
    for kind in (bool, complex, str):
        with pytest.raises(ValueError, match=f"holds p0_weight_mean as .* values, not real numbers"):
            ProMPPolicy.load(write(f"{kind.__name__}.npz",
                                   arrays={**arrays, "p0_weight_mean": arrays["p0_weight_mean"].astype(kind)}))
    cov = arrays["p1_weight_cov"]
    with pytest.raises(ValueError, match=r"m_neg.npz: primitive 1's weight_cov must be symmetric positive"):
        ProMPPolicy.load(write("m_neg.npz", arrays={**arrays, "p1_weight_cov": -cov}))
    with pytest.raises(ValueError, match=r"controller is 'mixture', not a dict"):
        ProMPPolicy.load(write("ctrl_str.npz", controller="mixture"))
    with pytest.raises(ValueError, match=r"controller settings this promp-gym does not know for controller "
                                         r"'mixture': \['telepathy_gain'\]"):
        ProMPPolicy.load(write("ctrl_key.npz", controller={**meta["controller"], "telepathy_gain": 1.0}))


def test_model_free_construction_errors(box_primitives, promp):
    with pytest.raises(TypeError, match="ModelFreeProMP"):
        ProMPPolicy(promp, BOX_ID, controller="model_free")
    with pytest.raises(TypeError, match="list of ModelFreeProMP"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="mixture")
    with pytest.raises(TypeError, match="ProMP for controller='model_based'"):
        ProMPPolicy(box_primitives[0], BOX_ID)
    with pytest.raises(ValueError, match="controller must be one of"):
        ProMPPolicy(box_primitives[0], BOX_ID, controller="psychic")
    # a plain ProMP on a task without a linear model: the error says what to use instead
    with pytest.raises(TypeError, match="no linear dynamics model.*controller='model_free'"):
        ProMPPolicy(promp.__class__(promp.basis, 5, np.zeros(5 * promp.basis.n_basis),
                                    np.eye(5 * promp.basis.n_basis), promp.duration), BOX_ID)
    with pytest.raises(ValueError, match="sensor channels"):          # the quad-link task has no force sensor
        ProMPPolicy(box_primitives[0], "promp_gym/QuadLinkViaPoint-v1", controller="model_free")


def test_evaluation_rows_report_the_correction_fraction(box_primitives, policy):
    from promp_gym.evaluation import evaluate, format_table

    mf = ProMPPolicy(box_primitives[0], BOX_ID, controller="model_free", env_kwargs={"no_box": True})
    row = evaluate(mf, n_episodes=2, seed=0)
    assert 0.0 <= row["correction_fraction"] <= 1.0
    assert mf.controller.total_steps == 2 * 200
    assert "correction_fraction" not in evaluate(policy, n_episodes=2, seed=0)
    assert policy.correction_fraction is None
    assert "correction" in format_table([row])
    # the thesis gives a correction fraction for the quad-link task (Sec. 3.4.4), no number for box pushing
    assert "thesis" not in row and "measured vs thesis" not in format_table([row])
    quad = evaluate(ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz")),
                    n_episodes=3, seed=0)
    assert quad["thesis"]["measured"] == quad["correction_fraction"] and quad["thesis"]["thesis"] == 0.01
    assert f"correction {100 * quad['correction_fraction']:.1f}% (thesis 1.0%, Sec. 3.4.4" in format_table([row, quad])

    class Zero:            # any predictor (an SB3 model, say) has no correction controller: no comparison
        def predict(self, obs, state=None, deterministic=False):
            return np.zeros(4), state
    other = evaluate(Zero(), "promp_gym/QuadLinkViaPoint-v1", n_episodes=1)
    assert "thesis" not in other and "correction_fraction" not in other
    with pytest.raises(ValueError, match="env_id is needed"):
        evaluate(Zero(), n_episodes=1)


def test_a_row_of_a_task_variant_or_a_refined_policy_is_not_compared_with_the_thesis(box_primitives):
    """Found by an audit: a refined quad-link policy (run on its moved via-point) printed as the task
    itself, next to the thesis's figure for the shipped policy; and every via-point policy got Table
    2.2's ridge figure, refined or fitted with jerk.  Now the quantity is measured, the thesis figure
    left out with the reason, and a variant's row is marked with a footnote of its arguments."""
    from promp_gym.evaluation import evaluate, format_table

    shipped = ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz"))
    moved = ProMPPolicy(shipped.promp, "promp_gym/QuadLinkViaPoint-v1", controller="model_free",
                        env_kwargs={"via_weight": 1e5}, **shipped.controller_kwargs)
    row = evaluate(moved, n_episodes=2, seed=0)
    assert row["env_kwargs"] == {"via_weight": 1e5}
    assert row["thesis"]["thesis"] is None and row["thesis"]["not_comparable"] == "another variant of the task"
    row["policy"] = "moved"
    table = format_table([row])
    assert "promp_gym/QuadLinkViaPoint-v1 *1" in table and "*1 promp_gym/QuadLinkViaPoint-v1 with via_weight=100000.0" in table
    assert "(no thesis figure: another variant of the task)" in table
    refined = ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "ViaPoint-v0.refined.npz"))
    comp = evaluate(refined, n_episodes=2, seed=0)["thesis"]
    assert comp["thesis"] is None and comp["not_comparable"] == "refined by RL" and comp["measured"] > 1
    jerk = ProMPPolicy.load(SHIPPED)
    jerk.metadata["training"]["fit"]["regularization"] = "jerk"
    assert evaluate(jerk, n_episodes=2, seed=0)["thesis"]["not_comparable"] == "other fit settings"
    assert evaluate(ProMPPolicy.load(SHIPPED), n_episodes=2, seed=0)["thesis"]["thesis"] == 1.135
    # a policy built in Python has no record of its fit: taken as it is; refine()'s result records itself
    bare = ProMPPolicy(jerk.promp, ENV_ID)
    assert evaluate(bare, n_episodes=2, seed=0)["thesis"]["thesis"] == 1.135
    bare.metadata = {"refinement": {"algorithm": "power"}}
    assert evaluate(bare, n_episodes=2, seed=0)["thesis"]["not_comparable"] == "refined by RL"


def test_a_blend_runs_through_the_policy_interface(promp, tmp_path):
    """Eq. 2.25-2.26 executed by ProMPPolicy: a blend that hands over from a primitive conditioned to
    pass q = +0.4 at z = 0.3 to one conditioned to pass q = -0.4 at z = 0.8 (a steep sigmoid at
    z = 0.55) passes both.  300 episodes (reset seeds 0..299, controller seed 4): the rollouts' mean
    at both phases is within 0.01 of the blend's analytic mean (measured: 1e-3 at z = 0.3, 7e-3 at
    z = 0.8, against a standard error of 7e-4: a blend is a sequence of per-step Gaussians, which
    the controller's linear-Gaussian gains reproduce only approximately; the first primitive alone
    would be 0.85 off at z = 0.8).  A blend cannot be saved (its activations are a function) nor
    searched over in weight space; both say so."""
    from promp_gym.plotting import rollout_states
    from promp_gym.rl import EpisodicWeightSpace

    first, second = promp.condition(0.3, q=[0.4], cov=1e-4), promp.condition(0.8, q=[-0.4], cov=1e-4)
    switch = lambda z: 1.0 / (1.0 + np.exp(-(np.asarray(z) - 0.55) * 60.0))  # noqa: E731
    blend = promp_gym.blend([first, second], activations=lambda z: np.stack([1 - switch(z), switch(z)], -1))
    policy = ProMPPolicy(blend, ENV_ID, seed=4)
    base = gym.make(ENV_ID).unwrapped
    states = rollout_states(policy, ENV_ID, 300, seed=0)
    for z, target in ((0.3, 0.4), (0.8, -0.4)):
        t = int(round(z * base.horizon))
        mean, _ = blend.state_distribution(t / base.horizon, dt=base.dt, velocity=base.dynamics_model().velocity)
        q = states[:, t, 0]
        assert abs(q.mean() - mean[0, 0]) <= 0.01, (z, q.mean(), mean[0, 0])
        assert abs(mean[0, 0] - target) < 0.02
    with pytest.raises(TypeError, match="blended policy cannot be saved"):
        policy.save(str(tmp_path / "blend.npz"))
    assert not os.listdir(tmp_path)
    with pytest.raises(TypeError, match="a blend of primitives has no single weight vector"):
        EpisodicWeightSpace(ENV_ID, policy)
    from promp_gym.rl import refine
    with pytest.raises(TypeError, match="a blend of primitives has no single weight vector"):
        refine(policy, algorithm="power", episodes=20, progress=False)


def test_a_policy_of_a_task_version_no_longer_registered_says_so(tmp_path):
    """BoxPushing-v0 became v1 (the end-effector reading); a v0 file names its task and what to do."""
    shipped = os.path.join(os.path.dirname(SHIPPED), "BoxPushing-v1.npz")
    old = tmp_path / "old.npz"
    _rewrite(shipped, old, task="promp_gym/BoxPushing-v0", env_version="v0")
    with pytest.raises(ValueError, match=r"is for task 'promp_gym/BoxPushing-v0', which this promp-gym does not "
                                         r"register .*promp_gym/BoxPushing-v1.*refit"):
        ProMPPolicy.load(str(old))


def _episodes_by_hand(policy, n, seed, deterministic):
    """What ``evaluate`` documents, written out: the policy reseeded with ``seed`` once, episode ``i``
    reset with ``seed + i``; the returns and the final-step infos."""
    env = gym.make(ENV_ID)
    policy.seed(seed)
    returns, finals = [], []
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        state, ret, done = None, 0.0, False
        while not done:
            act, state = policy.predict(obs, state=state, deterministic=deterministic)
            obs, rew, term, trunc, info = env.step(act)
            ret, done = ret + float(rew), term or trunc
        returns.append(ret)
        finals.append(info)
    return np.array(returns), finals


def test_an_evaluation_row_summarises_its_own_seeded_episodes(policy):
    """Found by mutation testing: a row's numbers were checked only for being plausible, so resetting
    every episode with the same seed, not reseeding the policy's noise, reporting the variance as
    ``std_return`` or ignoring ``deterministic`` went unnoticed.  Seed 7, 4 via-point episodes: the row
    is the mean, standard deviation and final-info means of the episodes run by hand (rtol 1e-12), with
    the controller noise on and off; the episodes differ from each other."""
    from promp_gym.evaluation import evaluate

    for deterministic in (False, True):
        returns, finals = _episodes_by_hand(policy, 4, 7, deterministic)
        policy.seed(123)     # evaluate reseeds the noise itself: the rng state before it does not matter
        row = evaluate(policy, n_episodes=4, seed=7, deterministic=deterministic)
        assert len(set(returns.tolist())) == 4        # reset seeds 7..10: four different episodes
        assert row["mean_return"] == pytest.approx(returns.mean(), rel=1e-12)
        assert row["std_return"] == pytest.approx(returns.std(), rel=1e-12)
        assert row["info_means"]["max_via_error"] == pytest.approx(
            np.mean([f["max_via_error"] for f in finals]), rel=1e-12)
        assert row["success_rate"] == np.mean([f["is_success"] for f in finals])
        if not deterministic:
            stochastic = returns
    assert not np.allclose(stochastic, returns)     # the noise was on, then off


def test_an_env_whose_infos_have_no_is_success_scores_no_success():
    """CartPole's infos have no ``is_success``: its row must say 0 % success, not 100 %."""
    from promp_gym.evaluation import evaluate

    class Zero:            # an SB3-style predictor
        def predict(self, obs, state=None, deterministic=False):
            return 0, state
    row = evaluate(Zero(), "CartPole-v1", n_episodes=3)
    assert row["success_rate"] == 0.0 and row["ci95"][0] == 0.0


def test_is_success_is_the_success_rate_not_an_averaged_info(policy):
    """``info_means`` averages the other final-step infos; ``is_success`` is reported as ``success_rate`` only."""
    from promp_gym.evaluation import evaluate

    row = evaluate(policy, n_episodes=2, seed=0)
    assert "max_via_error" in row["info_means"] and "is_success" not in row["info_means"]


def test_evaluate_takes_an_sb3_model_and_seeds_its_sampling():
    """``evaluate`` of an SB3 model (its docstring: "anything with SB3's predict"): it called the model's
    ``seed`` attribute, an int, and crashed; the model's sampling is now seeded by ``set_random_seed``,
    so the same seed gives the same row, and its row is not compared with the thesis's ProMP figure."""
    from stable_baselines3 import PPO

    from promp_gym.evaluation import evaluate

    model = PPO("MlpPolicy", gym.make(ENV_ID), n_steps=64, batch_size=64, seed=0, device="cpu")
    rows = [evaluate(model, env_id=ENV_ID, n_episodes=2, seed=s) for s in (0, 0, 1)]
    assert rows[0]["mean_return"] == rows[1]["mean_return"] != rows[2]["mean_return"]
    assert rows[0]["thesis"]["thesis"] is None and rows[0]["thesis"]["not_comparable"] == "not a ProMP policy"


def test_evaluate_on_another_task_names_both(tmp_path):
    """``evaluate(quad-link policy, env_id=BoxPushing-v1)`` said "observation must have shape (9,) ...,
    got (11,)" (a fourth probe); it now names the two tasks.  Another version of the same task runs."""
    from promp_gym.evaluation import _task_name, evaluate

    policy = ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz"))
    with pytest.raises(ValueError, match=r"env_id 'promp_gym/BoxPushing-v1': the policy is for "
                                         r"'promp_gym/QuadLinkViaPoint-v1', another task"):
        evaluate(policy, env_id="promp_gym/BoxPushing-v1", n_episodes=1)
    assert _task_name("promp_gym/QuadLinkViaPoint-v1") == _task_name("promp_gym/QuadLinkViaPoint-v0")
    assert _task_name("promp_gym/ViaPoint-v0") != _task_name("promp_gym/QuadLinkViaPoint-v0")


def test_plotting_refuses_zero_episodes_and_mismatched_via_points(policy, tmp_path):
    """rollout_observations(..., 0) returned shape (0,) and plot_distributions then failed inside
    matplotlib; so did via_targets with another number of rows than via_times (a fourth probe)."""
    from promp_gym.plotting import plot_distributions, rollout_observations

    with pytest.raises(ValueError, match="n must be a positive integer"):
        rollout_observations(policy, ENV_ID, 0)
    states = np.zeros((3, 11, 2))
    with pytest.raises(ValueError, match=r"via_targets must have one row per via-point time \(2\)"):
        plot_distributions(states, states, 0.1, str(tmp_path / "x.png"), [0.4, 0.7], [[1.0]])
    with pytest.raises(ValueError, match="repro_states must be"):
        plot_distributions(states, np.zeros((0, 11, 2)), 0.1, str(tmp_path / "x.png"))


def test_loading_into_an_env_object_says_what_it_runs_and_keeps_the_files_task(tmp_path):
    """``load(path, env=<env object>)`` ran the env's own arguments without a word (a re-save then lost
    the file's via-points); an env built without gym.make left the re-saved file without a task, which
    then failed to load (a fourth probe).  Now the first warns, the second keeps the file's task."""
    from promp_gym.tasks.via_point.env import ViaPointEnv

    demos = promp_gym.collect_demonstrations(ENV_ID, n=10, seed=0)
    kwargs = {"via_points": [[0.3, 0.5], [0.8, -1.0]], "noise_std": 0.5}
    policy = ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=8), ENV_ID, env_kwargs=kwargs)
    path = str(tmp_path / "p.npz")
    policy.save(path)
    with pytest.warns(UserWarning, match="was saved with env_kwargs .*via_points.*the given env was made with {}"):
        other = ProMPPolicy.load(path, env=gym.make(ENV_ID))
    assert other.env_kwargs == {}
    raw = ProMPPolicy.load(path, env=ViaPointEnv(**kwargs))
    assert raw.env_id == ENV_ID and raw.env_kwargs == kwargs
    raw.save(str(tmp_path / "again.npz"))
    again = ProMPPolicy.load(str(tmp_path / "again.npz"))
    assert again.env_id == ENV_ID and again.env_kwargs == kwargs


def test_a_fit_with_other_settings_than_the_shipped_one_is_not_compared_with_the_thesis():
    """``fit --n-basis 5`` (cost/optimal 2.7) and fits of 5 demonstrations were shown next to Table 2.2's
    1.135 as comparable; only --regularization was checked (a fifth probe).  The shipped fit stays
    comparable; another demonstration seed is a replication, also comparable."""
    from promp_gym.evaluation import _other_fit
    from promp_gym.tasks import TASKS

    spec = TASKS[ENV_ID]["thesis"]
    shipped = {"n_basis": 40, "width_factor": 1.5, "regularization": "ridge"}
    assert not _other_fit(ENV_ID, spec, shipped, {"demonstrations": 200, "demo_seed": 7})
    assert _other_fit(ENV_ID, spec, {**shipped, "n_basis": 5}, {"demonstrations": 200})
    assert _other_fit(ENV_ID, spec, shipped, {"demonstrations": 5})
    assert _other_fit(ENV_ID, spec, {**shipped, "alpha": 0.1}, {"demonstrations": 1})
    assert _other_fit(ENV_ID, spec, {**shipped, "regularization": "jerk"}, {"demonstrations": 200})
    assert not _other_fit(ENV_ID, spec, {**shipped, "alpha": None}, {"demonstrations": 200})


def test_a_shipped_fit_without_a_demonstration_count_keeps_the_thesis_figure():
    """A policy fitted with the shipped settings whose record has no ``demonstrations`` lost Table 2.2's 1.135."""
    from promp_gym.evaluation import evaluate

    policy = ProMPPolicy.load(SHIPPED)
    del policy.metadata["training"]["demonstrations"]
    comp = evaluate(policy, n_episodes=2, seed=0)["thesis"]
    assert comp["thesis"] == 1.135 and "not_comparable" not in comp


def test_two_rollouts_sharing_a_mixture_policy_keep_their_own_histories():
    """The mixture's history scores (Eq. 3.29, accumulated over the episode) lived in its controller: a
    second rollout through the same policy mixed its states into the first one's history (actions up to
    31.7 off the solo run on the shipped BoxPushing-v1 policy).  They travel in ``state`` now, ``(t,
    scores)``; a state without them past the first step is refused."""
    import copy

    policy = ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "BoxPushing-v1.npz"))
    steps, seeds = 80, (1, 2)

    def solo(seed):
        p, env = copy.deepcopy(policy), gym.make(BOX_ID)
        obs, _ = env.reset(seed=seed, options={"box_position": 2.0 + 0.8 * (seed - 1)})
        state, acts = None, []
        for _ in range(steps):
            a, state = p.predict(obs, state, deterministic=True)
            acts.append(a)
            obs, *_ = env.step(a)
        return np.array(acts), state

    envs = [gym.make(BOX_ID) for _ in seeds]
    obs = [e.reset(seed=s, options={"box_position": 2.0 + 0.8 * (s - 1)})[0] for e, s in zip(envs, seeds)]
    states, acts = [None, None], [[], []]
    for _ in range(steps):
        for k, e in enumerate(envs):
            a, states[k] = policy.predict(obs[k], states[k], deterministic=True)
            acts[k].append(a)
            obs[k], *_ = e.step(a)
    for k, seed in enumerate(seeds):
        alone, state = solo(seed)
        np.testing.assert_array_equal(np.array(acts[k]), alone)
        assert state[1].shape == (1, policy.controller.n_primitives, policy.controller.offsets.shape[1])
    with pytest.raises(ValueError, match=r"not the mixture's history scores"):
        policy.predict(obs[0], (states[0][0],), deterministic=True)
    with pytest.raises(ValueError, match=r"state\[1\] must be the mixture's history scores of shape"):
        policy.predict(obs[0], (states[0][0], states[0][1][:, :-1]), deterministic=True)


def test_plotting_rollouts_are_reproducible_and_pass_their_options(policy, tmp_path):
    """Plot rollouts of one seed differed run to run, ignored ``deterministic`` and dropped ``infos``."""
    from promp_gym.plotting import rollout_observations

    a, b = (rollout_observations(policy, ENV_ID, 2, seed=4) for _ in range(2))
    np.testing.assert_array_equal(a, b)
    asked, infos = [], []

    class Spy:
        def seed(self, seed):
            policy.seed(seed)

        def predict(self, obs, state=None, deterministic=False):
            asked.append(deterministic)
            return policy.predict(obs, state=state, deterministic=deterministic)

    rollout_observations(Spy(), ENV_ID, 2, seed=0, deterministic=True, infos=infos)
    assert asked and all(asked) and len(infos) == 2


def test_plot_bands_are_two_standard_deviations_and_via_points_are_marked(tmp_path):
    """The shaded band was not mean +-2 std (Fig. 2.2), or the joint-space via-points were missing."""
    from promp_gym.plotting import plot_distributions

    states = np.random.default_rng(0).normal(size=(4, 11, 2))
    fig = plot_distributions(states, states, 0.1, str(tmp_path / "x.png"), [0.4], [[1.0]])
    ax = fig.axes[0]
    mean, std = states[..., 0].mean(0), states[..., 0].std(0)
    ys = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert ys.max() == pytest.approx((mean + 2 * std).max()) and ys.min() == pytest.approx((mean - 2 * std).min())
    marks = [line for line in ax.lines if line.get_marker() == "s"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [0.4] and list(marks[0].get_ydata()) == [1.0]
