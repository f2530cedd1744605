"""The pipelines behind ``promp-gym fit`` and ``train`` (``promp_gym.pipelines``) called from Python:
their BLAS threads, the commands they record, and how they take demonstration sets.  The command
line's own tests, which run these pipelines through ``main``, are in ``test_cli.py``."""
import os
import shlex

import numpy as np
import pytest

from promp_gym.demonstrations import DemonstrationSet, collect_demonstrations
from promp_gym.pipelines import fit_task, train_task
from promp_gym.policy import ProMPPolicy

SHIPPED = os.path.join(os.path.dirname(__file__), os.pardir, "policies", "ViaPoint-v0.npz")


def test_fit_and_train_run_blas_on_one_thread():
    """What makes the regenerated files independent of the number of cores: inside ``fit_task`` and
    ``train_task`` every BLAS library (numpy's and scipy's OpenBLAS) runs on one thread."""
    from threadpoolctl import threadpool_info

    from promp_gym.pipelines import _one_blas_thread

    seen = _one_blas_thread(lambda: [(i["prefix"], i["num_threads"]) for i in threadpool_info()
                                     if i["user_api"] == "blas"])()
    assert {p for p, _ in seen} >= {"libscipy_openblas"} and all(n == 1 for _, n in seen), seen
    for fn in (fit_task, train_task):
        assert fn.__wrapped__.__name__ == fn.__name__   # both go through _one_blas_thread


def test_a_recorded_command_is_one_shell_line_that_parses_back():
    """``recorded_command``: a list gives its flag once per element (``--demos`` is repeated, one file
    per primitive), None values are left out, and a path with a space is quoted, so that
    ``shlex.split`` gives back the arguments."""
    from promp_gym.pipelines import recorded_command

    line = recorded_command("fit", "promp_gym/BoxPushing-v1", [
        ("--demos", ["my demos/a.npz", "b.npz", "c.npz"]), ("--seed", None), ("--n-basis", 12)])
    assert shlex.split(line) == ["promp-gym", "fit", "promp_gym/BoxPushing-v1", "--demos", "my demos/a.npz",
                                 "--demos", "b.npz", "--demos", "c.npz", "--n-basis", "12"]


def test_the_default_train_run_records_the_shipped_refined_files_command():
    """The command a default ``promp-gym train ViaPoint-v0`` records (its algorithm and budget resolved,
    the default ``--eval-episodes`` left out) is the one the shipped refined file holds, options in the
    same order: so that run may replace that file at the default ``--out``, and any other may not."""
    from promp_gym.pipelines import train_budget, train_command
    from promp_gym.tasks import TASKS

    shipped = ProMPPolicy.read_metadata(os.path.join(os.path.dirname(SHIPPED), "ViaPoint-v0.refined.npz"))
    algo, episodes = train_budget(TASKS["promp_gym/ViaPoint-v0"]["train"], None, None)
    assert train_command("promp_gym/ViaPoint-v0", algo, episodes, 0, 100) == shipped["training"]["command"]
    assert train_command("promp_gym/ViaPoint-v0", algo, episodes, 0, 20).endswith(" --eval-episodes 20")


def test_merged_demonstrations_keep_their_order_and_one_task():
    """``merge_demonstrations``: the episodes of the sets in the order given, each set's recording
    arguments under ``merged``; sets of two tasks are refused."""
    from promp_gym.pipelines import merge_demonstrations

    a = collect_demonstrations("promp_gym/ViaPoint-v0", n=2, seed=0)
    b = collect_demonstrations("promp_gym/ViaPoint-v0", n=3, seed=1)
    merged = merge_demonstrations([a, b])
    assert merged.env_id == "promp_gym/ViaPoint-v0" and len(merged) == 5
    assert all(x is y for x, y in zip(merged.episodes, a.episodes + b.episodes))
    assert [m["seed"] for m in merged.metadata["merged"]] == [0, 1]
    other = DemonstrationSet(b.episodes, "promp_gym/QuadLinkViaPoint-v1", b.dt, b.n_dof, {})
    with pytest.raises(ValueError, match="one task"):
        merge_demonstrations([a, other])
    with pytest.raises(ValueError, match="non-empty"):
        merge_demonstrations([])


def test_a_demonstration_file_of_another_box_position_is_not_taken_for_the_set(tmp_path):
    """``fit BoxPushing-v1 --demos``: the sets differ by their env arguments (box at 2 m, at 3 m, no box),
    not by the demonstrator's, so a file recorded with the box at 3 m is refused as the 2-m set, and taken
    as the 3-m set, the second (one demonstration each)."""
    from promp_gym.pipelines import check_demonstration_files

    paths = {}
    for position in (2.0, 3.0):
        paths[position] = str(tmp_path / f"box_{position}.npz")
        collect_demonstrations("promp_gym/BoxPushing-v1", n=1, seed=0,
                               env_kwargs={"box_position": position}).save(paths[position])
    assert len(check_demonstration_files("promp_gym/BoxPushing-v1", [paths[2.0], paths[3.0]])) == 2   # box_2m, box_3m
    with pytest.raises(ValueError, match=r"box_3.0.npz: recorded with \{'env_kwargs': \{'box_position': 3.0\}"):
        check_demonstration_files("promp_gym/BoxPushing-v1", [paths[3.0]])


@pytest.mark.parametrize("kwargs, match", [
    ({"seed": 1.7}, "seed must be a non-negative integer or None, got 1.7"),    # ran as 1, recorded --seed 1.7
    ({"seed": True}, "seed must be a non-negative integer or None, got True"),
    ({"seed": "3"}, "seed must be a non-negative integer or None, got '3'"),
    ({"n_demos": 3.5}, "n_demos must be a positive integer, got 3.5"),          # ran 3, recorded --n-demos 3.5
    ({"n_demos": 0}, "n_demos must be a positive integer, got 0"),
    ({"eval_episodes": 0}, "eval_episodes must be a positive integer, got 0"),  # (failed after the fit)
])
def test_fit_task_checks_its_settings_before_anything_runs(kwargs, match, monkeypatch):
    import promp_gym.demonstrations as demonstrations

    def no_recording(*args, **kw):
        raise AssertionError("recorded demonstrations before checking the settings")

    monkeypatch.setattr(demonstrations, "collect_demonstrations", no_recording)
    with pytest.raises(ValueError, match=match):
        fit_task("promp_gym/ViaPoint-v0", **kwargs)


def test_fit_task_takes_its_seed():
    """``fit_task(seed=3)``: demonstrations of seed 3, evaluation seed 10,000,003, and the row is the
    evaluation of that policy with that seed (it was not checked that the seed was used)."""
    from promp_gym.evaluation import evaluate

    policy, row = fit_task("promp_gym/ViaPoint-v0", n_demos=8, eval_episodes=3, seed=3)
    assert policy.metadata["training"]["demo_seed"] == 3 and policy.metadata["eval_seed"] == 10_000_003
    assert row["mean_return"] == evaluate(policy, n_episodes=3, seed=10_000_003)["mean_return"]
    other, _ = fit_task("promp_gym/ViaPoint-v0", n_demos=8, eval_episodes=3, seed=4)
    assert not np.array_equal(other.promp.weight_mean, policy.promp.weight_mean)


def test_a_model_free_fit_keeps_the_sets_own_task_and_step():
    """Quad-link demonstrations fitted as BoxPushing-v1 got an empty force channel; a dt other than the
    set's own silently stretched the primitive (0.02 for a 0.01-s set: a 4-s primitive of 2-s episodes)."""
    from promp_gym.control.model_free import ModelFreeProMP
    from promp_gym.pipelines import fit_primitive

    demos = collect_demonstrations("promp_gym/QuadLinkViaPoint-v1", n=3, seed=0)
    with pytest.raises(ValueError, match="the demonstrations are of 'promp_gym/QuadLinkViaPoint-v1', not "
                                         "'promp_gym/BoxPushing-v1'"):
        fit_primitive(demos, "promp_gym/BoxPushing-v1", n_basis=5)
    with pytest.raises(ValueError, match=rf"dt=0.5: the demonstrations were recorded every {demos.dt:g} s"):
        ModelFreeProMP.fit(demos, dt=0.5, n_basis=5)
    assert ModelFreeProMP.fit(demos, dt=demos.dt, n_basis=5).dt == demos.dt


def test_build_model_free_policy_refuses_a_float_seed_before_recording():
    """seed=1.5 recorded the demonstrations of seed 1 (and recorded 1 as the seed)."""
    from promp_gym.pipelines import build_model_free_policy

    for seed in (1.5, True):
        with pytest.raises(ValueError, match="seed must be a non-negative integer or None"):
            build_model_free_policy("promp_gym/QuadLinkViaPoint-v1", seed=seed)


def test_fit_task_records_the_demonstrator_arguments_of_its_demonstrations():
    """Demonstrations of a biased demonstrator (``bias=0.1``) fitted with ``fit_task`` recorded no bias."""
    demos = collect_demonstrations("promp_gym/ViaPoint-v0", n=5, seed=0, demonstrator_kwargs={"bias": 0.1})
    policy, _ = fit_task("promp_gym/ViaPoint-v0", demos=demos, eval_episodes=2, n_basis=8)
    assert policy.metadata["training"]["demonstrator_kwargs"] == {"bias": 0.1}


def test_given_demonstration_sets_record_no_demo_seed():
    """Sets passed in carry their own seeds: recording the call's seed claimed it had recorded them."""
    from promp_gym.pipelines import build_model_free_policy

    demos = collect_demonstrations("promp_gym/QuadLinkViaPoint-v1", n=3, seed=50)
    policy, _, _, _ = build_model_free_policy("promp_gym/QuadLinkViaPoint-v1", demos=[demos], seed=4, n_basis=5)
    training = policy.metadata["training"]
    assert training["demo_seed"] is None and training["demonstration_sets"][0]["seed"] == 50


def test_build_model_free_policy_records_the_sets_of_its_seed():
    """``seed=3`` recorded the task's sets from the task's seed 0 and said 0 (set k is recorded from seed + 1000 k)."""
    from promp_gym.pipelines import build_model_free_policy

    policy, sets, _, seed = build_model_free_policy("promp_gym/QuadLinkViaPoint-v1", seed=3, n_basis=5)
    training = policy.metadata["training"]
    assert seed == 3 and training["demo_seed"] == 3
    assert [d.metadata["seed"] for d in sets] == [s["seed"] for s in training["demonstration_sets"]] == [3]
    from promp_gym.tasks import TASKS

    task_set = TASKS["promp_gym/QuadLinkViaPoint-v1"]["demonstration_sets"]["default"]
    recorded = collect_demonstrations("promp_gym/QuadLinkViaPoint-v1", n=1, seed=3,
                                      demonstrator_kwargs=task_set["demonstrator_kwargs"])
    np.testing.assert_array_equal(sets[0][0]["observations"], recorded[0]["observations"])


def test_a_default_fit_records_the_bare_command():
    """``fit_task`` with the default 100 evaluation episodes records the shipped file's command, no --eval-episodes."""
    policy, _ = fit_task("promp_gym/ViaPoint-v0", eval_episodes=100)
    assert policy.metadata["training"]["command"] == "promp-gym fit promp_gym/ViaPoint-v0"
    assert policy.metadata["training"]["command"] == ProMPPolicy.read_metadata(SHIPPED)["training"]["command"]


@pytest.fixture(scope="module")
def other_demonstrator_run():
    """A short ViaPoint-v0 train run (one batch) from a demonstrator of bias 0.05, not the task's 0.1."""
    return train_task("promp_gym/ViaPoint-v0", episodes=20, eval_episodes=2, progress=False,
                      demonstrator_kwargs={"bias": 0.05})


def test_train_task_records_the_demonstrator_arguments_it_was_given(other_demonstrator_run):
    """``train_task(demonstrator_kwargs={"bias": 0.05})`` recorded the task's bias 0.1 as the demonstrator's."""
    policy = other_demonstrator_run[0]
    assert policy.metadata["training"]["demonstrator_kwargs"] == {"bias": 0.05}


def test_a_train_run_of_another_demonstrator_records_no_command(other_demonstrator_run):
    """No ``promp-gym train`` line sets the demonstrator: such a run recorded a command that makes another file."""
    assert other_demonstrator_run[0].metadata["training"]["command"] is None


def test_the_imitation_row_of_a_train_run_is_evaluated_on_the_evaluation_seeds():
    """The "before" row was evaluated on reset seeds 0.. (the demonstrations' own), not ``EVAL_SEED_OFFSET + seed``."""
    from promp_gym.evaluation import evaluate
    from promp_gym.pipelines import EVAL_SEED_OFFSET, build_model_free_policy
    from promp_gym.tasks import TASKS

    env_id, seed = "promp_gym/QuadLinkViaPoint-v1", 2
    _, before, _, _ = train_task(env_id, episodes=8, eval_episodes=2, seed=seed, progress=False)
    fitted, _, _, _ = build_model_free_policy(env_id, seed=seed)
    imitation = ProMPPolicy(fitted.promp, env_id, controller="model_free", seed=seed,
                            env_kwargs=TASKS[env_id]["train"]["env_kwargs"], **fitted.controller_kwargs)
    want = evaluate(imitation, n_episodes=2, seed=EVAL_SEED_OFFSET + seed)
    assert before["mean_return"] == want["mean_return"] and before["success_rate"] == want["success_rate"]
