"""The training loop: improvement, identical resume, workers, blow-ups, kill-safety (issue 3)."""
import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import promp_gym
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import refine
from promp_gym import policy as policy_module
from promp_gym.rl import wrapper as wrapper_module
from promp_gym.rl.checkpoint import load_state

ENV_ID = "promp_gym/ViaPoint-v0"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def imitation():
    """Imperfect demonstrations: the demonstrator aims 0.1 above both via-points."""
    demos = promp_gym.collect_demonstrations(ENV_ID, n=100, seed=0, demonstrator_kwargs={"bias": 0.1})
    return ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=20, width_factor=1.5), ENV_ID, seed=0)


def _curve_numbers(curve):
    return [(c["episodes"], c["batch_return"], c["eval_success"], c["eval_return"]) for c in curve]


@pytest.mark.parametrize("algorithm", ["power", "reps", "cmaes"])
def test_refinement_improves_the_imperfect_imitation(imitation, algorithm):
    result = refine(imitation, algorithm=algorithm, episodes=200, seed=1, eval_every=100, eval_episodes=30,
                    progress=False)
    first = np.mean([c["batch_return"] for c in result.curve[:2]])
    last = np.mean([c["batch_return"] for c in result.curve[-2:]])
    assert last > first, (algorithm, first, last)
    assert result.provenance["episodes_used"] >= 200
    assert result.policy.metadata["training"]["refinement"]["algorithm"] == algorithm


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_the_refined_policy_is_the_mean_the_loop_evaluated_at_any_action_scale(imitation, scale):
    """The loop runs the optimiser's whitened mean m as the action m / scale; the refined policy is
    mu_w + L m (it was mu_w + L (scale m) for scale != 1), so its evaluation on the loop's own
    evaluation episodes repeats the curve's last row."""
    from promp_gym.rl.refine import EVAL_STREAM, episode_seed
    from promp_gym.rl.wrapper import whitening_factor

    result = refine(imitation, algorithm="power", episodes=40, seed=1, eval_every=100, eval_episodes=4,
                    progress=False, action_scale=scale)
    chol = whitening_factor(imitation.promp.weight_cov)[0]
    offset = np.linalg.solve(chol, result.policy.promp.weight_mean - imitation.promp.weight_mean)
    assert np.linalg.norm(offset) == pytest.approx(result.provenance["mean_offset_whitened"], rel=1e-9)
    last = result.curve[-1]
    env = promp_gym.rl.EpisodicWeightSpace(ENV_ID, result.policy)
    returns = []
    for k in range(4):
        env.reset(seed=episode_seed(1, EVAL_STREAM, k))
        returns.append(env.step(np.zeros(env.action_space.shape, dtype=np.float32))[1])
    assert np.mean(returns) == pytest.approx(last["eval_return"], rel=1e-9)


def _recorded_rollout_seeds(monkeypatch, imitation, **kwargs):
    """The reset seeds of every batch the loop ran, in order (training batches, then evaluations)."""
    import importlib

    loop = importlib.import_module("promp_gym.rl.refine")
    real, batches = loop._run_rollouts, []

    def recording(env, actions, seeds):
        batches.append([int(s) for s in seeds])
        return real(env, actions, seeds)

    monkeypatch.setattr(loop, "_run_rollouts", recording)
    refine(imitation, algorithm="power", episodes=20, seed=1, eval_every=100, eval_episodes=2, progress=False,
           **kwargs)
    return batches


def test_common_random_numbers_share_one_task_seed_per_batch_by_default(imitation, monkeypatch):
    """PEGASUS (the default): all rollouts of an iteration reset with ``episode_seed(seed, i, 0)``, and
    the iterations differ; ``common_random_numbers=False`` gives rollout ``j`` its own
    ``episode_seed(seed, i, j)``.  The evaluation episodes keep their own stream either way."""
    from promp_gym.rl.refine import EVAL_STREAM, episode_seed

    evals = [episode_seed(1, EVAL_STREAM, k) for k in range(2)]
    common = _recorded_rollout_seeds(monkeypatch, imitation)
    assert common == [[episode_seed(1, 0, 0)] * 10, [episode_seed(1, 1, 0)] * 10, evals]
    assert common[0][0] != common[1][0]
    own = _recorded_rollout_seeds(monkeypatch, imitation, common_random_numbers=False)
    assert own == [[episode_seed(1, i, j) for j in range(10)] for i in range(2)] + [evals]
    assert len(set(own[0] + own[1])) == 20


@pytest.mark.parametrize("start", ["imitation", "random"])
def test_the_search_starts_where_start_says(imitation, monkeypatch, start):
    """``start="imitation"``: the optimiser starts at 0 (the imitation mean, whitened); ``"random"``: at
    the documented draw ``N(0, I)`` from the generator seeded ``episode_seed(seed, 7_000_001)``, a
    different draw for another seed; sigma 1 for both."""
    from promp_gym.rl import optimizers
    from promp_gym.rl.refine import episode_seed

    real, starts = optimizers.make_optimizer, []

    def recording(name, dim, mean=None, sigma=1.0, seed=None, **kwargs):
        starts.append((np.array(mean, dtype=float), sigma))
        return real(name, dim, mean=mean, sigma=sigma, seed=seed, **kwargs)

    monkeypatch.setattr(optimizers, "make_optimizer", recording)
    for seed in (1, 2):
        refine(imitation, algorithm="power", episodes=10, seed=seed, eval_every=100, eval_episodes=1,
               progress=False, start=start)
    dim = imitation.promp.dim
    for (mean, sigma), seed in zip(starts, (1, 2)):
        expected = (np.zeros(dim) if start == "imitation" else
                    np.random.default_rng(episode_seed(seed, 7_000_001)).standard_normal(dim))
        np.testing.assert_array_equal(mean, expected)
        assert sigma == 1.0
    if start == "random":
        assert not np.array_equal(starts[0][0], starts[1][0])


def test_cmaes_takes_batch_size_as_its_population(imitation):
    result = refine(imitation, algorithm="cmaes", episodes=24, batch_size=12, seed=1, eval_every=100,
                    eval_episodes=2, progress=False)
    assert result.provenance["popsize"] == 12 and result.provenance["episodes_used"] == 24
    with pytest.raises(ValueError, match="batch_size=12 and optimizer_kwargs popsize=8 disagree"):
        refine(imitation, algorithm="cmaes", episodes=24, batch_size=12, optimizer_kwargs={"popsize": 8},
               progress=False)


def test_refined_policy_keeps_how_its_imitation_was_made(tmp_path):
    """Nothing of the input policy's record is lost: its fit, through two refinements and a file."""
    demos = promp_gym.collect_demonstrations(ENV_ID, n=30, seed=0, demonstrator_kwargs={"bias": 0.1})
    fit = {"method": "imitation", "demonstrations": 30, "demo_seed": 0, "fit": {"n_basis": 10},
           "command": "a fit command"}
    policy = ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=10), ENV_ID, seed=0,
                         metadata={"training": fit, "success_rate": 0.5})
    once = refine(policy, algorithm="power", episodes=20, seed=1, eval_every=100, eval_episodes=2, progress=False)
    record = once.policy.metadata["training"]
    assert record["method"] == "imitation+rl" and record["fit"] == {"n_basis": 10}
    assert record["demonstrations"] == 30 and record["input_command"] == "a fit command"
    assert "command" not in record and "success_rate" not in once.policy.metadata  # not the refined policy's
    assert record["refinement"]["episodes_used"] == 20 and record["refinement"]["seed"] == 1
    twice = refine(once.policy, algorithm="cmaes", episodes=20, seed=2, eval_every=100, eval_episodes=2,
                   progress=False)
    path = tmp_path / "twice.npz"
    twice.policy.save(path)
    record = ProMPPolicy.load(path).metadata["training"]
    assert record["method"] == "imitation+rl" and record["fit"] == {"n_basis": 10}
    assert record["refinement"]["algorithm"] == "cmaes"
    assert [r["algorithm"] for r in record["earlier_refinements"]] == ["power"]


def test_resume_continues_identically(imitation, tmp_path):
    full = refine(imitation, algorithm="power", episodes=60, seed=2, eval_every=2, eval_episodes=5,
                  checkpoint_every=1, progress=False, out_dir=str(tmp_path / "full"))
    part = tmp_path / "part"
    refine(imitation, algorithm="power", episodes=60, seed=2, eval_every=2, eval_episodes=5, checkpoint_every=1,
           progress=False, out_dir=str(part), stop_iteration=3)
    assert load_state(str(part / "checkpoint.npz"))["iteration"] == 3
    resumed = refine(imitation, algorithm="power", episodes=60, seed=2, eval_every=2, eval_episodes=5,
                     checkpoint_every=1, progress=False, out_dir=str(part), resume=True)
    assert _curve_numbers(resumed.curve) == _curve_numbers(full.curve)
    np.testing.assert_array_equal(resumed.policy.promp.weight_mean, full.policy.promp.weight_mean)
    saved = json.loads((part / "curve.json").read_text())
    assert len(saved) == len(full.curve)
    assert (part / "curve.png").exists()
    with pytest.raises(ValueError, match=r"other settings \(episodes: checkpoint 60, now 80; eval_episodes: "
                                         r"checkpoint 5, now 20; eval_every: checkpoint 2, now 5\); resume=True "
                                         r"continues the same run"):
        refine(imitation, algorithm="power", episodes=80, seed=2, progress=False, out_dir=str(part), resume=True)


def test_resume_refuses_another_policy_or_task_and_tampered_progress(imitation, tmp_path):
    """The checkpoint records what it was trained on (the policy's weights and bases, its task arguments
    and controller settings): resuming with another policy, a variant of the task or other controller
    settings is refused before any rollout, as is a checkpoint whose progress counters were edited."""
    from promp_gym.rl.checkpoint import save_state

    kw = dict(algorithm="power", episodes=40, batch_size=10, seed=0, eval_every=1, eval_episodes=2,
              checkpoint_every=1, progress=False, out_dir=str(tmp_path / "run"))
    refine(imitation, stop_iteration=2, **kw)
    moved = promp_gym.ProMP(imitation.promp.basis, 1, imitation.promp.weight_mean + 0.01, imitation.promp.weight_cov,
                            imitation.promp.duration)
    others = [ProMPPolicy(moved, ENV_ID, seed=0),
              ProMPPolicy(imitation.promp, ENV_ID, env_kwargs={"via_points": ((0.4, 0.2), (0.7, 0.9))}, seed=0),
              ProMPPolicy(imitation.promp, ENV_ID, regularization=(1e-4, 1e-3), seed=0)]
    for other in others:
        with pytest.raises(ValueError, match="written for another policy or task"):
            refine(other, resume=True, **kw)
    ckpt = str(tmp_path / "run" / "checkpoint.npz")
    state = load_state(ckpt)
    assert state["iteration"] == 2 and len(state["curve"]) == 2
    for key, value, message in (("iteration", 1000, "does not fit a run of 4 iterations"),
                                ("iteration", -5, "'iteration' must be a non-negative integer"),
                                ("episodes_used", None, "'episodes_used' must be a non-negative integer"),
                                ("curve", "x", "'curve' must be a list of rows")):
        save_state(ckpt, {**state, key: value})
        with pytest.raises(ValueError, match=message):
            refine(imitation, resume=True, **kw)
    nan_mean = {**state["optimizer"], "mean": np.full_like(state["optimizer"]["mean"], np.nan)}
    save_state(ckpt, {**state, "optimizer": nan_mean})
    with pytest.raises(ValueError, match=r"optimiser state cannot be resumed: state\['mean'\] has NaN"):
        refine(imitation, resume=True, **kw)
    save_state(ckpt, state)
    assert refine(imitation, resume=True, **kw).provenance["iterations"] == 4


@pytest.fixture(scope="module")
def checkpointed_run(imitation, tmp_path_factory):
    """Three iterations of 10 episodes, each evaluated, checkpointed every 2nd iteration (and at the end)."""
    out = tmp_path_factory.mktemp("checkpointed")
    result = refine(imitation, algorithm="power", episodes=30, batch_size=10, seed=1, eval_every=1, eval_episodes=2,
                    checkpoint_every=2, progress=False, out_dir=str(out))
    return result, out


def test_a_finished_run_checkpoints_its_last_iteration(checkpointed_run):
    """With 3 iterations and checkpoint_every=2 the checkpoint stayed at iteration 2, without the last batch."""
    result, out = checkpointed_run
    state = load_state(str(out / "checkpoint.npz"))
    assert state["iteration"] == 3 and state["episodes_used"] == 30
    assert state["curve"] == result.curve


def test_curve_rows_are_labelled_with_their_iteration_and_the_episodes_run_so_far(checkpointed_run):
    """Row i (from 1) is iteration i after i batches of 10 episodes, its own included; an off-by-one shifted it."""
    result, out = checkpointed_run
    assert [(c["iteration"], c["episodes"]) for c in result.curve] == [(1, 10), (2, 20), (3, 30)]
    assert json.loads((out / "curve.json").read_text()) == result.curve


def test_the_run_stops_at_the_first_evaluation_that_reaches_the_target(monkeypatch):
    """``target_success=1.0`` never stopped a run: an evaluation at 100 % success did not count as reaching it."""
    demos = promp_gym.collect_demonstrations(ENV_ID, n=60, seed=11)   # unbiased: 2 of 2 evaluations succeed
    policy = ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=20, width_factor=1.5), ENV_ID, seed=0)
    result = refine(policy, algorithm="power", episodes=50, batch_size=10, seed=1, eval_every=1, eval_episodes=2,
                    progress=False, target_success=1.0)
    assert [c["eval_success"] for c in result.curve] == [1.0]
    assert result.provenance["iterations"] == 1 and result.provenance["episodes_used"] == 10


def test_earlier_refinements_are_listed_oldest_first():
    """After three refinements in a row, ``earlier_refinements`` listed the second before the first."""
    demos = promp_gym.collect_demonstrations(ENV_ID, n=30, seed=0, demonstrator_kwargs={"bias": 0.1})
    policy = ProMPPolicy(promp_gym.ProMP.fit(demos, n_basis=10), ENV_ID, seed=0)
    for seed in (1, 2, 3):
        policy = refine(policy, algorithm="power", episodes=10, seed=seed, eval_every=100, eval_episodes=1,
                        progress=False).policy
    record = policy.metadata["training"]
    assert [r["seed"] for r in record["earlier_refinements"]] == [1, 2] and record["refinement"]["seed"] == 3


def test_the_provenance_records_the_number_of_worker_processes(imitation):
    """``provenance["n_envs"]`` (and the refined policy's record of it) was missing for the ask/tell optimisers."""
    result = refine(imitation, algorithm="power", episodes=10, seed=1, eval_every=100, eval_episodes=2,
                    progress=False, n_envs=2)
    assert result.provenance["n_envs"] == 2
    assert result.policy.metadata["training"]["refinement"]["n_envs"] == 2


def test_a_curve_write_that_fails_leaves_the_previous_curve_json(imitation, tmp_path, monkeypatch):
    """A resumed run whose curve.json could not be written (here: its text) left an empty, unreadable file."""
    kw = dict(algorithm="power", episodes=20, batch_size=10, seed=1, eval_every=1, eval_episodes=2,
              checkpoint_every=1, progress=False, out_dir=str(tmp_path))
    first = refine(imitation, stop_iteration=1, **kw)
    real = json.dumps

    def failing(obj, *args, **kwargs):
        if isinstance(obj, list):     # the curve; the checkpoint's header is a dict
            raise OSError("disk full")
        return real(obj, *args, **kwargs)

    monkeypatch.setattr(json, "dumps", failing)
    with pytest.raises(OSError, match="disk full"):
        refine(imitation, resume=True, **kw)
    monkeypatch.undo()
    assert json.loads((tmp_path / "curve.json").read_text()) == first.curve


def test_two_workers_give_the_same_numbers_as_one(imitation):
    one = refine(imitation, algorithm="reps", episodes=40, seed=3, eval_every=2, eval_episodes=4, progress=False)
    two = refine(imitation, algorithm="reps", episodes=40, seed=3, eval_every=2, eval_episodes=4, progress=False,
                 n_envs=2)
    assert _curve_numbers(one.curve) == _curve_numbers(two.curve)


def test_blown_up_rollouts_are_penalised_recorded_and_training_goes_on(imitation, monkeypatch):
    real = policy_module.ModelBasedController
    chol, _ = wrapper_module.whitening_factor(imitation.promp.weight_cov)
    dim = imitation.promp.dim

    def fragile(distribution, *args, **kwargs):
        # a rollout whose whitened weights lie outside the sphere of radius sqrt(dim) "blows
        # up" -- about half of the draws from N(0, I)
        a = np.linalg.solve(chol, distribution.weight_mean - imitation.promp.weight_mean)
        if np.linalg.norm(a) > np.sqrt(dim):
            raise np.linalg.LinAlgError("simulated blow-up")
        return real(distribution, *args, **kwargs)

    monkeypatch.setattr(policy_module, "ModelBasedController", fragile)
    result = refine(imitation, algorithm="power", episodes=50, seed=4, eval_every=5, eval_episodes=3,
                    progress=False, unstable_return=-1e7)
    assert result.provenance["unstable_rollouts"] > 0
    assert len(result.curve) == 5
    assert all(np.isfinite(c["batch_return"]) for c in result.curve)


def test_unstable_rollouts_counts_the_blow_ups_of_every_iteration(imitation, monkeypatch):
    """``unstable_rollouts`` was the last iteration's count of blown-up rollouts, not the run's."""
    real = policy_module.ModelBasedController
    chol, _ = wrapper_module.whitening_factor(imitation.promp.weight_cov)

    def fragile(distribution, *args, **kwargs):    # about half of the draws from N(0, I) blow up
        a = np.linalg.solve(chol, distribution.weight_mean - imitation.promp.weight_mean)
        if np.linalg.norm(a) > np.sqrt(len(a)):
            raise np.linalg.LinAlgError("simulated blow-up")
        return real(distribution, *args, **kwargs)

    monkeypatch.setattr(policy_module, "ModelBasedController", fragile)
    result = refine(imitation, algorithm="power", episodes=30, seed=4, eval_every=100, eval_episodes=1,
                    progress=False)
    per_row = [c["unstable"] for c in result.curve]
    assert len(per_row) == 3 and sum(per_row[:-1]) > 0
    assert result.provenance["unstable_rollouts"] == sum(per_row)


def test_ppo_on_weights_records_blown_up_rollouts_and_the_unnormalised_returns(imitation, monkeypatch):
    """PPO on weights counts blown-up rollouts like the other optimisers (it did not: its curve had
    ``unstable: 0`` whatever happened, and ``promp-gym train --algo ppo`` failed on the missing
    ``unstable_rollouts``), and its ``batch_return`` is the episodic env's reward, not the
    VecNormalize-scaled one: with about half the rollouts at -1e7 the batch mean is far below -1e6."""
    real = policy_module.ModelBasedController
    chol, _ = wrapper_module.whitening_factor(imitation.promp.weight_cov)

    def fragile(distribution, *args, **kwargs):
        a = np.linalg.solve(chol, distribution.weight_mean - imitation.promp.weight_mean)
        if a[0] > 0:     # about half of PPO's exploratory actions
            raise np.linalg.LinAlgError("simulated blow-up")
        return real(distribution, *args, **kwargs)

    monkeypatch.setattr(policy_module, "ModelBasedController", fragile)
    result = refine(imitation, algorithm="ppo", episodes=64, batch_size=32, seed=5, eval_every=1, eval_episodes=3,
                    progress=False, unstable_return=-1e7)
    rows = [c for c in result.curve if c["batch_return"] is not None]
    assert len(rows) == 2
    # one row per rollout, then the returned policy's evaluation at the last rollout's episode count
    assert len(result.curve) == result.provenance["iterations"] + 1 == 3
    assert result.curve[-1]["episodes"] == rows[-1]["episodes"] and result.curve[-1]["eval_success"] is not None
    assert result.provenance["unstable_rollouts"] == sum(c["unstable"] for c in rows) > 5
    assert all(c["batch_return"] < -1e6 and 0 <= c["batch_success"] <= 1 for c in rows)


def test_ppo_resume_continues_the_budget_and_keeps_the_curve(imitation, tmp_path):
    """A resumed PPO run trains only what is left of its budget and keeps the rows before the
    checkpoint; a finished run trains no further.  (It trained the whole budget again on top,
    overwrote the curve with the new rows only and never checked the settings.)  One PPO rollout is
    32 episodes; the interrupted run stops after its 2nd rollout (64 episodes plus the one step of
    one episode that ends SB3's learn())."""
    kw = dict(algorithm="ppo", episodes=128, batch_size=32, seed=3, eval_every=1, eval_episodes=3,
              checkpoint_every=1, progress=False)
    run = tmp_path / "run"
    part = refine(imitation, out_dir=str(run), stop_iteration=2, **kw)
    assert part.provenance["episodes_used"] == 65 and part.provenance["iterations"] == 2
    before = [c["episodes"] for c in load_state(str(run / "checkpoint.npz"))["curve"]]
    assert before == [32, 64]
    resumed = refine(imitation, out_dir=str(run), resume=True, **kw)
    assert resumed.provenance["episodes_used"] == 129
    assert [c["episodes"] for c in resumed.curve] == [32, 64, 97, 129, 129]   # the last row: the final evaluation
    assert len(json.loads((run / "curve.json").read_text())) == len(resumed.curve)
    again = refine(imitation, out_dir=str(run), resume=True, **kw)
    assert again.provenance["episodes_used"] == 129
    assert [c["episodes"] for c in again.curve] == [c["episodes"] for c in resumed.curve]
    np.testing.assert_array_equal(again.policy.promp.weight_mean, resumed.policy.promp.weight_mean)
    with pytest.raises(ValueError, match=r"other settings \(optimizer_kwargs: checkpoint \{\}, now \{'learning_rate'"):
        refine(imitation, out_dir=str(run), resume=True, optimizer_kwargs={"learning_rate": 0.1}, **kw)


@pytest.fixture(scope="module")
def resumed_ppo(imitation, tmp_path_factory):
    """A PPO run of two 32-episode rollouts, interrupted after the first and resumed to its end."""
    kw = dict(algorithm="ppo", episodes=64, batch_size=32, seed=3, eval_every=100, eval_episodes=1,
              checkpoint_every=1, progress=False, out_dir=str(tmp_path_factory.mktemp("ppo")))
    refine(imitation, stop_iteration=1, **kw)
    return refine(imitation, resume=True, **kw), kw


def test_a_resumed_ppo_run_numbers_its_rollouts_on_from_the_checkpoint(resumed_ppo):
    """A resumed PPO run counted its rollouts from 0 again: its curve repeated iteration 1 and its provenance
    had only the rollouts after the checkpoint."""
    resumed, _ = resumed_ppo
    assert [c["iteration"] for c in resumed.curve] == [1, 2, 3]   # the last row: the final evaluation
    assert resumed.provenance["iterations"] == 2


def test_resuming_a_finished_ppo_run_keeps_its_reward_statistics(imitation, resumed_ppo):
    """Resume dropped VecNormalize's running reward statistics: a finished run's checkpoint got fresh ones."""
    _, kw = resumed_ppo
    ckpt = os.path.join(kw["out_dir"], "checkpoint.npz")
    before = load_state(ckpt)["reward_stats"]
    assert before["count"] > 60
    refine(imitation, resume=True, **kw)
    after = load_state(ckpt)["reward_stats"]
    assert after.keys() == before.keys()
    for key in before:
        np.testing.assert_array_equal(after[key], before[key])


def test_ppo_with_two_workers_collects_batch_size_episodes_per_rollout(imitation):
    """With ``n_envs=2`` a PPO rollout was 2 x batch_size episodes: the budget was run in batches twice as large."""
    result = refine(imitation, algorithm="ppo", episodes=32, batch_size=32, seed=3, eval_every=100, eval_episodes=1,
                    progress=False, n_envs=2)
    assert result.provenance["popsize"] == 32
    assert [c["episodes"] for c in result.curve] == [32, 32]   # the rollout, then the final evaluation


@pytest.mark.parametrize("bad, message", [
    ({"eval_episodes": 0}, "eval_episodes must be a positive integer, got 0"),
    ({"eval_episodes": -2}, "eval_episodes must be a positive integer, got -2"),
    ({"batch_size": 0}, "batch_size must be a positive integer, got 0"),
    ({"batch_size": 1}, "batch_size must be >= 2"),
    ({"eval_every": 0}, "eval_every must be a positive integer, got 0"),
    ({"checkpoint_every": -1}, "checkpoint_every must be a positive integer, got -1"),
    ({"target_success": 5}, r"target_success must be None or a success rate in \[0, 1\], got 5"),
    ({"seed": None}, "seed must be a non-negative integer, got None"),
    ({"action_scale": 0.0}, "action_scale must be a positive number, got 0.0"),
    # raw int() errors without the argument's name, or silently run (10.0)
    ({"episodes": None}, "episodes must be a positive integer, got None"),
    ({"episodes": "abc"}, "episodes must be a positive integer, got 'abc'"),
    ({"episodes": float("nan")}, "episodes must be a positive integer, got nan"),
    ({"episodes": float("inf")}, "episodes must be a positive integer, got inf"),
    ({"episodes": 10.0}, "episodes must be a positive integer, got 10.0"),
    ({"n_envs": 1.0}, "n_envs must be a positive integer, got 1.0"),
    # resume="no" was true (it resumed); stop_iteration=-3 stopped after the first iteration
    ({"resume": "no", "out_dir": "unused"}, "resume must be True or False, got 'no'"),
    ({"stop_iteration": -3}, "stop_iteration must be a positive integer, got -3"),
])
def test_loop_settings_are_checked_before_training(imitation, bad, message):
    """Every algorithm checks the loop's settings (only the contextual path did: eval_episodes=0 gave
    NaN evaluations in the curve, batch_size=0 meant the default, seed=None a bare int() error)."""
    with pytest.raises(ValueError, match=message):
        refine(imitation, **{"algorithm": "reps", "episodes": 10, "progress": False, **bad})


def test_a_run_that_starts_over_or_replaces_a_checkpoint_says_so(imitation, tmp_path):
    """The CLI said both; the library did not: ``resume=True`` with a mistyped ``out_dir`` trained from
    scratch, and ``resume=False`` replaced a previous run's checkpoint, silently.  Both warn now; a
    resumed run with its checkpoint and a first run in a new folder do not."""
    from promp_gym.rl.refine import CheckpointWarning

    kw = dict(algorithm="power", episodes=20, batch_size=10, eval_every=1, eval_episodes=2, checkpoint_every=1,
              progress=False)
    run = str(tmp_path / "run")
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        refine(imitation, out_dir=run, stop_iteration=1, **kw)               # a new folder: nothing to say
    with pytest.warns(CheckpointWarning, match=r"a new run in .*run replaces its checkpoint and learning curve"):
        refine(imitation, out_dir=run, stop_iteration=1, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        refine(imitation, out_dir=run, resume=True, **kw)                   # continues it: nothing to say
    with pytest.warns(CheckpointWarning, match=r"resume=True: no checkpoint in .*elsewhere; starting a new run"):
        refine(imitation, out_dir=str(tmp_path / "elsewhere"), resume=True, stop_iteration=1, **kw)


def test_a_killed_training_run_leaves_a_loadable_checkpoint(tmp_path):
    out_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "promp_gym.cli", "train", "ViaPoint-v0", "--algo", "power", "--episodes", "100000",
           "--out-dir", str(out_dir), "--out", str(tmp_path / "p.npz"), "--no-progress", "--eval-episodes", "5"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckpt = out_dir / "checkpoint.npz"
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not ckpt.exists():
            time.sleep(0.2)
        assert ckpt.exists(), proc.stderr.read().decode()[-2000:] if proc.poll() is not None else "no checkpoint"
        # let it overwrite the checkpoint a few times, then kill it without warning
        first = load_state(str(ckpt))["iteration"]
        while time.time() < deadline and load_state(str(ckpt))["iteration"] < first + 3:
            time.sleep(0.05)
        time.sleep(np.random.default_rng(0).uniform(0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    state = load_state(str(ckpt))
    assert state["iteration"] >= first + 3 and len(state["curve"]) == state["iteration"]
    assert not (tmp_path / "p.npz").exists()
    leftovers = [p.name for p in out_dir.iterdir() if p.name not in ("checkpoint.npz", "curve.json", "curve.png")]
    assert all(name.startswith(".tmp-") or name.endswith(".tmp") or "tmp" in name for name in leftovers)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["power", "reps", "cmaes"])
def test_acceptance_95_percent_within_1000_episodes_median_over_5_seeds(algorithm):
    """Issue 3, acceptance 1 (about 1 min per algorithm): on the harder setting (the task's
    ``train`` settings), starting from the imitation policy, success of the mean >= 95% on 100
    evaluation episodes within 1000 training episodes; median over demonstration/RL seeds 1-5
    (seed 0 was the pilot that chose the PoWER settings)."""
    from promp_gym.evaluation import evaluate
    from promp_gym.tasks import TASKS

    cfg = TASKS[ENV_ID]["train"]
    first_hit = []
    for seed in range(1, 6):
        demos = promp_gym.collect_demonstrations(ENV_ID, n=200, seed=1000 * seed,
                                                 demonstrator_kwargs=cfg["demonstrator_kwargs"])
        fit = {k: v for k, v in TASKS[ENV_ID]["fit"].items() if k not in ("n_demos", "seed")}
        imitation = ProMPPolicy(promp_gym.ProMP.fit(demos, **fit), ENV_ID, seed=seed)
        result = refine(imitation, algorithm=algorithm, episodes=1000, seed=seed, eval_every=1, eval_episodes=100,
                        batch_size=cfg.get("batch_size", {}).get(algorithm),
                        optimizer_kwargs=cfg.get("optimizer_kwargs", {}).get(algorithm), progress=False,
                        target_success=0.95)
        hits = [c["episodes"] for c in result.curve if c["eval_success"] is not None and c["eval_success"] >= 0.95]
        if hits:  # confirm on 100 fresh episodes
            confirmed = evaluate(result.policy, n_episodes=100, seed=20_000_000 + seed)["success_rate"]
            first_hit.append(hits[0] if confirmed >= 0.9 else np.inf)
        else:
            first_hit.append(np.inf)
    assert np.median(first_hit) <= 1000, first_hit


def test_a_numpy_integer_n_components_is_recorded_as_an_int(imitation, tmp_path):
    """``n_components=np.int64(4)`` was accepted, trained, and then failed at the end (its provenance
    is JSON: "Object of type int64 is not JSON serializable"), and its checkpoint could not resume."""
    out = str(tmp_path / "run")
    kwargs = dict(algorithm="power", episodes=20, batch_size=10, eval_every=1, eval_episodes=2, progress=False,
                  seed=0, out_dir=out, checkpoint_every=1)
    result = refine(imitation, n_components=np.int64(4), stop_iteration=1, **kwargs)
    assert result.provenance["n_components"] == 4 and type(result.provenance["n_components"]) is int
    resumed = refine(imitation, n_components=np.int64(4), resume=True, **kwargs)
    whole = refine(imitation, n_components=4, **{**kwargs, "out_dir": str(tmp_path / "whole")})
    assert _curve_numbers(resumed.curve) == _curve_numbers(whole.curve)
    path = str(tmp_path / "refined.npz")
    resumed.policy.save(path)
    assert ProMPPolicy.load(path).metadata["training"]["refinement"]["n_components"] == 4
