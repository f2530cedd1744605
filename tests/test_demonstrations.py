"""DemonstrationSet indexing: subsets are sets of the same task that remember where they came from."""
import re

import numpy as np
import pytest

import promp_gym
from promp_gym import ProMP
from promp_gym.pipelines import fit_task
from promp_gym.demonstrations import DemonstrationSet, collect_demonstration_sets
from promp_gym.evaluation import evaluate
from promp_gym.policy import ProMPPolicy


@pytest.fixture(scope="module")
def demos():
    return promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=12, seed=3)


def test_an_int_gives_the_episode_and_iteration_walks_them(demos):
    assert demos[4] is demos.episodes[4] and demos[-1] is demos.episodes[-1]
    assert [ep["observations"].shape for ep in demos] == [ep["observations"].shape for ep in demos.episodes]


@pytest.mark.parametrize("index", [slice(2, 9, 2), [7, 0, 3], [-1, 4, -12], np.arange(12) % 3 == 0])
def test_a_subset_is_a_set_of_those_episodes_and_fits_like_them(demos, index, tmp_path):
    picked = list(range(12))[index] if isinstance(index, slice) else (
        np.flatnonzero(index).tolist() if np.asarray(index).dtype == bool else [i % 12 for i in index])
    sub = demos[index]
    assert isinstance(sub, DemonstrationSet) and len(sub) == len(picked)
    assert (sub.env_id, sub.dt, sub.n_dof) == (demos.env_id, demos.dt, demos.n_dof)
    assert sub.metadata["selected"] == picked and sub.metadata["seed"] == demos.metadata["seed"]
    assert "selected" not in demos.metadata                   # the parent is left alone
    by_hand = ProMP.fit([demos.episodes[i]["observations"][:, :1] for i in picked], n_basis=8, dt=demos.dt)
    np.testing.assert_array_equal(ProMP.fit(sub, n_basis=8).weight_mean, by_hand.weight_mean)
    # a subset of a subset names episodes of the original recording, and survives a save
    sub2 = sub[[-1, 0]]
    assert sub2.metadata["selected"] == [picked[-1], picked[0]]
    sub2.save(str(tmp_path / "sub.npz"))
    back = DemonstrationSet.load(str(tmp_path / "sub.npz"))
    assert back.metadata["selected"] == [picked[-1], picked[0]]
    np.testing.assert_array_equal(back[0]["observations"], demos[picked[-1]]["observations"])


def test_a_policy_fitted_on_a_subset_records_it(demos):
    policy, _ = fit_task("promp_gym/ViaPoint-v0", demos=demos[:6], eval_episodes=5)
    assert policy.metadata["training"]["demo_selected"] == list(range(6))
    assert policy.metadata["training"]["demonstrations"] == 6
    full, _ = fit_task("promp_gym/ViaPoint-v0", demos=demos, eval_episodes=5)
    assert "demo_selected" not in full.metadata["training"]


def test_a_set_prints_as_one_line(demos):
    """``print(demos)`` printed every array of every episode (315,169 characters for 30 episodes)."""
    assert repr(demos) == (f"DemonstrationSet('promp_gym/ViaPoint-v0', {len(demos)} episodes of 100 steps, "
                           "dt=0.01, n_dof=1)")
    assert repr(demos[:2]).startswith("DemonstrationSet('promp_gym/ViaPoint-v0', 2 episodes")


@pytest.mark.parametrize("index, exc, match", [
    ([0, 12], IndexError, r"episode indices must lie in \[-12, 12\), got \[12\]"),
    (np.ones(5, dtype=bool), IndexError, r"boolean mask must have shape \(12,\)"),
    ([0.5], TypeError, "index must be an int, a slice"),
    ("a", TypeError, "index must be an int, a slice"),
])
def test_bad_indices_are_named(demos, index, exc, match):
    with pytest.raises(exc, match=match):
        demos[index]


@pytest.mark.parametrize("env_id, match", [
    ("ViaPoint-v0", r"did you mean 'promp_gym/ViaPoint-v0'\?"),
    ("CartPole-v1", r"env_id must be one of \["),
])
def test_an_unknown_task_is_named_before_any_env_is_made(env_id, match):
    with pytest.raises(ValueError, match=match):
        promp_gym.collect_demonstrations(env_id, n=1)
    with pytest.raises(ValueError, match=match):
        collect_demonstration_sets(env_id)


def test_a_file_that_cannot_be_written_names_its_path(demos, tmp_path, capsys):
    """Saving under a path whose 'folder' is a file: an OSError naming the target, not a temporary
    file's name; the CLI reports it as an error (status 2) instead of a traceback."""
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    target = blocker / "demos.npz"
    with pytest.raises(OSError, match=r"cannot write '.*not_a_folder/demos.npz': its folder"):
        demos.save(str(target))
    from promp_gym.cli import main
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", str(target)]) == 2
    assert "cannot be written: " + repr(str(blocker)) + " is a file, not a folder" in capsys.readouterr().err


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    """A plain open() keeps the mode of the file it overwrites; the atomic writers reset a 0600 file to
    0644 (found by a fourth probe)."""
    import os
    import stat

    from promp_gym.files import atomic_write_json

    path = tmp_path / "r.json"
    path.write_text("{}")
    os.chmod(path, 0o600)
    atomic_write_json(str(path), {"a": 1})
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600 and path.read_text().startswith("{")


def test_saved_files_get_the_permissions_of_a_plain_open(tmp_path):
    """Atomic writes go through mkstemp, which creates files 0600; they are given 0666 less the umask
    (the shipped policies were 0600, unreadable to other users of a shared checkout)."""
    import os
    import stat

    from promp_gym.demonstrations import atomic_save_npz

    umask = os.umask(0o022)
    try:
        atomic_save_npz(str(tmp_path / "a.npz"), {"x": np.zeros(2)})
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "a.npz").st_mode) == 0o644


def test_a_corrupted_demonstration_file_is_named(demos, tmp_path):
    """Found by an audit: a file without env_id raised a bare KeyError, and an episode whose observations
    were cut loaded and fitted silently (0 % success)."""
    import json

    path = tmp_path / "d.npz"
    demos.save(str(path))
    with np.load(str(path), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    np.savez(tmp_path / "noenv.npz", **{**arrays, "metadata": np.array(json.dumps(
        {k: v for k, v in meta.items() if k != "env_id"}))})
    with pytest.raises(ValueError, match=r"noenv.npz has incomplete metadata \(missing \['env_id'\]\)"):
        DemonstrationSet.load(str(tmp_path / "noenv.npz"))
    np.savez(tmp_path / "cut.npz", **{**arrays, "ep00003_observations": arrays["ep00003_observations"][:-1]})
    with pytest.raises(ValueError, match="cut.npz: episode 3 has observations .* T \\+ 1 observation rows"):
        DemonstrationSet.load(str(tmp_path / "cut.npz"))
    np.savez(tmp_path / "col.npz", **{**arrays, "ep00001_observations": arrays["ep00001_observations"][:, :-1]})
    with pytest.raises(ValueError, match="col.npz: its episodes have different observation/action widths"):
        DemonstrationSet.load(str(tmp_path / "col.npz"))
    other = np.array(json.dumps({**meta, "format": "promp-gym-policy"}))
    np.savez(tmp_path / "other.npz", **{**arrays, "metadata": other})
    with pytest.raises(ValueError, match=r"other.npz is not a promp-gym demonstration file \(format 'promp-gym-poli"):
        DemonstrationSet.load(str(tmp_path / "other.npz"))
    # damaged but parseable entries (found by a fourth probe): a JSON list as an episode's infos loaded
    # and crashed fit's success_rate; a list as the metadata raised AttributeError; n_episodes -1 loaded
    # as an empty set; n_dof 0 or 7 loaded
    for name, change, match in (
            ("infos", {"ep00002_infos": np.array("[1, 2]")}, "episode 2's infos are a JSON list"),
            ("metalist", {"metadata": np.array("[1, 2]")}, r"not a promp-gym demonstration file \(format 'a JSON list'"),
            ("negative", {"metadata": np.array(json.dumps({**meta, "n_episodes": -1}))}, "n_episodes -1"),
            ("nodof", {"metadata": np.array(json.dumps({**meta, "n_dof": 0}))}, "n_dof 0 is not a positive integer"),
            ("sevendof", {"metadata": np.array(json.dumps({**meta, "n_dof": 7}))},
             "episode 0 has 3 observation columns, fewer than the 2 x 7 of its state"),
            # a fifth probe: these loaded (the first one dropping a stored episode), dt "x" named no file
            ("fewer", {"metadata": np.array(json.dumps({**meta, "n_episodes": len(demos) - 1}))},
             rf"header counts {len(demos) - 1} episodes, it stores {len(demos)}"),
            ("version", {"metadata": np.array(json.dumps({**meta, "version": 99}))}, "format version 99, this"),
            ("version2", {"metadata": np.array(json.dumps({**meta, "version": 2}))}, "format version 2, this"),
            ("noversion", {"metadata": np.array(json.dumps({k: v for k, v in meta.items() if k != "version"}))},
             "unreadable format version None"),
            ("envid", {"metadata": np.array(json.dumps({**meta, "env_id": 3}))}, "names its task as 3"),
            ("dt", {"metadata": np.array(json.dumps({**meta, "dt": -0.01}))}, r"dt = -0.01, not a positive"),
            ("dtx", {"metadata": np.array(json.dumps({**meta, "dt": "x"}))}, r"dtx.npz stores dt = 'x'"),
            ("nanobs", {"ep00001_observations": np.full_like(arrays["ep00001_observations"], np.nan)},
             "episode 1 holds observations as non-finite values"),
            ("textrew", {"ep00000_rewards": arrays["ep00000_rewards"].astype(str)},
             "episode 0 holds rewards as <U")):
        np.savez(tmp_path / f"{name}.npz", **{**arrays, **change})
        with pytest.raises(ValueError, match=match):
            DemonstrationSet.load(str(tmp_path / f"{name}.npz"))
    # a .npy array: np.load returns a bare array, and `with` failed with a TypeError
    from promp_gym.policy import ProMPPolicy
    np.save(tmp_path / "a.npy", np.zeros(3))
    for load in (DemonstrationSet.load, ProMPPolicy.load, ProMPPolicy.read_metadata):
        with pytest.raises(ValueError, match="not an npz archive"):
            load(str(tmp_path / "a.npy"))


def test_observations_narrower_than_the_state_are_refused_on_load(demos, tmp_path):
    """A header of n_dof 2 over 3 observation columns (n_dof + 1, less than [q, qdot]) loaded and fitted garbage."""
    import json

    path = tmp_path / "d.npz"
    demos[:2].save(str(path))
    with np.load(str(path), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    assert meta["n_dof"] == 1 and arrays["ep00000_observations"].shape[1] == 3
    np.savez(tmp_path / "narrow.npz", **{**arrays, "metadata": np.array(json.dumps({**meta, "n_dof": 2}))})
    with pytest.raises(ValueError, match=r"narrow.npz: episode 0 has 3 observation columns, fewer than the 2 x 2"):
        DemonstrationSet.load(str(tmp_path / "narrow.npz"))


def test_metadata_cannot_overwrite_the_files_own_header(demos, tmp_path):
    """A metadata entry n_episodes: 1 reloaded a 3-episode set as one episode, without a word."""
    small = demos[:3]
    for key, value in (("n_episodes", 1), ("env_id", "promp_gym/BoxPushing-v1"), ("dt", 0.5)):
        bad = DemonstrationSet(small.episodes, small.env_id, small.dt, small.n_dof, {**small.metadata, key: value})
        with pytest.raises(ValueError, match=rf"metadata entries \['{key}'\] are the file's own header fields"):
            bad.save(str(tmp_path / "d.npz"))
    same = DemonstrationSet(small.episodes, small.env_id, small.dt, small.n_dof, {**small.metadata, "n_episodes": 3})
    same.save(str(tmp_path / "d.npz"))
    assert len(DemonstrationSet.load(str(tmp_path / "d.npz"))) == 3
    with pytest.raises(ValueError, match="the demonstration set is empty"):
        small[[]].success_rate()


@pytest.mark.parametrize("seed", ["a", 1.5, -1, None, True])
def test_a_seed_that_is_not_a_non_negative_integer_is_refused_not_truncated(seed):
    """``seed=1.5`` would have run as seed 1; the same check guards the policy's and evaluate's seeds."""
    with pytest.raises(ValueError, match=rf"seed must be a non-negative integer, got {re.escape(repr(seed))}"):
        promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=1, seed=seed)
    promp = promp_gym.ProMP.fit(promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=5, seed=0), n_basis=5)
    if seed is not None:
        with pytest.raises(ValueError, match="seed must be a non-negative integer or None"):
            ProMPPolicy(promp, "promp_gym/ViaPoint-v0", seed=seed)
    policy = ProMPPolicy(promp, "promp_gym/ViaPoint-v0", seed=None)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        evaluate(policy, n_episodes=1, seed=seed)


def test_a_saved_set_loads_back_as_it_was_recorded(tmp_path):
    """Save then load: every episode's observations, actions, rewards and final infos, the task, dt,
    n_dof and the provenance (seed, env and demonstrator arguments, demonstrator) come back unchanged,
    and the provenance is what the recording was asked for."""
    rec = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=3, seed=5, env_kwargs={"noise_std": 2.0},
                                           demonstrator_kwargs={"bias": 0.05})
    assert rec.metadata == {"seed": 5, "env_kwargs": {"noise_std": 2.0}, "demonstrator_kwargs": {"bias": 0.05},
                            "demonstrator": "LQRDemonstrator"}
    rec.save(str(tmp_path / "d.npz"))
    back = DemonstrationSet.load(str(tmp_path / "d.npz"))
    assert (back.env_id, back.dt, back.n_dof, back.metadata) == (rec.env_id, rec.dt, rec.n_dof, rec.metadata)
    assert len(back) == 3
    for got, want in zip(back, rec):
        for key in ("observations", "actions", "rewards"):
            np.testing.assert_array_equal(got[key], want[key])
        assert got["infos"] == want["infos"] and "is_success" in got["infos"]


def test_success_rate_counts_the_episodes_flagged_successful(demos):
    """The fraction of episodes whose final info says ``is_success``; one without the flag is not a success."""
    flags = [True, False, None, True]
    episodes = [{**demos[i], "infos": {} if f is None else {"is_success": f}} for i, f in enumerate(flags)]
    assert DemonstrationSet(episodes, demos.env_id, demos.dt, demos.n_dof).success_rate() == 0.5


def test_episode_i_is_the_demonstrators_episode_from_reset_seed_plus_i(demos):
    """Episodes 0 and 5 of the set recorded with seed 3 are, step for step, the LQR demonstrator run by hand
    on the env reset with seeds 3 and 8."""
    import gymnasium as gym

    from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator

    env = gym.make("promp_gym/ViaPoint-v0")
    lqr = LQRDemonstrator(env)
    for i in (0, 5):
        obs, _ = env.reset(seed=3 + i)
        observations, done, t = [obs], False, 0
        while not done:
            obs, _, done, _, _ = env.step(lqr.act(obs, t))
            observations.append(obs)
            t += 1
        np.testing.assert_array_equal(demos[i]["observations"], np.array(observations))


@pytest.mark.parametrize("env_id", ["promp_gym/QuadLinkViaPoint-v1", "promp_gym/BoxPushing-v1"])
def test_an_episode_depends_only_on_its_reset_seed_not_on_the_episodes_before_it(env_id):
    """One demonstrator records all episodes of a set; its noise restarts with each episode, so episode 1 of
    a set with seed 5 is episode 0 of a set with seed 6, action for action."""
    two = promp_gym.collect_demonstrations(env_id, n=2, seed=5)
    one = promp_gym.collect_demonstrations(env_id, n=1, seed=6)
    np.testing.assert_array_equal(two[1]["actions"], one[0]["actions"])
    np.testing.assert_array_equal(two[1]["observations"], one[0]["observations"])


@pytest.mark.parametrize("kwargs, match", [
    ({"seed": 1.7}, "seed must be a non-negative integer, got 1.7"),     # recorded with seed 1
    ({"seed": "5"}, "seed must be a non-negative integer, got '5'"),
    ({"seed": True}, "seed must be a non-negative integer, got True"),
    ({"seed": -1, "names": ["angle"]}, "seed must be a non-negative integer, got -1"),   # the angle set from 999
    ({"seed": None}, "seed must be a non-negative integer, got None"),
    ({"names": "distance"}, r"names must be a list of set names, got the string 'distance'; pass \['distance'\]"),
    ({"names": []}, "names must name at least one of"),
])
def test_named_sets_refuse_bad_seeds_and_names_before_recording(kwargs, match):
    with pytest.raises(ValueError, match=match):
        collect_demonstration_sets("promp_gym/Hockey-v0", **kwargs)


def test_named_sets_get_their_seeds_by_their_place_in_the_task_whichever_are_asked_for(monkeypatch):
    """BoxPushing-v1's sets are box_2m, box_3m, no_box, heavy_box: asking for no_box and box_2m with base
    seed 100 records them with seeds 100 + 2000 and 100 (``seed + 1000 k``), each with its own episode
    count, env and demonstrator arguments, and names each set in its metadata."""
    import promp_gym.demonstrations as demonstrations
    from promp_gym.tasks import TASKS

    calls = []

    def record(env_id, n, seed, env_kwargs=None, demonstrator_kwargs=None):
        calls.append((n, seed, env_kwargs, demonstrator_kwargs))
        return DemonstrationSet([], env_id, 0.01, 4, {"seed": seed})

    monkeypatch.setattr(demonstrations, "collect_demonstrations", record)
    out = collect_demonstration_sets("promp_gym/BoxPushing-v1", names=["no_box", "box_2m"], seed=100)
    sets = TASKS["promp_gym/BoxPushing-v1"]["demonstration_sets"]
    assert calls == [(20, 2100, sets["no_box"]["env_kwargs"], None), (20, 100, sets["box_2m"]["env_kwargs"], None)]
    assert list(out) == ["no_box", "box_2m"]
    assert [d.metadata["set_name"] for d in out.values()] == ["no_box", "box_2m"]
