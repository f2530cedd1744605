"""Contextual refinement (issue 5, point 5): ContextualREPS with context features, the contextual
ProMPPolicy on GoalEnv dict observations, EpisodicWeightSpace's context, refine's contextual path."""
import gymnasium as gym
import numpy as np
import pytest

from promp_gym.evaluation import wilson_interval
from promp_gym.experiments.hockey_rl import TABLE_ANGLE_RANGE, conditioned_policy
from promp_gym.policy import ProMPPolicy, context_feature_vector
from promp_gym.rl import EpisodicWeightSpace, refine
from promp_gym.rl.checkpoint import load_state
from promp_gym.rl.optimizers import ContextualREPS

ENV_ID = "promp_gym/Hockey-v0"
#: a 2-ms step and a short puck slide keep the test episodes cheap (these tests do not look at success)
FAST = {"max_settle_time": 0.3, "timestep": 0.002}


@pytest.fixture(scope="module")
def contextual():
    """The angle-conditioned hockey ProMP (demonstration seed 0), quadratic context features."""
    policy, info = conditioned_policy(seed=0, context_features="quadratic", env_kwargs=FAST)
    return policy, info


def test_contextual_reps_learns_a_quadratic_context_map_through_features():
    """theta*(s) = c0 + c1 s + c2 s^2, s ~ U[-30, 30] (degrees, as on the table), dim 3, phi(s) = [s, s^2],
    the bench's REPS settings (epsilon 0.5, 2 batches reused), 50 updates of 40 samples, seed 0: the
    upper-level mean is within 0.05 of theta* at every grid context (measured: <= 0.001 for seeds 0-4;
    with one batch per update 0.001-0.13, the search covariance collapses first), which no policy
    linear in s can reach (best linear fit's worst error > 0.3)."""
    rng = np.random.default_rng(4)
    c0, c1, c2 = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3) / 30, rng.uniform(0.5, 1, 3) / 900
    opt = ContextualREPS(3, n_context=2, seed=0, epsilon=0.5, n_reuse=2)
    ctx = np.random.default_rng(12)
    start = None
    grid = np.linspace(-30, 30, 13)
    grid_target = c0 + np.outer(grid, c1) + np.outer(grid ** 2, c2)
    grid_phi = context_feature_vector(grid[:, None], "quadratic")
    for _ in range(50):
        s = ctx.uniform(-30, 30, 40)
        phi = context_feature_vector(s[:, None], "quadratic")
        x = opt.ask(40, phi)
        target = c0 + np.outer(s, c1) + np.outer(s ** 2, c2)
        opt.tell(x, -np.sum((x - target) ** 2, axis=1), phi)
        if start is None:
            start = np.linalg.norm(grid_target, axis=1).min()
    err = np.linalg.norm(opt.mean_for(grid_phi) - grid_target, axis=1)
    assert start > 0.5
    assert err.max() < 0.05, err
    design = np.stack([np.ones_like(grid), grid], 1)
    lin = np.linalg.lstsq(design, grid_target, rcond=None)[0]
    assert np.linalg.norm(design @ lin - grid_target, axis=1).max() > 0.3


def test_context_features():
    s = np.array([[2.0, -3.0]])
    np.testing.assert_array_equal(context_feature_vector(s, "quadratic"), [[2, -3, 4, -6, 9]])
    np.testing.assert_array_equal(context_feature_vector(s, "linear"), s)
    with pytest.raises(ValueError, match="context_features"):
        context_feature_vector(s, "cubic")


def test_wrapper_exposes_the_context_and_whitens_around_the_conditioned_mean(contextual):
    policy, _ = contextual
    env = EpisodicWeightSpace(gym.make(ENV_ID, **policy.env_kwargs), policy, n_components=8)
    assert env.observation_space.shape == (1,) and env.action_space.shape == (8,)
    obs, _ = env.reset(seed=5)
    goal = env._task_obs["desired_goal"]
    assert TABLE_ANGLE_RANGE[0] <= goal[0] <= TABLE_ANGLE_RANGE[1] and goal[1] == 1.5
    np.testing.assert_allclose(obs, [goal[0]], rtol=1e-6)
    np.testing.assert_array_equal(env.context, [goal[0]])
    cond = policy.promp.gain @ np.array([goal[0], goal[0] ** 2]) + policy.promp.offset
    np.testing.assert_allclose(env.weights(np.zeros(8)), cond, rtol=0, atol=1e-12)
    # the 8 principal directions span the conditioned covariance (rank 8: 10 demos - 2 coefficients)
    b = env.chol
    vals = np.linalg.eigvalsh(policy.promp.weight_cov)[::-1]
    np.testing.assert_allclose(np.sum(b ** 2), vals[:8].sum(), rtol=1e-9)
    assert vals[8] < 1e-3 * vals[7]
    a = np.random.default_rng(0).standard_normal(8)
    np.testing.assert_allclose(env.action_of(env.weights(a)), a, atol=1e-8)
    # another context moves the mean along the context map
    np.testing.assert_allclose(env.weights(a, context=[10.0]) - env.weights(a, context=[0.0]),
                               policy.promp.gain @ [10.0, 100.0], atol=1e-12)
    with pytest.raises(ValueError, match="n_components"):
        EpisodicWeightSpace(gym.make(ENV_ID, **policy.env_kwargs), policy, n_components=0)


def test_policy_predicts_from_dict_observations_single_and_batched(contextual):
    """Batched dict observations give the per-environment actions of single ones (deterministic)."""
    policy, _ = contextual
    envs = [gym.make(ENV_ID, **policy.env_kwargs) for _ in range(2)]
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, (1, 2))]
    assert obs[0]["desired_goal"][0] != obs[1]["desired_goal"][0]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    acts, state = policy.predict(batch, None, episode_start=np.array([True, True]), deterministic=True)
    assert acts.shape == (2, 7)
    np.testing.assert_array_equal(state[0], [1, 1])
    for i in range(2):
        single, st = policy.predict(obs[i], None, deterministic=True)
        assert single.shape == (7,)
        np.testing.assert_allclose(single, acts[i], rtol=0, atol=1e-12)
    # the targets differ, so the conditioned primitives (and their first actions) differ
    assert not np.allclose(acts[0], acts[1])
    with pytest.raises(ValueError, match="observation"):
        policy.predict(np.zeros(19))
    with pytest.raises(ValueError, match="lacks the keys"):
        policy.predict({"observation": obs[0]["observation"]})


def test_contextual_policy_rejects_bad_arguments(contextual):
    policy, _ = contextual
    p = policy.promp
    with pytest.raises(ValueError, match="context_dims"):
        ProMPPolicy(p, ENV_ID, context_dims=(5,), context_features="quadratic")
    with pytest.raises(ValueError, match="context_features"):
        ProMPPolicy(p, ENV_ID, context_dims=(0,), context_features="cubic")
    with pytest.raises(ValueError, match="2 context inputs"):
        ProMPPolicy(p, ENV_ID, context_dims=(0,), context_features="linear")
    with pytest.raises(TypeError, match="desired_goal"):
        ProMPPolicy(p, "promp_gym/ViaPoint-v0", context_dims=(0,), context_features="quadratic")


def test_the_context_is_read_from_the_goal_components_named(contextual):
    """``context_dims`` picks the goal's components: (1,) reads the distance, not the angle (every other
    test uses (0,), where reading the first components would agree)."""
    policy, _ = contextual
    by_distance = ProMPPolicy(policy.promp, ENV_ID, context_dims=(1,), context_features="quadratic",
                              env_kwargs=FAST)
    goal = {"desired_goal": np.array([[10.0, 1.5], [-5.0, 1.2]])}
    np.testing.assert_array_equal(by_distance.context_from_observation(goal), [[1.5], [1.2]])
    np.testing.assert_array_equal(policy.context_from_observation(goal), [[10.0], [-5.0]])


def test_contextual_policy_takes_its_controller_settings_as_the_other_policies_do(contextual):
    """``horizon`` overrides the env's (it clashed with the env's at the first predict), and a
    misspelt setting fails at construction, not at the first predict of an episode."""
    policy, _ = contextual
    kw = dict(env_kwargs=FAST, context_dims=policy.context_dims, context_features=policy.context_features)
    short = ProMPPolicy(policy.promp, ENV_ID, horizon=50, seed=0, **kw)
    env = gym.make(ENV_ID, **FAST)
    obs, _ = env.reset(seed=3)
    short.predict(obs, episode_start=np.array([True]), deterministic=True)
    assert short._controllers[0].horizon == 50
    with pytest.raises(TypeError, match=r"controller settings \['regularisation'\] are not arguments"):
        ProMPPolicy(policy.promp, ENV_ID, regularisation=(1e-5, 1e-3), **kw)


def test_contextual_policy_file_round_trip(contextual, tmp_path):
    """Save/load keeps the context map, the context settings and the env arguments; a file
    missing the context map fails with a clear error."""
    policy, _ = contextual
    path = str(tmp_path / "ctx.npz")
    policy.save(path, metadata={"note": "x"})
    meta = ProMPPolicy.read_metadata(path)
    assert meta["format_version"] == 3 and meta["context"] == {"dims": [0], "features": "quadratic"}
    loaded = ProMPPolicy.load(path)
    assert loaded.contextual and loaded.context_dims == (0,) and loaded.context_features == "quadratic"
    np.testing.assert_array_equal(loaded.promp.gain, policy.promp.gain)
    np.testing.assert_array_equal(loaded.promp.offset, policy.promp.offset)
    # ContextualProMP re-symmetrises (nearest SPD) the covariance it is given: equal to round-off
    np.testing.assert_allclose(loaded.promp.weight_cov, policy.promp.weight_cov, rtol=1e-10, atol=1e-18)
    assert loaded.metadata["note"] == "x" and loaded.env_kwargs["max_settle_time"] == 0.3
    with np.load(path) as data:
        np.savez(tmp_path / "broken.npz", metadata=data["metadata"], weight_cov=data["weight_cov"])
    with pytest.raises(ValueError, match="context_gain"):
        ProMPPolicy.load(str(tmp_path / "broken.npz"))


def test_refine_rejects_bad_contextual_arguments(contextual):
    policy, _ = contextual
    for kwargs, word in (({"n_components": 0}, "n_components"), ({"common_random_numbers": True}, "common_random_numbers"),
                         ({"initial_std": -1.0}, "initial_std"), ({"batch_size": 1}, "batch_size"),
                         ({"eval_episodes": 0}, "eval_episodes"),
                         ({"optimizer_kwargs": {"n_context": 3}}, "n_context")):
        with pytest.raises(ValueError, match=word):
            refine(policy, algorithm="contextual_reps", episodes=4, progress=False, **kwargs)
    with pytest.raises(ValueError, match="algorithm must be 'contextual_reps'"):
        refine(policy, algorithm="reps", episodes=4, progress=False)


def test_refine_rejects_contextual_settings_for_other_algorithms():
    from promp_gym import ProMP, collect_demonstrations
    demos = collect_demonstrations("promp_gym/ViaPoint-v0", n=10, seed=0)
    plain = ProMPPolicy(ProMP.fit(demos, n_basis=10), "promp_gym/ViaPoint-v0")
    with pytest.raises(ValueError, match=r"n_components must be None or an integer in \[1, 10\], got 0"):
        refine(plain, algorithm="reps", episodes=4, progress=False, n_components=0)
    with pytest.raises(ValueError, match="initial_std applies to algorithm='contextual_reps' only"):
        refine(plain, algorithm="reps", episodes=4, progress=False, initial_std=1.0)
    with pytest.raises(ValueError, match="contextual policy"):
        refine(plain, algorithm="contextual_reps", episodes=4, progress=False)


def test_contextual_refine_resumes_identically_and_evaluates_before_training(contextual, tmp_path):
    """Seed 3, 3 updates of 2 episodes, 2 evaluation targets: the run interrupted after 2 updates (with
    2 worker processes) and resumed has exactly the uninterrupted run's curve and refined context map."""
    policy, _ = contextual
    kw = dict(algorithm="contextual_reps", episodes=6, batch_size=2, eval_every=1, eval_episodes=2, seed=3,
              n_components=8, checkpoint_every=1, progress=False)
    full = refine(policy, out_dir=str(tmp_path / "full"), **kw)
    assert [c["episodes"] for c in full.curve] == [0, 2, 4, 6]
    assert full.curve[0]["batch_return"] is None and full.curve[0]["eval_success"] is not None
    assert all(len(c["eval_successes"]) == 2 for c in full.curve)
    # the evaluation targets are the env's draws over the table range, distinct per episode
    ctx = np.array(full.provenance["eval_contexts"])[:, 0]
    assert ctx.shape == (2,) and ctx[0] != ctx[1] and np.all(np.abs(ctx) <= 30)
    refine(policy, out_dir=str(tmp_path / "part"), stop_iteration=2, n_envs=2, **kw)
    assert load_state(str(tmp_path / "part" / "checkpoint.npz"))["iteration"] == 2
    resumed = refine(policy, out_dir=str(tmp_path / "part"), resume=True, **kw)
    assert resumed.curve == full.curve
    np.testing.assert_array_equal(resumed.policy.promp.gain, full.policy.promp.gain)
    np.testing.assert_array_equal(resumed.policy.promp.offset, full.policy.promp.offset)
    assert resumed.policy.contextual and resumed.policy.context_features == "quadratic"
    # the refined map moved away from the conditioned ProMP
    assert not np.allclose(full.policy.promp.offset, policy.promp.offset)
    assert (tmp_path / "part" / "curve.png").exists()
    with pytest.raises(ValueError, match="other settings"):
        refine(policy, out_dir=str(tmp_path / "part"), resume=True, **{**kw, "seed": 4})


def test_wilson_interval_matches_known_values():
    """Reference values of the Wilson score interval (z = 1.96), tolerance 5e-4."""
    np.testing.assert_allclose(wilson_interval(0, 10), (0.0, 0.2775), atol=5e-4)
    np.testing.assert_allclose(wilson_interval(5, 10), (0.2366, 0.7634), atol=5e-4)
    np.testing.assert_allclose(wilson_interval(95, 100), (0.8883, 0.9785), atol=5e-4)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
