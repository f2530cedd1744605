"""Contextual refinement (issue 5, point 5): ContextualREPS with context features, the contextual
ProMPPolicy on GoalEnv dict observations, EpisodicWeightSpace's context, refine's contextual path."""
import json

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
    # a batch whose goal lacks the batch axis: the message gives the shape wanted, not only the per-env one
    with pytest.raises(ValueError, match=r"observation\['desired_goal'\] must have shape \(2,\) per environment, so "
                                         r"\(2, 2\) like observation\['observation'\] \(\(2, \d+\)\), got \(2,\)"):
        policy.predict({**batch, "desired_goal": obs[0]["desired_goal"]})


def test_contextual_policy_rejects_bad_arguments(contextual):
    policy, _ = contextual
    p = policy.promp
    with pytest.raises(ValueError, match="context_dims"):
        ProMPPolicy(p, ENV_ID, context_dims=(5,), context_features="quadratic")
    for dims in ([True], "1", [0.0]):   # a mask read as index 1, text and floats taken as indices
        with pytest.raises(ValueError, match="context_dims must be distinct indices into desired_goal"):
            ProMPPolicy(p, ENV_ID, context_dims=dims, context_features="quadratic")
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
    env = gym.make(ENV_ID, **FAST)
    longer = env.unwrapped.horizon + 10     # (a horizon shorter than the episode is refused, tests/test_policy.py)
    stated = ProMPPolicy(policy.promp, ENV_ID, horizon=longer, seed=0, **kw)
    obs, _ = env.reset(seed=3)
    stated.predict(obs, episode_start=np.array([True]), deterministic=True)
    assert next(iter(stated._controllers.values())).horizon == longer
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
    # bit for bit: ContextualProMP projected the covariance it was given onto the SPD cone at every
    # construction, which moved it by round-off and a loaded policy's actions by up to 1e-8
    np.testing.assert_array_equal(loaded.promp.weight_cov, policy.promp.weight_cov)
    obs, _ = gym.make(ENV_ID, **policy.env_kwargs).reset(seed=4)
    for p in (policy, loaded):
        p.seed(7)
    first = policy.predict(obs, state=None, episode_start=np.array([True]))[0]
    again = loaded.predict(obs, state=None, episode_start=np.array([True]))[0]
    np.testing.assert_array_equal(first, again)
    loaded.save(str(tmp_path / "again.npz"), metadata={"note": "x"})
    with np.load(path) as a, np.load(str(tmp_path / "again.npz")) as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files if k != "metadata")
    assert loaded.metadata["note"] == "x" and loaded.env_kwargs["max_settle_time"] == 0.3
    with np.load(path) as data:
        np.savez(tmp_path / "broken.npz", metadata=data["metadata"], weight_cov=data["weight_cov"])
    with pytest.raises(ValueError, match="context_gain"):
        ProMPPolicy.load(str(tmp_path / "broken.npz"))
    # int() read dims [0.5] as (0,) (the constructor refuses 0.5) and "ab" with a message naming no field
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    for dims in ([0.5], "ab", [True]):
        edited = json.loads(str(arrays["metadata"]))
        edited["context"]["dims"] = dims
        np.savez(tmp_path / "dims.npz", **{**arrays, "metadata": np.array(json.dumps(edited))})
        with pytest.raises(ValueError, match=r"stores context dims .* not a list of integer indices"):
            ProMPPolicy.load(str(tmp_path / "dims.npz"))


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
    np.testing.assert_allclose(wilson_interval(5, 20), (0.1119, 0.4687), atol=1e-4)
    # at 0 or n successes the bound is exactly 0 or 1 (rounding left 3.5e-18 for 0 of 100)
    assert wilson_interval(0, 100)[0] == 0.0 and wilson_interval(100, 100)[1] == 1.0
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
    for args, name in (((2.5, 10), "successes must be a non-negative integer"), ((5, 10.5), "n must be a positive")):
        with pytest.raises(ValueError, match=name):    # (fractional counts gave an interval)
            wilson_interval(*args)


def test_each_episode_runs_the_primitive_conditioned_on_its_own_goal(contextual):
    """Found by mutation testing: nothing checked the actions of a contextual policy after the first
    step, so a controller kept from the previous episode or a time index stuck at 0 went unnoticed.
    Deterministic actions of 3 steps of an episode (goal of reset seed 1), then 2 steps of a new
    episode (seed 2, another goal) started with ``episode_start`` from the carried state: each is the
    model-based controller of ``promp_for_context(that goal)`` at that step (atol 1e-12)."""
    from promp_gym.control.model_based import ModelBasedController

    policy, _ = contextual
    env = gym.make(ENV_ID, **policy.env_kwargs)
    base = env.unwrapped
    state = None
    for seed, steps in ((1, 3), (2, 2)):
        obs, _ = env.reset(seed=seed)
        goal = obs["desired_goal"][list(policy.context_dims)]
        expected = ModelBasedController(policy.promp_for_context(goal), base.dynamics_model(),
                                        **{"horizon": base.horizon, **policy.controller_kwargs})
        for t in range(steps):
            act, state = policy.predict(obs, state, episode_start=np.array([t == 0]), deterministic=True)
            y = policy.observable_state({k: np.asarray(v, dtype=float)[None] for k, v in obs.items()})[0]
            np.testing.assert_allclose(act, expected.act(y, t, deterministic=True), rtol=0, atol=1e-12)
            assert state[0].tolist() == [t + 1]
            obs, *_ = env.step(act)


def test_a_context_of_several_goal_components(contextual):
    """``context_dims`` left out: the context is every component of the desired goal (angle and
    distance), and the weight-space env observes that 2-D context (the other tests use 1-D contexts,
    where reading the first component or a (1,)-shaped observation would pass)."""
    policy, _ = contextual
    both = ProMPPolicy(policy.promp, ENV_ID, context_features="linear", env_kwargs=policy.env_kwargs)
    assert both.context_dims == (0, 1)     # the quadratic fit's 2 gain columns serve as [angle, distance]
    goal = {"desired_goal": np.array([[10.0, 1.5], [-5.0, 1.2]])}
    np.testing.assert_array_equal(both.context_from_observation(goal), goal["desired_goal"])
    env = EpisodicWeightSpace(gym.make(ENV_ID, **policy.env_kwargs), both, n_components=8)
    assert env.observation_space.shape == (2,)
    obs, _ = env.reset(seed=4)
    np.testing.assert_allclose(obs, env._task_obs["desired_goal"], rtol=1e-6)
    assert obs in env.observation_space


def test_refinement_env_arguments_and_their_range():
    """``rl_env_kwargs``: target angles uniform over the range, the distance fixed at the one given;
    a range outside [-90, 90] degrees or empty is refused by name."""
    from promp_gym.experiments.hockey_rl import rl_env_kwargs

    assert rl_env_kwargs((-10, 25), distance=1.2, timestep=0.002) == {
        "goal_angle_range": (-10.0, 25.0), "goal_distance_range": (1.2, 1.2), "timestep": 0.002}
    for bad in ((10, 10), (20, -20), (-100, 0), (0, 95), (0, float("nan"))):
        with pytest.raises(ValueError, match="angle_range"):
            rl_env_kwargs(bad)
    # env arguments that replaced angle_range and distance silently (the rbf features kept angle_range)
    with pytest.raises(ValueError, match="goal_angle_range: set by angle_range and distance; pass those"):
        rl_env_kwargs((-10, 10), 1.5, goal_angle_range=(-30, 30))


@pytest.mark.parametrize("kwargs, match", [({"seed": 1.5}, "seed must be a non-negative integer, got 1.5"),
                                           ({"n_demos": -3}, "n_demos must be an integer >= 2, got -3"),
                                           ({"n_demos": 11}, "n_demos must be at most the angle set's 10"),
                                           ({"n_basis": 12.9}, "n_basis must be an integer >= 2, got 12.9")])
def test_the_conditioned_policy_refuses_a_float_seed_and_a_bad_demonstration_count(kwargs, match):
    # seed=1.5 ran as seed 1 (and recorded 1); n_demos=-3 fitted the first 7 demonstrations
    with pytest.raises(ValueError, match=match):
        conditioned_policy(**kwargs)


def test_the_conditioned_policy_takes_its_range_width_and_first_demonstrations(monkeypatch):
    """``conditioned_policy(angle_range, rbf_width, n_demos)``: the rbf centres span the range given
    (not the table's), with the width given; the fit is that of the first ``n_demos`` demonstrations
    of the seed's angle set, contexts and trajectories alike (the map checked at atol 1e-9 against a
    fit of those demonstrations; the set is recorded once and handed to the function)."""
    from promp_gym.core.promp import ContextualProMP
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.experiments import hockey_rl

    ds = collect_demonstration_sets(ENV_ID, names=["angle"], seed=0)["angle"]
    asked = []

    def recorded(env_id, names, seed):
        asked.append((env_id, names, seed))
        return {"angle": ds}

    monkeypatch.setattr(hockey_rl, "collect_demonstration_sets", recorded)
    policy, info = conditioned_policy(seed=0, context_features="rbf", angle_range=(-20, 20), rbf_width=0.5,
                                      n_demos=6, env_kwargs=FAST)
    assert asked == [(ENV_ID, ["angle"], 0)] and len(ds) == 10
    assert policy.context_feature_params == {"low": [-20.0], "high": [20.0], "n_centres": 7, "width": 0.5}
    assert policy.env_kwargs["goal_angle_range"] == (-20.0, 20.0)
    assert policy.metadata["demonstrations"] == {"set": "angle", "seed": 0, "n": 6}
    angles = [ep["infos"]["rest_angle"] for ep in ds.episodes[:6]]
    assert info["demo_angles"] == angles
    fit = ContextualProMP.fit(ds.positions()[:6], np.array(angles)[:, None], n_basis=policy.promp.basis.n_basis,
                              dt=ds.dt)
    np.testing.assert_allclose(policy.promp.gain[:, :1], fit.gain, rtol=0, atol=1e-9)
    np.testing.assert_allclose(policy.promp.offset, fit.offset, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(policy.promp.gain[:, 1:], 0.0)


def test_contextual_rollouts_and_evaluations_use_their_own_contexts(contextual, monkeypatch):
    """Found by mutation testing: the optimiser must be told each rollout's own context features (a
    shuffle credited returns to other targets), the evaluation rows must run the upper-level mean at
    the evaluation contexts, and the provenance's ``eval_contexts`` are contexts, not features.
    Seed 5, 2 updates of 2 episodes, 2 evaluation targets: ``tell`` gets phi(s) of the targets its
    rollouts reset to; the last row's evaluation returns are the refined policy's (its file's) returns
    at zero action on the evaluation seeds (rtol 1e-6; measured 2e-13: the weights agree to round-off,
    while the refinement moved these returns from -9.9/-7.7 to -6.9/-5.5)."""
    import importlib

    refine_module = importlib.import_module("promp_gym.rl.refine")   # (promp_gym.rl.refine is also the function)
    policy, _ = contextual
    told, ran = [], []
    tell, run = ContextualREPS.tell, refine_module._Runner.run

    def recording_tell(self, samples, returns, contexts=None):
        told.append(np.array(contexts))
        return tell(self, samples, returns, contexts=contexts)

    def recording_run(self, actions, seeds):
        ran.append(list(seeds))
        return run(self, actions, seeds)

    monkeypatch.setattr(ContextualREPS, "tell", recording_tell)
    monkeypatch.setattr(refine_module._Runner, "run", recording_run)
    res = refine(policy, algorithm="contextual_reps", episodes=4, batch_size=2, eval_every=2, eval_episodes=2,
                 seed=5, n_components=8, progress=False)
    probe = EpisodicWeightSpace(gym.make(ENV_ID, **policy.env_kwargs), policy, n_components=8)

    def contexts(seeds):
        rows = []
        for sd in seeds:
            probe.reset(seed=int(sd))
            rows.append(probe.context)
        return np.array(rows)

    eval_seeds = res.provenance["eval_seeds"]
    rollouts = [seeds for seeds in ran if seeds != eval_seeds]
    assert len(told) == len(rollouts) == 2
    for phi, seeds in zip(told, rollouts):
        np.testing.assert_array_equal(phi, context_feature_vector(contexts(seeds), "quadratic"))
    np.testing.assert_array_equal(res.provenance["eval_contexts"], contexts(eval_seeds))
    _assert_last_row_is_the_refined_policy(res, eval_seeds)


def _assert_last_row_is_the_refined_policy(res, eval_seeds):
    """The curve's last evaluation returns are those of the returned policy's mean on the same seeds."""
    refined = EpisodicWeightSpace(gym.make(ENV_ID, **res.policy.env_kwargs), res.policy, n_components=8)
    returns = []
    for sd in eval_seeds:
        refined.reset(seed=int(sd))
        returns.append(refined.step(np.zeros(8))[1])
    np.testing.assert_allclose(res.curve[-1]["eval_returns"], returns, rtol=1e-6)


def test_the_refined_contextual_policy_is_what_the_loop_evaluated_at_any_action_scale(contextual):
    """With ``action_scale=2`` the curve's evaluations ran twice the refined offset, not the returned policy."""
    policy, _ = contextual
    res = refine(policy, algorithm="contextual_reps", episodes=4, batch_size=2, eval_every=2, eval_episodes=2,
                 seed=5, n_components=8, progress=False, action_scale=2.0)
    _assert_last_row_is_the_refined_policy(res, res.provenance["eval_seeds"])


def test_a_contextual_run_evaluates_its_last_iteration(contextual):
    """With 3 updates and eval_every=2 the returned context map was never evaluated: the last row had none."""
    policy, _ = contextual
    res = refine(policy, algorithm="contextual_reps", episodes=6, batch_size=2, eval_every=2, eval_episodes=1,
                 seed=5, n_components=8, progress=False)
    assert [c["iteration"] for c in res.curve if c["eval_success"] is not None] == [0, 2, 3]


def _interleaved_and_solo(policy, make_env, seeds, steps):
    """Actions of two rollouts run step by step side by side through one policy (each with its own
    ``state``), and of each rollout run alone through a fresh copy of the policy."""
    import copy

    def solo(seed):
        p, env = copy.deepcopy(policy), make_env()
        obs, _ = env.reset(seed=seed)
        state, acts = None, []
        for _ in range(steps):
            a, state = p.predict(obs, state, deterministic=True)
            acts.append(a)
            obs, *_ = env.step(a)
        return np.array(acts)

    envs = [make_env() for _ in seeds]
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    states, acts = [None] * len(seeds), [[] for _ in seeds]
    for _ in range(steps):
        for k, e in enumerate(envs):
            a, states[k] = policy.predict(obs[k], states[k], deterministic=True)
            acts[k].append(a)
            obs[k], *_ = e.step(a)
    return [np.array(a) for a in acts], [solo(s) for s in seeds]


def test_two_rollouts_sharing_a_contextual_policy_each_run_their_own_context(contextual):
    """The controllers were cached per environment index: the second rollout's predict rebuilt index 0's
    controller for its own goal, and the first rollout then ran the primitive conditioned on the other
    goal (actions up to 31.6 off its solo run).  Cached per context now: both match their solo runs."""
    policy, _ = contextual
    together, alone = _interleaved_and_solo(policy, lambda: gym.make(ENV_ID, **FAST), seeds=(1, 2), steps=60)
    assert not np.allclose(alone[0], alone[1])             # two goals, two primitives
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a, b)
