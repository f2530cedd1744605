"""The ``promp-gym`` command line: demos, fit (regenerates the shipped policy), evaluate, plot, render."""
import json
import os
import shlex

import numpy as np
import pytest

from promp_gym.cli import main
from promp_gym.pipelines import fit_task, train_task
from promp_gym.demonstrations import DemonstrationSet, collect_demonstrations
from promp_gym.policy import ProMPPolicy

SHIPPED = os.path.join(os.path.dirname(__file__), os.pardir, "policies", "ViaPoint-v0.npz")
#: relative tolerance of a regenerated policy file against the shipped one (see assert_regenerates)
REGEN_RTOL = 1e-9


def _close(new, old, path=""):
    """Metadata equal, floats to REGEN_RTOL relative (integers, strings and structure exactly)."""
    if isinstance(old, dict):
        assert isinstance(new, dict) and sorted(new) == sorted(old), f"{path}: keys {sorted(new)} != {sorted(old)}"
        for k in old:
            _close(new[k], old[k], f"{path}/{k}")
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), f"{path}: {new!r} != {old!r}"
        for i, (a, b) in enumerate(zip(new, old)):
            _close(a, b, f"{path}[{i}]")
    elif isinstance(old, float) and not isinstance(new, bool):
        assert new == pytest.approx(old, rel=REGEN_RTOL, abs=1e-12), f"{path}: {new!r} != {old!r}"
    else:
        assert type(new) is type(old) and new == old, f"{path}: {new!r} != {old!r}"


def assert_regenerates(new_path, shipped_path):
    """A regenerated policy file is the shipped one: the same arrays (shapes, dtypes; values to
    ``REGEN_RTOL`` of each array's largest entry) and the same metadata (floats to ``REGEN_RTOL``).

    On this machine ``fit`` and ``train`` rewrite the shipped files byte for byte on any number of
    cores (``promp_gym.pipelines._one_blas_thread``), but OpenBLAS chooses its kernels by CPU, so on another
    CPU the last bits can differ (the thread count alone moved BoxPushing's covariances by 6.5e-11 and
    its mean return by 2.3e-9); the tolerance is far below anything that changes a policy.
    """
    with np.load(new_path, allow_pickle=False) as new, np.load(shipped_path, allow_pickle=False) as old:
        assert sorted(new.files) == sorted(old.files)
        for key in old.files:
            a, b = new[key], old[key]
            assert a.shape == b.shape and a.dtype == b.dtype, key
            if key == "metadata":
                _close(json.loads(str(a)), json.loads(str(b)), key)
            elif b.dtype.kind in "fc":
                scale = max(1.0, float(np.abs(b).max())) if b.size else 1.0
                np.testing.assert_allclose(a, b, rtol=0, atol=REGEN_RTOL * scale, err_msg=key)
            else:
                np.testing.assert_array_equal(a, b, err_msg=key)


def test_fit_regenerates_the_shipped_policy(tmp_path, capsys):
    out = tmp_path / "ViaPoint-v0.npz"
    assert main(["fit", "promp_gym/ViaPoint-v0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "promp_gym/ViaPoint-v0" in printed and "success" in printed
    assert_regenerates(out, SHIPPED)
    meta = ProMPPolicy.read_metadata(str(out))
    assert meta["training"]["command"] == "promp-gym fit promp_gym/ViaPoint-v0"
    assert meta["success_rate"] >= 0.95


def test_demos_then_fit_from_file_then_evaluate(tmp_path, capsys):
    demos = tmp_path / "demos.npz"
    assert main(["demos", "ViaPoint-v0", "--n", "30", "--seed", "4", "--out", str(demos)]) == 0
    loaded = DemonstrationSet.load(str(demos))
    assert len(loaded) == 30 and loaded.env_id == "promp_gym/ViaPoint-v0"
    # --seed reaches the demonstrator: the episodes are collect_demonstrations' of seed 4 (not of seed 0)
    same = collect_demonstrations("promp_gym/ViaPoint-v0", n=30, seed=4)
    np.testing.assert_array_equal(np.asarray(loaded.positions()), np.asarray(same.positions()))
    assert not np.array_equal(np.asarray(loaded.positions()),
                              np.asarray(collect_demonstrations("promp_gym/ViaPoint-v0", n=30, seed=0).positions()))
    pol_dir = tmp_path / "policies"
    out = pol_dir / "ViaPoint-v0.npz"
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", str(out), "--n-basis", "20",
                 "--eval-episodes", "10"]) == 0
    meta = ProMPPolicy.read_metadata(str(out))
    assert meta["training"]["demonstrations"] == 30 and meta["basis"]["n_basis"] == 20
    capsys.readouterr()
    rows_json = tmp_path / "rows.json"
    assert main(["evaluate", "--policies", str(pol_dir), "--episodes", "20", "--json", str(rows_json)]) == 0
    table = capsys.readouterr().out
    for column in ("task", "episodes", "success", "95% CI", "mean return", "episodes/s"):
        assert column in table
    rows = json.loads(rows_json.read_text())
    assert rows[0]["task"] == "promp_gym/ViaPoint-v0" and rows[0]["episodes"] == 20
    lo, hi = rows[0]["ci95"]
    assert lo <= rows[0]["success_rate"] <= hi
    # the printed row says what the JSON row holds
    line = next(ln for ln in table.splitlines() if ln.startswith("promp_gym/ViaPoint-v0"))
    r = rows[0]
    for cell in (f"{100 * r['success_rate']:.1f}%", f"[{100 * lo:.1f}, {100 * hi:.1f}]", f"{r['mean_return']:.5g}",
                 f"{r['episodes_per_second']:.1f}"):
        assert f" {cell} " in f" {line} ", (cell, line)
    # the thesis's quantity for the task, Table 2.2's cost over the optimal controller's, is measured;
    # this fit (30 demonstrations, 20 bases) is not the shipped one, so its figure is not set beside it
    from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator
    import gymnasium as gym
    optimal = LQRDemonstrator(gym.make("promp_gym/ViaPoint-v0").unwrapped).expected_cost
    comp = rows[0]["thesis"]
    assert comp["quantity"] == "cost/optimal" and comp["thesis"] is None and comp["source"].startswith("Table 2.2")
    assert comp["not_comparable"] == "other fit settings"
    assert comp["measured"] == pytest.approx(-rows[0]["mean_return"] / optimal, rel=1e-9)
    assert f"cost/optimal {comp['measured']:.3f} (no thesis figure: other fit settings)" in table
    # a broken file beside it is named and skipped, the readable row is still printed, the status is 1
    (pol_dir / "Broken-v0.npz").write_text("not a policy")
    assert main(["evaluate", "--policies", str(pol_dir), "--episodes", "5"]) == 1
    captured = capsys.readouterr()
    assert "skipped" in captured.err and "Broken-v0.npz" in captured.err and "not an npz archive" in captured.err
    assert "promp_gym/ViaPoint-v0" in captured.out
    from promp_gym.evaluation import evaluate_shipped
    with pytest.raises(ValueError, match="Broken-v0.npz"):
        evaluate_shipped(str(pol_dir), n_episodes=5)
    # one task as a string was a substring test, then "no shipped policy for ['p', 'r', 'o', ...]"
    with pytest.raises(TypeError, match=r"tasks must be a list of task IDs, got the string 'promp_gym/ViaPoint-v0'"):
        evaluate_shipped(str(pol_dir), tasks="promp_gym/ViaPoint-v0", n_episodes=5)
    # --seed reaches the evaluation: the row is evaluate_shipped's with that seed, another seed's differs
    os.remove(pol_dir / "Broken-v0.npz")
    for seed in ("7", "0"):
        assert main(["evaluate", "--policies", str(pol_dir), "--episodes", "3", "--seed", seed,
                     "--json", str(rows_json)]) == 0
        assert json.loads(rows_json.read_text())[0]["mean_return"] == \
            evaluate_shipped(str(pol_dir), n_episodes=3, seed=int(seed))[0]["mean_return"]
    assert json.loads(rows_json.read_text())[0]["mean_return"] != \
        evaluate_shipped(str(pol_dir), n_episodes=3, seed=7)[0]["mean_return"]


def test_fit_records_the_command_that_makes_the_same_file(tmp_path):
    """The provenance's ``command`` holds the options that shaped the file, however they were spelt, and
    running it again writes the same policy; a Python call with demonstrations in memory has no command."""
    first, again = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["fit", "ViaPoint-v0", "--eval-episodes", "5", "--n-basis", "12", "--out", str(first),
                 "--seed", "3", "--n-demos", "20"]) == 0
    command = ProMPPolicy.read_metadata(str(first))["training"]["command"]
    assert command == ("promp-gym fit promp_gym/ViaPoint-v0 --seed 3 --n-demos 20 --n-basis 12 "
                       "--eval-episodes 5")
    argv = shlex.split(command)
    assert argv[0] == "promp-gym" and main(argv[1:] + ["--out", str(again)]) == 0
    with np.load(first, allow_pickle=False) as a, np.load(again, allow_pickle=False) as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    demos = collect_demonstrations("promp_gym/ViaPoint-v0", n=20, seed=3)
    policy, _ = fit_task("promp_gym/ViaPoint-v0", demos=demos, eval_episodes=2, n_basis=12)
    assert policy.metadata["training"]["command"] is None
    assert policy.metadata["training"]["fit"]["n_basis"] == 12


def test_fit_from_a_single_demonstration_needs_the_prior_alpha(tmp_path, capsys):
    """One demonstration has no sample covariance: ``fit`` says to give the prior (thesis footnote 2),
    and with ``--alpha`` it fits and records it."""
    demos, out = tmp_path / "one.npz", tmp_path / "one_policy.npz"
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", str(demos)]) == 0
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", str(out), "--eval-episodes", "2"]) == 2
    assert "pass alpha" in capsys.readouterr().err and not out.exists()
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", str(out), "--eval-episodes", "2",
                 "--alpha", "1e-4"]) == 0
    meta = ProMPPolicy.read_metadata(str(out))
    assert meta["training"]["demonstrations"] == 1 and meta["training"]["fit"]["alpha"] == 1e-4
    np.testing.assert_allclose(np.diag(ProMPPolicy.load(str(out)).promp.weight_cov), 1e-4, rtol=1e-6)


def test_plot_and_render_write_images(tmp_path):
    from matplotlib.image import imread
    fig = tmp_path / "fig.png"
    assert main(["plot", "promp_gym/ViaPoint-v0", "--out", str(fig), "--n", "30"]) == 0
    img = imread(str(fig))
    assert img.ndim == 3 and img.shape[0] > 200 and img.std() > 0.01
    frame = tmp_path / "frame.png"
    assert main(["render", "ViaPoint-v0", "--out", str(frame)]) == 0
    assert imread(str(frame)).ndim == 3


def test_plot_of_the_quad_link_arm_whose_via_points_are_in_task_space(tmp_path):
    """QuadLinkViaPoint-v1's via-points are end-effector positions (2-D) while the joint panels show
    its 4 joints (this crashed): the figure gets a third row, the end-effector paths by forward
    kinematics with the via-points on them."""
    from matplotlib.image import imread

    from promp_gym.plotting import plot_distributions

    fig = tmp_path / "quad.png"
    assert main(["plot", "QuadLinkViaPoint-v1", "--out", str(fig), "--n", "5"]) == 0
    img = imread(str(fig))
    assert img.ndim == 3 and img.shape[:2] == (990, 1980) and img.std() > 0.01    # 3 rows of 4 panels
    states = np.zeros((3, 11, 8))
    with pytest.raises(ValueError, match="task_space"):
        plot_distributions(states, states, 0.1, str(tmp_path / "x.png"), [0.5], [[1.0, 2.0]],
                           task_space=(np.zeros((3, 11, 3)), np.zeros((3, 11, 3))))
    # a reproduction of another state size was drawn on the demonstrations' panels (q2 as a velocity)
    with pytest.raises(ValueError, match="demo_states and repro_states must have the same state size, got 8 and 4"):
        plot_distributions(states, np.zeros((3, 11, 4)), 0.1, str(tmp_path / "x.png"))
    from promp_gym.plotting import rollout_observations
    import gymnasium as gym
    policy = ProMPPolicy.load(SHIPPED)
    with pytest.raises(ValueError, match="env and env_kwargs"):       # the env kwargs were ignored
        rollout_observations(policy, "promp_gym/ViaPoint-v0", 1, env=gym.make("promp_gym/ViaPoint-v0"),
                             env_kwargs={"noise_std": 0.0})
    with pytest.raises(ValueError, match="env is promp_gym/ViaPoint-v0, not env_id 'promp_gym/QuadLinkViaPoint-v1'"):
        rollout_observations(policy, "promp_gym/QuadLinkViaPoint-v1", 1, env=gym.make("promp_gym/ViaPoint-v0"))


def test_plot_compares_with_the_demonstrator_the_policy_learned_from():
    """``plot`` records fresh demonstrations with the demonstrator arguments of the policy's provenance
    (the quad-link policy was fitted to a 0.15-rad posture spread, the refined via-point policy to a
    demonstrator aiming 0.1 high), not the demonstrator's defaults."""
    from promp_gym.pipelines import demonstrator_kwargs_of

    shipped = os.path.dirname(SHIPPED)
    meta = lambda name: ProMPPolicy.read_metadata(os.path.join(shipped, name))  # noqa: E731
    assert demonstrator_kwargs_of(meta("QuadLinkViaPoint-v1.npz")) == {"posture_noise_std": 0.15, "torque_noise_std": 5.0}
    assert demonstrator_kwargs_of(meta("ViaPoint-v0.refined.npz")) == {"bias": 0.1}
    assert demonstrator_kwargs_of(meta("ViaPoint-v0.npz")) == {} == demonstrator_kwargs_of(meta("BoxPushing-v1.npz"))
    mixed = {"training": {"demonstration_sets": [{"demonstrator_kwargs": {}}, {"demonstrator_kwargs": {"gain": 10.0}}]}}
    with pytest.raises(ValueError, match="different demonstrator arguments"):
        demonstrator_kwargs_of(mixed)


def test_plot_records_its_fresh_demonstrations_with_the_policys_demonstrator(tmp_path, monkeypatch):
    """``plot`` of the refined via-point policy draws demonstrations of the biased demonstrator it learned
    from and says so in the title."""
    import promp_gym.demonstrations
    import promp_gym.plotting

    seen = {}
    record = promp_gym.demonstrations.collect_demonstrations
    draw = promp_gym.plotting.plot_distributions

    def recording(*args, **kwargs):
        seen["demonstrator_kwargs"] = kwargs.get("demonstrator_kwargs")
        return record(*args, **kwargs)

    def drawing(*args, **kwargs):
        seen["title"] = kwargs.get("title")
        return draw(*args, **kwargs)

    monkeypatch.setattr(promp_gym.demonstrations, "collect_demonstrations", recording)
    monkeypatch.setattr(promp_gym.plotting, "plot_distributions", drawing)
    refined = os.path.join(os.path.dirname(SHIPPED), "ViaPoint-v0.refined.npz")
    assert main(["plot", "ViaPoint-v0", "--policy", refined, "--n", "3", "--out", str(tmp_path / "p.png")]) == 0
    assert seen["demonstrator_kwargs"] == {"bias": 0.1} and "(demonstrator: bias=0.1)" in seen["title"]
    assert "(task:" not in seen["title"]
    # a policy of a task variant: both rows run on it, and the title says which
    shipped = ProMPPolicy.load(SHIPPED)
    variant = ProMPPolicy(shipped.promp, "promp_gym/ViaPoint-v0", env_kwargs={"tolerance": 0.2},
                          metadata=shipped.metadata, **shipped.controller_kwargs)
    variant.save(str(tmp_path / "variant.npz"))
    assert main(["plot", "ViaPoint-v0", "--policy", str(tmp_path / "variant.npz"), "--n", "3",
                 "--out", str(tmp_path / "v.png")]) == 0
    assert "(task: tolerance=0.2)" in seen["title"]


def test_plot_of_box_pushing_shows_the_end_effector_path_and_the_force(tmp_path):
    """BoxPushing-v1: joint rows, then the end-effector path (Fig. 3.3) and the fingertip force
    (Fig. 3.4), demonstrated and reproduced."""
    from matplotlib.image import imread

    from promp_gym.plotting import plot_distributions

    fig = tmp_path / "box.png"
    assert main(["plot", "BoxPushing-v1", "--out", str(fig), "--n", "3"]) == 0
    img = imread(str(fig))
    assert img.shape[:2] == (1320, 1980) and img.std() > 0.01          # 4 rows of 4 panels
    states, ch = np.zeros((3, 11, 8)), np.random.default_rng(0).normal(size=(3, 11, 2))
    figure = plot_distributions(states, states, 0.1, str(tmp_path / "x.png"), sensors=(ch, ch, ["F_x", "F_z"]))
    visible = [ax for ax in figure.axes if ax.get_visible()]
    assert len(visible) == 4 + 4 + 2 and [ax.get_ylabel() for ax in visible[-2:]] == ["F_x", "F_z"]
    with pytest.raises(ValueError, match="sensors must be"):
        plot_distributions(states, states, 0.1, str(tmp_path / "x.png"), sensors=(ch, ch, ["F_x"]))


def test_render_without_a_shipped_policy(tmp_path, capsys, monkeypatch):
    """Hockey-v0 has no shipped policy: ``render`` shows its demonstrator's episode; a task whose
    shipped file is neither where the command runs nor in the source checkout says where to run it from."""
    from matplotlib.image import imread

    from promp_gym import evaluation
    frame = tmp_path / "hockey.png"
    assert main(["render", "Hockey-v0", "--out", str(frame)]) == 0
    assert "demonstrator" in capsys.readouterr().out
    img = imread(str(frame))
    assert img.ndim == 3 and img.std() > 0.01
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(evaluation, "__file__", str(tmp_path / "site-packages" / "promp_gym" / "evaluation.py"))
    for cmd in ("render", "plot"):
        assert main([cmd, "ViaPoint-v0", "--out", str(tmp_path / "v.png")]) == 2
        assert "repository root or pass --policy" in capsys.readouterr().err
    assert not (tmp_path / "v.png").exists()
    assert main(["evaluate", "ViaPoint-v0", "--episodes", "2"]) == 2
    assert "run from the repository root or pass --policies" in capsys.readouterr().err


def test_shipped_policies_are_found_from_any_folder(tmp_path, capsys, monkeypatch):
    """Outside the repository root the source checkout's ``policies/`` serves (an editable install);
    a ``policies/`` with policy files where the command runs comes first."""
    import promp_gym
    shipped = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(promp_gym.__file__))), "policies")
    (tmp_path / "policies").mkdir()   # an empty folder here does not hide the shipped files
    monkeypatch.chdir(tmp_path)
    assert main(["render", "ViaPoint-v0", "--out", "v.png"]) == 0
    assert os.path.join(shipped, "ViaPoint-v0.npz") in capsys.readouterr().out and (tmp_path / "v.png").exists()
    assert main(["evaluate", "ViaPoint-v0", "--episodes", "2", "--json", "rows.json"]) == 0
    assert f"shipped policies of {shipped}" in capsys.readouterr().err
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert {r["policy_file"] for r in rows} == {os.path.join(shipped, f) for f in ("ViaPoint-v0.npz",
                                                                                  "ViaPoint-v0.refined.npz")}
    ProMPPolicy.load(os.path.join(shipped, "ViaPoint-v0.npz")).save(tmp_path / "policies" / "ViaPoint-v0.npz")
    assert main(["evaluate", "ViaPoint-v0", "--episodes", "2", "--json", "rows.json"]) == 0
    assert "shipped policies of" not in capsys.readouterr().err
    assert [r["policy_file"] for r in json.loads((tmp_path / "rows.json").read_text())] == [
        os.path.join("policies", "ViaPoint-v0.npz")]


def test_bad_demonstration_and_policy_files_are_named(tmp_path, capsys):
    """A demonstration file that is not one (pickled data, a cut file) gets ValueError naming it, a
    missing one FileNotFoundError; a policy of another task given to plot/render is refused by name."""
    bad = tmp_path / "bad.npz"
    np.savez(bad, metadata=np.array([{"format": "x"}], dtype=object))     # object array: pickle inside
    with pytest.raises(ValueError, match="cannot read demonstrations from .*bad.npz"):
        DemonstrationSet.load(str(bad))
    demos = tmp_path / "demos.npz"
    assert main(["demos", "ViaPoint-v0", "--n", "3", "--out", str(demos)]) == 0
    raw = demos.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="cannot read demonstrations from .*cut.npz"):
        DemonstrationSet.load(str(tmp_path / "cut.npz"))
    with pytest.raises(FileNotFoundError):
        DemonstrationSet.load(str(tmp_path / "missing.npz"))
    capsys.readouterr()
    other = os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz")
    for cmd in ("render", "plot"):
        assert main([cmd, "ViaPoint-v0", "--policy", other, "--out", str(tmp_path / "x.png")]) == 2
        assert "is for task 'promp_gym/QuadLinkViaPoint-v1', not 'promp_gym/ViaPoint-v0'" in capsys.readouterr().err


def test_bad_input_is_reported_not_raised(tmp_path, capsys):
    assert main(["fit", "NoSuchTask-v0"]) == 2
    assert "unknown task 'NoSuchTask-v0'; known tasks:" in capsys.readouterr().err
    assert main(["evaluate", "BoxPushing-v0"]) == 2
    assert ("unknown task 'BoxPushing-v0': this promp-gym has promp_gym/BoxPushing-v1"
            in capsys.readouterr().err)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    assert main(["render", "ViaPoint-v0", "--out", str(tmp_path / "x.png"), "--policy", str(bad)]) == 2
    assert "policy file" in capsys.readouterr().err
    assert main(["evaluate", "--policies", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["evaluate", "--policies", str(tmp_path / "empty")]) == 1
    assert "no policies" in capsys.readouterr().err


def test_bad_arguments_fail_before_any_work(tmp_path, capsys):
    """A negative seed is an argparse error (it was gymnasium's traceback, or, for evaluate, blamed on
    every policy file); an image name without an image extension and an output path that cannot be
    written are refused before demonstrations, fits or rollouts run (they failed at the end, or with
    a KeyError traceback for render)."""
    for cmd in (["demos", "ViaPoint-v0", "--out", str(tmp_path / "d.npz")], ["train", "ViaPoint-v0"],
                ["evaluate"], ["fit", "ViaPoint-v0"]):
        with pytest.raises(SystemExit) as exc:
            main(cmd + ["--seed", "-1"])
        assert exc.value.code == 2
        assert "argument --seed: expected a non-negative integer, got -1" in capsys.readouterr().err
    for cmd in ("render", "plot"):
        assert main([cmd, "ViaPoint-v0", "--policy", SHIPPED, "--out", str(tmp_path / "x.xyz")]) == 2
        assert "the extension must be an image format" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    for cmd in (["fit", "ViaPoint-v0", "--out", str(blocker / "p.npz")],
                ["train", "ViaPoint-v0", "--out", str(blocker / "p.npz")],
                ["demos", "ViaPoint-v0", "--out", str(blocker / "d.npz")],
                ["plot", "ViaPoint-v0", "--policy", SHIPPED, "--out", str(blocker / "x.png")],
                ["evaluate", "ViaPoint-v0", "--policies", os.path.dirname(SHIPPED), "--json", str(blocker / "r.json")]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "cannot be written" in err and str(blocker) in err, (cmd, err)
    assert main(["demos", "ViaPoint-v0", "--out", str(tmp_path)]) == 2
    assert "is a folder; give a file name" in capsys.readouterr().err
    # a folder that does not exist yet: it failed after the recording, naming the hidden temporary file
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", str(tmp_path / "newdir") + "/"]) == 2
    assert "is a folder; give a file name" in capsys.readouterr().err
    # extensions matplotlib lists but cannot write here: they ran the whole episode, then a traceback
    # (render: Pillow's KeyError for .raw/.tif; plot: .pgf needs a LaTeX installation)
    for cmd, ext in (("render", "raw"), ("render", "tif"), ("render", "svgz")):
        assert main([cmd, "ViaPoint-v0", "--policy", SHIPPED, "--out", str(tmp_path / f"x.{ext}")]) == 2
        err = capsys.readouterr().err
        assert "an image format this machine writes" in err and "png" in err and f"got .{ext}" in err, err
    import shutil
    if shutil.which("xelatex") is None:
        assert main(["plot", "ViaPoint-v0", "--policy", SHIPPED, "--out", str(tmp_path / "x.pgf")]) == 2
        assert "got .pgf" in capsys.readouterr().err


def test_evaluate_of_a_named_task_says_why_its_file_was_skipped(tmp_path, capsys):
    folder = tmp_path / "pol"
    folder.mkdir()
    raw = open(SHIPPED, "rb").read()
    (folder / "ViaPoint-v0.npz").write_bytes(raw[:200])
    assert main(["evaluate", "ViaPoint-v0", "--policies", str(folder), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "no shipped policy under" in err and "skipped" in err and "truncated or not a promp-gym policy" in err


def test_train_regenerates_the_shipped_refined_policy(tmp_path, capsys):
    """The README's main job: imperfect demonstrations -> fit -> 1000 PoWER episodes -> file."""
    out = tmp_path / "ViaPoint-v0.refined.npz"
    assert main(["train", "ViaPoint-v0", "--out", str(out), "--out-dir", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "imitation + power" in printed and "imitation " in printed
    # neither row is the thesis's setting (Table 2.2 imitates the optimal demonstrator): said, not compared
    assert "(no thesis figure: another demonstrator)" in printed and "(no thesis figure: refined by RL)" in printed
    shipped = os.path.join(os.path.dirname(SHIPPED), "ViaPoint-v0.refined.npz")
    assert_regenerates(out, shipped)
    meta = ProMPPolicy.read_metadata(str(out))
    assert meta["training"]["method"] == "imitation+rl"
    assert meta["training"]["imitation_success_rate"] <= 0.6 < 0.95 <= meta["success_rate"]
    assert meta["training"]["refinement"]["episodes_used"] == 1000
    assert (tmp_path / "run" / "curve.png").exists() and (tmp_path / "run" / "checkpoint.npz").exists()


def test_train_with_ppo_on_weights(tmp_path, capsys):
    assert main(["train", "ViaPoint-v0", "--algo", "ppo", "--episodes", "32", "--eval-episodes", "5",
                 "--out", str(tmp_path / "p.npz"), "--out-dir", str(tmp_path / "run"), "--no-progress"]) == 0
    assert "imitation + ppo" in capsys.readouterr().out
    meta = ProMPPolicy.read_metadata(str(tmp_path / "p.npz"))
    assert meta["training"]["refinement"]["algorithm"] == "ppo"
    assert meta["training"]["refinement"]["unstable_rollouts"] == 0


def test_train_rejects_a_non_positive_budget(tmp_path, capsys):
    """``--episodes 0`` is an error, not the task's default budget."""
    assert main(["train", "ViaPoint-v0", "--episodes", "0", "--out", str(tmp_path / "p.npz"),
                 "--out-dir", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "episodes" in capsys.readouterr().err
    assert not (tmp_path / "p.npz").exists()


def test_train_with_another_algorithm_and_resume(tmp_path, capsys):
    args = ["train", "ViaPoint-v0", "--algo", "reps", "--episodes", "40", "--eval-episodes", "10",
            "--out", str(tmp_path / "p.npz"), "--out-dir", str(tmp_path / "run"), "--no-progress"]
    assert main(args) == 0
    assert "starting a new run" not in capsys.readouterr().err
    first = ProMPPolicy.load(str(tmp_path / "p.npz"))
    assert main(args + ["--resume"]) == 0      # the checkpoint is complete: nothing left to do
    again = ProMPPolicy.load(str(tmp_path / "p.npz"))
    np.testing.assert_array_equal(first.promp.weight_mean, again.promp.weight_mean)
    assert first.metadata["training"]["refinement"]["algorithm"] == "reps"
    capsys.readouterr()
    assert main(args) == 0     # the same folder without --resume: said, not silent
    assert "starting a new run in " in capsys.readouterr().err


@pytest.mark.parametrize("task", ["QuadLinkViaPoint-v1", "BoxPushing-v1"])
def test_fit_regenerates_the_shipped_model_free_policies(task, tmp_path, capsys):
    """``promp-gym fit`` of the model-free tasks (issue 4) regenerates the shipped file."""
    out = tmp_path / f"{task}.npz"
    assert main(["fit", task, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"promp_gym/{task}" in printed and "correction" in printed
    shipped = os.path.join(os.path.dirname(SHIPPED), f"{task}.npz")
    assert_regenerates(out, shipped)
    meta = ProMPPolicy.read_metadata(str(out))
    kind = "mixture" if task == "BoxPushing-v1" else "model_free"
    assert meta["controller"]["name"] == kind and meta["training"]["command"] == f"promp-gym fit promp_gym/{task}"
    assert len(meta["primitives"]) == (3 if kind == "mixture" else 1)
    assert meta["success_rate"] >= 0.9 and 0 <= meta["correction_fraction"] <= 1


def test_fit_model_free_rejects_model_based_options(tmp_path):
    assert main(["fit", "QuadLinkViaPoint-v1", "--out", str(tmp_path / "x.npz"), "--regularization", "jerk"]) == 2
    assert main(["fit", "QuadLinkViaPoint-v1", "--out", str(tmp_path / "x.npz"), "--n-demos", "5"]) == 2
    assert not (tmp_path / "x.npz").exists()
    assert main(["train", "Hockey-v0", "--algo", "power", "--out", str(tmp_path / "y" / "y.npz"), "--out-dir",
                 str(tmp_path / "r" / "run"), "--no-progress"]) == 2
    assert not (tmp_path / "y").exists() and not (tmp_path / "r").exists()   # refused before any folder


def test_train_refines_a_model_free_primitive_for_its_moved_via_point(tmp_path, capsys):
    """``promp-gym train QuadLinkViaPoint-v1``: the task's demonstration set -> model-free ProMP -> CMA-ES
    in its 29 principal directions on the task of TASKS' ``train`` (second via-point 6 cm up).  Both rows
    are evaluated on that moved task, and the file records it."""
    out = tmp_path / "q.npz"
    assert main(["train", "QuadLinkViaPoint-v1", "--episodes", "28", "--eval-episodes", "10", "--seed", "1",
                 "--out", str(out), "--out-dir", str(tmp_path / "run"), "--no-progress",
                 "--json", str(tmp_path / "rows.json")]) == 0
    printed = capsys.readouterr().out
    assert "imitation + cmaes" in printed
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert rows["command"] == ("promp-gym train promp_gym/QuadLinkViaPoint-v1 --algo cmaes --episodes 28 --seed 1 "
                               "--eval-episodes 10")
    assert rows["imitation"]["episodes"] == rows["refined"]["episodes"] == 10
    assert rows["refinement"]["n_components"] == 29 and rows["refinement"]["env_id"] == "promp_gym/QuadLinkViaPoint-v1"
    policy = ProMPPolicy.load(str(out))
    assert policy.controller_name == "model_free"
    assert policy.env_kwargs["via_points"][1][1] == [2.6, -0.74] and policy.env_kwargs["via_weight"] == 1e5
    meta = policy.metadata["training"]
    assert meta["task_env_kwargs"]["via_weight"] == 1e5 and meta["demonstration_sets"][0]["name"] == "default"
    # the demonstrator the primitive learned from is the set's (what `promp-gym plot` records afresh)
    from promp_gym.pipelines import demonstrator_kwargs_of
    assert demonstrator_kwargs_of(policy.metadata) == {"posture_noise_std": 0.15, "torque_noise_std": 5.0}
    assert meta["demonstrations"] == 30 and meta["refinement"]["n_components"] == 29
    assert meta["refinement"]["algorithm"] == "cmaes" and meta["refinement"]["episodes_used"] == 28


def test_train_refines_the_conditioned_hockey_primitive_by_contextual_reps(tmp_path, capsys):
    """``train Hockey-v0``: the angle-conditioned ProMP (f) with the rbf context features of TASKS, refined
    by contextual REPS on targets over the whole table (one update of 4 episodes here), saved as a contextual
    policy of that task; another algorithm is refused by name."""
    out = tmp_path / "h.npz"
    policy, before, after, result = train_task(
        "promp_gym/Hockey-v0", episodes=4, eval_episodes=2, progress=False, out=str(out),
        refine_kwargs={"batch_size": 4, "eval_episodes": 2, "eval_every": 1})
    assert result.provenance["algorithm"] == "contextual_reps" and result.provenance["episodes_used"] == 4
    assert result.provenance["n_components"] == 8 and result.provenance["batch_size"] == 4
    assert before["episodes"] == after["episodes"] == 2
    loaded = ProMPPolicy.load(str(out))
    assert loaded.contextual and loaded.context_features == "rbf"
    assert loaded.env_kwargs["goal_angle_range"] == [-30.0, 30.0]
    meta = loaded.metadata["training"]
    assert meta["demonstrations"] == {"set": "angle", "seed": 0, "n": 10}
    assert meta["command"] is None    # refine_kwargs: no command line gives this run (the record holds them)
    assert meta["refinement"]["batch_size"] == 4
    assert main(["train", "Hockey-v0", "--algo", "power", "--out", str(tmp_path / "x.npz"), "--out-dir",
                 str(tmp_path / "r" / "run"), "--no-progress"]) == 2
    assert "--algo must be contextual_reps, got 'power'" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "r").exists()   # refused before any folder


def test_mistakes_found_by_an_audit_get_clear_errors_before_any_work(tmp_path, capsys, monkeypatch):
    """A policy or JSON written over another output, a file given as a task, a --policy that plot
    Hockey-v0 would ignore, and Ctrl-C (one line, not a traceback per process)."""
    assert main(["train", "ViaPoint-v0", "--out", str(tmp_path / "x.npz"), "--json", str(tmp_path / "x.npz")]) == 2
    assert "--json" in capsys.readouterr().err and not (tmp_path / "x.npz").exists()
    run = tmp_path / "run"
    assert main(["train", "ViaPoint-v0", "--out-dir", str(run), "--out", str(run / "checkpoint.npz")]) == 2
    assert "a file of the run in --out-dir" in capsys.readouterr().err and not run.exists()
    assert main(["evaluate", "policies/ViaPoint-v0.npz"]) == 2
    assert "is a file, not a task" in capsys.readouterr().err
    assert main(["plot", "Hockey-v0", "--policy", "x.npz", "--out", str(tmp_path / "h.png")]) == 2
    assert "takes no --policy" in capsys.readouterr().err
    # refused before the demonstrations are recorded and before any folder is made
    for argv, message in ((["train", "ViaPoint-v0", "--algo", "contextual_reps"], "has none: use power"),
                          (["train", "ViaPoint-v0", "--episodes", "0"], "--episodes must be a positive integer"),
                          (["train", "ViaPoint-v0", "--n-envs", "0"], "--n-envs must be a positive integer")):
        assert main(argv + ["--out-dir", str(run), "--out", str(tmp_path / "y.npz")]) == 2
        assert message in capsys.readouterr().err and not run.exists()
    assert main(["fit", "BoxPushing-v1", "--eval-episodes", "0", "--out", str(tmp_path / "f.npz")]) == 2
    assert "--eval-episodes must be a positive integer" in capsys.readouterr().err
    assert main(["evaluate", "Hockey-v0"]) == 2
    assert "has none by design" in capsys.readouterr().err

    def interrupted(args):
        args.run_dir = str(tmp_path / "run_interrupted")
        raise KeyboardInterrupt

    monkeypatch.setattr("promp_gym.cli._run", interrupted)
    # interrupted before the first checkpoint: it promised one that was not there (a fifth probe)
    assert main(["train", "ViaPoint-v0"]) == 130
    assert capsys.readouterr().err.strip() == "interrupted (before the first checkpoint: nothing to resume)"
    (tmp_path / "run_interrupted").mkdir()
    (tmp_path / "run_interrupted" / "checkpoint.npz").write_bytes(b"")
    assert main(["train", "ViaPoint-v0"]) == 130
    assert capsys.readouterr().err.strip() == ("interrupted (the last checkpoint is intact: the same command with "
                                               "--resume continues the run)")


def test_demos_records_a_named_set_and_fit_refuses_a_file_of_other_settings(tmp_path, capsys):
    """``demos --set NAME`` records the task's set as ``fit`` does (its arguments and seeds); a file
    recorded otherwise is refused by ``fit --demos`` instead of being labelled as that set."""
    assert main(["demos", "QuadLinkViaPoint-v1", "--set", "default", "--n", "3", "--out", str(tmp_path / "a.npz")]) == 2
    assert "a named set has its own size" in capsys.readouterr().err
    assert main(["demos", "QuadLinkViaPoint-v1", "--n", "3", "--out", str(tmp_path / "plain.npz")]) == 0
    assert main(["fit", "QuadLinkViaPoint-v1", "--demos", str(tmp_path / "plain.npz"), "--out",
                 str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert "plain.npz: recorded with {'env_kwargs': {}, 'demonstrator_kwargs': {}}, the task's set 'default' with " in err
    assert "{'env_kwargs': {}, 'demonstrator_kwargs': {'posture_noise_std': 0.15" in err
    assert "promp-gym demos promp_gym/QuadLinkViaPoint-v1 --set default" in err and not (tmp_path / "p.npz").exists()
    # a file of another task is named as such (it was blamed on its recording arguments)
    assert main(["demos", "ViaPoint-v0", "--n", "2", "--out", str(tmp_path / "via.npz")]) == 0
    assert main(["fit", "QuadLinkViaPoint-v1", "--demos", str(tmp_path / "via.npz"), "--out",
                 str(tmp_path / "p.npz")]) == 2
    assert "via.npz: the demonstrations are of 'promp_gym/ViaPoint-v0', not 'promp_gym/QuadLinkViaPoint-v1'" in \
        capsys.readouterr().err
    # a set recorded so is fitted, and the provenance gives its own seed, not fit's default 0
    named = str(tmp_path / "named.npz")
    assert main(["demos", "QuadLinkViaPoint-v1", "--set", "default", "--seed", "5", "--out", named]) == 0
    assert main(["fit", "QuadLinkViaPoint-v1", "--demos", named, "--out", str(tmp_path / "p.npz"),
                 "--eval-episodes", "2"]) == 0
    training = ProMPPolicy.read_metadata(str(tmp_path / "p.npz"))["training"]
    assert training["demo_seed"] is None and training["demonstration_sets"][0]["seed"] == 5
    assert training["command"] == f"promp-gym fit promp_gym/QuadLinkViaPoint-v1 --demos {named} --eval-episodes 2"
    assert main(["demos", "BoxPushing-v1", "--set", "no_box", "--seed", "7", "--out", str(tmp_path / "nb.npz")]) == 0
    recorded = DemonstrationSet.load(str(tmp_path / "nb.npz"))
    assert len(recorded) == 20 and recorded.metadata["env_kwargs"] == {"no_box": True}
    assert recorded.metadata["seed"] == 7 + 2000 and recorded.metadata["set_name"] == "no_box"   # the third set


def test_train_refines_the_box_pushing_mixture_for_a_heavier_box(tmp_path, capsys):
    """``promp-gym train BoxPushing-v1``: the task's three demonstration sets -> three model-free
    primitives -> their mixture refined by REPS in the 57 principal directions of the stacked weights,
    on the task of TASKS' ``train`` (a 4 kg box, box and path weights 1e5); a budget that is no whole number of
    batches is said to be rounded up."""
    out = tmp_path / "b.npz"
    assert main(["train", "BoxPushing-v1", "--episodes", "15", "--eval-episodes", "4", "--out", str(out),
                 "--out-dir", str(tmp_path / "run"), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "imitation + reps" in printed and "20 episodes (15 asked for, rounded up to whole batches" in printed
    policy = ProMPPolicy.load(str(out))
    assert policy.controller_name == "mixture" and len(policy.promp) == 3
    assert policy.env_kwargs == {"box_mass": 4.0, "box_weight": 1e5, "path_weight": 1e5}
    meta = policy.metadata["training"]
    assert [s["name"] for s in meta["demonstration_sets"]] == ["box_2m", "box_3m", "no_box"]
    assert meta["refinement"]["algorithm"] == "reps" and meta["refinement"]["n_components"] == 57
    assert meta["task_env_kwargs"] == {"box_mass": 4.0, "box_weight": 1e5, "path_weight": 1e5}


def test_files_a_user_would_lose_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """A run with other settings than the shipped file's own command does not replace it at the default
    --out (it did, silently: evaluate then read that policy as the shipped one); a policy is not written
    over its own --demos file, demonstrations not over a policy; each refusal leaves the file as it was."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "policies").mkdir()
    shipped_dir = os.path.dirname(SHIPPED)
    for name in ("ViaPoint-v0.npz", "ViaPoint-v0.refined.npz"):
        (tmp_path / "policies" / name).write_bytes(open(os.path.join(shipped_dir, name), "rb").read())
    before = {p.name: p.read_bytes() for p in (tmp_path / "policies").iterdir()}
    assert main(["fit", "ViaPoint-v0", "--n-basis", "10", "--eval-episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "holds the policy written by 'promp-gym fit promp_gym/ViaPoint-v0'" in err and "--out" in err
    assert main(["train", "ViaPoint-v0", "--episodes", "20", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert ("holds the policy written by 'promp-gym train promp_gym/ViaPoint-v0 --algo power --episodes 1000 "
            "--seed 0'") in err and "--episodes 20" in err
    assert not (tmp_path / "runs").exists()
    demos = tmp_path / "d.npz"
    assert main(["demos", "ViaPoint-v0", "--n", "3", "--out", str(demos)]) == 0
    demo_bytes = demos.read_bytes()
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", str(demos)]) == 2
    assert "is one of the --demos files" in capsys.readouterr().err
    assert main(["demos", "ViaPoint-v0", "--n", "2", "--out", "policies/ViaPoint-v0.npz"]) == 2
    assert "is a policy file; writing demonstrations over it" in capsys.readouterr().err
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", str(demos.with_name("e.npz")),
                 "--n-demos", "2"]) == 2
    assert "the demonstrations are the ones given (--demos)" in capsys.readouterr().err
    assert main(["fit", "ViaPoint-v0", "--demos", str(demos), "--out", "x.npz", "--alpha", "1e-4"]) == 2
    assert "these 3 demonstrations have a sample covariance" in capsys.readouterr().err
    assert demos.read_bytes() == demo_bytes and not (tmp_path / "x.npz").exists()
    assert {p.name: p.read_bytes() for p in (tmp_path / "policies").iterdir()} == before
    # --json over a policy (evaluate replaced the file it had read with its rows) and demonstrations over a
    # training checkpoint (not recognised as ours) were written without a word
    pol = tmp_path / "policies" / "ViaPoint-v0.npz"
    assert main(["evaluate", "ViaPoint-v0", "--policies", "policies", "--episodes", "1", "--json", str(pol)]) == 2
    assert "--json" in capsys.readouterr().err and pol.read_bytes() == before["ViaPoint-v0.npz"]
    from promp_gym.rl.checkpoint import load_state, save_state
    save_state(str(tmp_path / "checkpoint.npz"), {"iteration": 3})
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", str(tmp_path / "checkpoint.npz")]) == 2
    assert "is a checkpoint file; writing demonstrations over it" in capsys.readouterr().err
    assert load_state(str(tmp_path / "checkpoint.npz")) == {"iteration": 3}
    with pytest.raises(ValueError, match="alpha must be a positive number, got -1"):
        from promp_gym.core.learning import weight_distribution
        weight_distribution(np.eye(3), alpha=-1.0)      # checked also where the sample covariance exists


def test_task_names_win_over_files_and_take_the_package_prefix(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ViaPoint-v0").mkdir()      # e.g. left by `demos --out ViaPoint-v0`
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", "one.npz"]) == 0
    assert main(["demos", "promp_gym/ViaPoint", "--n", "1", "--out", "two.npz"]) == 0
    assert DemonstrationSet.load("two.npz").env_id == "promp_gym/ViaPoint-v0"


def test_evaluate_names_a_file_that_does_not_fit_its_task_and_goes_on(tmp_path, capsys):
    """A model-based file whose metadata names a task without a plant model raised a TypeError that
    stopped the whole table without naming the file; with a task filter, other tasks' files are not read."""
    folder = tmp_path / "pols"
    folder.mkdir()
    with np.load(SHIPPED, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["metadata"]))
    meta["task"], meta["env_version"] = "promp_gym/QuadLinkViaPoint-v1", "v1"
    arrays["metadata"] = np.array(json.dumps(meta))
    np.savez(folder / "Odd.npz", **arrays)
    (folder / "ViaPoint-v0.npz").write_bytes(open(SHIPPED, "rb").read())
    assert main(["evaluate", "--policies", str(folder), "--episodes", "3"]) == 1
    captured = capsys.readouterr()
    assert "skipped" in captured.err and "Odd.npz" in captured.err and "promp_gym/ViaPoint-v0" in captured.out
    assert main(["evaluate", "ViaPoint-v0", "--policies", str(folder), "--episodes", "3"]) == 0
    assert "Odd.npz" not in capsys.readouterr().err
    from promp_gym.evaluation import evaluate_shipped
    with pytest.raises(ValueError, match="Odd.npz"):
        evaluate_shipped(str(folder), n_episodes=3)
    assert main(["evaluate", "--policies", str(folder), "--episodes", "-2"]) == 2
    assert "--episodes must be a positive integer, got -2" in capsys.readouterr().err


def test_the_default_policies_folder_is_the_one_holding_the_file_asked_for(tmp_path, monkeypatch):
    """Found by mutation testing: ``default_policies_dir(file)`` must look for that file, not for any
    policy file (a ``policies/`` here holding only other tasks' files hid the checkout's file from
    ``plot``/``render``), and a ``policies/`` beside the package counts as the source checkout's only
    with its ``pyproject.toml`` (an editable install; a wheel carries no policies)."""
    from promp_gym import evaluation
    from promp_gym.evaluation import default_policies_dir

    checkout = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(evaluation.__file__))), "policies")
    here = tmp_path / "here"
    (here / "policies").mkdir(parents=True)
    (here / "policies" / "Other-v0.npz").write_bytes(b"")
    monkeypatch.chdir(here)
    assert default_policies_dir() == "policies"                                   # it holds policy files
    assert default_policies_dir("ViaPoint-v0.npz") == checkout                    # but not this one
    (here / "policies" / "ViaPoint-v0.npz").write_bytes(b"")
    assert default_policies_dir("ViaPoint-v0.npz") == "policies"
    # an installed package beside a policies/ folder: the checkout only with its pyproject.toml
    site = tmp_path / "site"
    (site / "policies").mkdir(parents=True)
    (site / "policies" / "Hockey-v0.npz").write_bytes(b"")
    monkeypatch.setattr(evaluation, "__file__", str(site / "promp_gym" / "evaluation.py"))
    assert default_policies_dir("Hockey-v0.npz") == "policies"
    (site / "pyproject.toml").write_text("")
    assert default_policies_dir("Hockey-v0.npz") == str(site / "policies")


def test_every_fit_option_is_recorded_so_that_the_command_reruns(tmp_path):
    """Each ``fit`` setting with a command-line option is recorded under that option's name and the
    recorded command runs (``--width-factor``, ``--regularization``); a setting without an option (a
    Python call's ``jerk_weight``) leaves the policy without a command rather than with a wrong one."""
    first = tmp_path / "a.npz"
    assert main(["fit", "ViaPoint-v0", "--n-demos", "8", "--width-factor", "1.5", "--regularization", "jerk",
                 "--eval-episodes", "2", "--out", str(first)]) == 0
    command = ProMPPolicy.read_metadata(str(first))["training"]["command"]
    assert command == ("promp-gym fit promp_gym/ViaPoint-v0 --n-demos 8 --width-factor 1.5 --regularization jerk "
                       "--eval-episodes 2")
    assert main(shlex.split(command)[1:] + ["--out", str(tmp_path / "b.npz")]) == 0
    policy, _ = fit_task("promp_gym/ViaPoint-v0", eval_episodes=2, n_demos=8, regularization="jerk", jerk_weight=1e-10)
    assert policy.metadata["training"]["command"] is None
    assert policy.metadata["training"]["fit"]["jerk_weight"] == 1e-10


def test_an_explicit_out_replaces_a_policy_and_no_out_overwrites_demonstrations(tmp_path, capsys, monkeypatch):
    """``--out`` naming the shipped file replaces it on purpose, whatever command wrote it (only the
    default ``--out`` is guarded); a policy is never written over a demonstrations file, given as
    ``--demos`` or not."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "policies").mkdir()
    target = tmp_path / "policies" / "ViaPoint-v0.npz"
    target.write_bytes(open(SHIPPED, "rb").read())
    assert main(["fit", "ViaPoint-v0", "--n-demos", "8", "--eval-episodes", "2", "--out", str(target)]) == 0
    assert ProMPPolicy.read_metadata(str(target))["training"]["command"] == (
        "promp-gym fit promp_gym/ViaPoint-v0 --n-demos 8 --eval-episodes 2")
    demos = tmp_path / "d.npz"
    assert main(["demos", "ViaPoint-v0", "--n", "2", "--out", str(demos)]) == 0
    raw = demos.read_bytes()
    capsys.readouterr()
    for cmd in (["fit", "ViaPoint-v0", "--n-demos", "8", "--eval-episodes", "2"],
                ["train", "ViaPoint-v0", "--episodes", "4", "--no-progress", "--out-dir", str(tmp_path / "run")]):
        assert main(cmd + ["--out", str(demos)]) == 2
        assert "is a demonstrations file; writing policy over it would destroy it" in capsys.readouterr().err
    assert demos.read_bytes() == raw and not (tmp_path / "run").exists()


def test_cli_errors_name_its_flags_and_a_closed_pipe_ends_quietly(tmp_path, capsys, monkeypatch):
    """Errors named the Python arguments (n, policies_dir, names) rather than --n, --policies, --set;
    `promp-gym evaluate | head` printed "error: [Errno 32] Broken pipe" (a fifth probe)."""
    assert main(["demos", "ViaPoint-v0", "--n", "0", "--out", str(tmp_path / "d.npz")]) == 2
    assert "--n must be a positive integer, got 0" in capsys.readouterr().err
    assert main(["demos", "BoxPushing-v1", "--set", "nosuch", "--out", str(tmp_path / "d.npz")]) == 2
    assert "--set 'nosuch': promp_gym/BoxPushing-v1 has the demonstration sets ['box_2m'" in capsys.readouterr().err
    assert main(["evaluate", "--policies", str(tmp_path / "nonexist")]) == 2
    assert "--policies '" in capsys.readouterr().err

    def closed(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("promp_gym.cli._run", closed)
    assert main(["evaluate"]) == 1
    assert "Broken pipe" not in capsys.readouterr().err


def test_train_runs_on_the_workers_it_is_given(tmp_path, capsys):
    """``--n-envs 2`` reaches the loop (it was not checked that it did): the refinement records two
    workers and the file's command names them."""
    j = tmp_path / "train.json"
    assert main(["train", "ViaPoint-v0", "--algo", "power", "--episodes", "20", "--eval-episodes", "2",
                 "--n-envs", "2", "--out", str(tmp_path / "p.npz"), "--out-dir", str(tmp_path / "run"),
                 "--no-progress", "--json", str(j)]) == 0
    out = json.loads(j.read_text())
    assert out["refinement"]["n_envs"] == 2 and out["command"].endswith(" --n-envs 2")


def test_a_train_run_on_two_workers_records_them_in_its_command():
    """The refinement's provenance records n_envs, so a file trained with --n-envs 2 was not rewritten
    byte for byte by its own recorded command (which left --n-envs out)."""
    from promp_gym.pipelines import train_command

    base = train_command("promp_gym/ViaPoint-v0", "power", 30, 0, 10)
    assert "--n-envs" not in base
    assert train_command("promp_gym/ViaPoint-v0", "power", 30, 0, 10, 2) == base + " --n-envs 2"


def test_python_dash_m_promp_gym_is_the_command_line():
    """``python -m promp_gym`` said "No module named promp_gym.__main__"."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "promp_gym", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("usage: promp-gym") and "evaluate" in out.stdout


def _spy_plot(monkeypatch):
    """Record what ``plot`` asks of the recorder, the rollouts and the drawing; run 2 episodes of each."""
    import promp_gym.demonstrations
    import promp_gym.plotting

    seen = {}
    record, roll = promp_gym.demonstrations.collect_demonstrations, promp_gym.plotting.rollout_observations
    draw = promp_gym.plotting.plot_distributions

    def recording(env_id, n, seed, **kwargs):
        seen["demos"] = dict(n=n, seed=seed, **kwargs)
        return record(env_id, n=2, seed=seed, **kwargs)

    def rolling(policy, env_id, n, seed=0, **kwargs):
        seen["repro"] = dict(n=n, seed=seed, **kwargs)
        return roll(policy, env_id, 2, seed=seed, **kwargs)

    def drawing(*args, **kwargs):
        seen["draw"] = args
        return draw(*args, **kwargs)

    monkeypatch.setattr(promp_gym.demonstrations, "collect_demonstrations", recording)
    monkeypatch.setattr(promp_gym.plotting, "rollout_observations", rolling)
    monkeypatch.setattr(promp_gym.plotting, "plot_distributions", drawing)
    return seen


def test_demos_records_200_episodes_by_default(tmp_path, monkeypatch):
    """``promp-gym demos TASK`` without --n recorded another number of episodes than the documented 200."""
    import promp_gym.demonstrations

    seen, record = {}, promp_gym.demonstrations.collect_demonstrations
    monkeypatch.setattr(promp_gym.demonstrations, "collect_demonstrations",
                        lambda env_id, n, seed: seen.update(n=n) or record(env_id, n=1, seed=seed))
    assert main(["demos", "ViaPoint-v0", "--out", str(tmp_path / "d.npz")]) == 0
    assert seen["n"] == 200


def test_fit_seed_reaches_the_recorded_demonstrations(tmp_path):
    """``fit --seed 3`` recorded its demonstrations with the task's default seed, not 3."""
    out = tmp_path / "p.npz"
    assert main(["fit", "ViaPoint-v0", "--seed", "3", "--n-demos", "5", "--eval-episodes", "2", "--out", str(out)]) == 0
    assert ProMPPolicy.read_metadata(str(out))["training"]["demo_seed"] == 3


def _no_training(monkeypatch, seen=None):
    """Replace the train pipeline: record its arguments and stop like Ctrl-C (exit 130)."""
    import promp_gym.cli

    def stop(*args, **kwargs):
        if seen is None:
            raise AssertionError("training ran")
        seen.update(kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(promp_gym.cli, "train_task", stop)


def test_train_default_run_folder_is_named_by_task_algorithm_and_seed(tmp_path, monkeypatch):
    """Two ``train`` runs with other --seed values shared (and replaced) one runs/ folder."""
    monkeypatch.chdir(tmp_path)
    seen = {}
    _no_training(monkeypatch, seen)
    assert main(["train", "ViaPoint-v0", "--algo", "power", "--seed", "3"]) == 130
    assert seen["out_dir"] == os.path.join("runs", "ViaPoint-v0-power-3")


def test_train_refuses_an_unwritable_out_dir_before_training(tmp_path, monkeypatch):
    """An --out-dir under a regular file was found only when the first checkpoint was written, after training."""
    (tmp_path / "afile").write_text("x")
    _no_training(monkeypatch)
    assert main(["train", "ViaPoint-v0", "--out", str(tmp_path / "p.npz"), "--out-dir",
                 str(tmp_path / "afile" / "run")]) == 2


def test_train_refuses_json_over_a_policy_file_before_training(tmp_path, monkeypatch, capsys):
    """``train --json`` aimed at a policy file trained first and then wrote its rows over the policy."""
    import shutil

    pol = tmp_path / "pol.npz"
    shutil.copy(SHIPPED, pol)
    _no_training(monkeypatch)
    assert main(["train", "ViaPoint-v0", "--out", str(tmp_path / "p.npz"), "--out-dir", str(tmp_path / "run"),
                 "--json", str(pol)]) == 2
    assert "--json" in capsys.readouterr().err and ProMPPolicy.load(str(pol)).env_id == "promp_gym/ViaPoint-v0"


def test_writability_is_probed_before_any_work(tmp_path, monkeypatch):
    """``demos --out`` in a folder that takes no new file (/proc) recorded every episode before failing."""
    import promp_gym.demonstrations

    import tempfile

    try:
        tempfile.NamedTemporaryFile(dir="/proc").close()
        refuses = False
    except OSError:
        refuses = os.path.isdir("/proc")
    if not refuses:
        pytest.skip("needs /proc, a folder that refuses new files")

    def fail(*args, **kwargs):
        raise AssertionError("demonstrations recorded")

    monkeypatch.setattr(promp_gym.demonstrations, "collect_demonstrations", fail)
    assert main(["demos", "ViaPoint-v0", "--n", "1", "--out", "/proc/promp-gym-probe.npz"]) == 2


def test_plot_draws_200_episodes_of_each_distribution_by_default(tmp_path, monkeypatch):
    """``plot`` without --n drew fewer episodes than the documented 200 of each distribution."""
    seen = _spy_plot(monkeypatch)
    assert main(["plot", "ViaPoint-v0", "--out", str(tmp_path / "p.png")]) == 0
    assert seen["demos"]["n"] == seen["repro"]["n"] == 200


def test_plot_uses_seeds_apart_from_the_training_demonstrations(tmp_path, monkeypatch):
    """``plot`` redrew the very demonstrations the policy was fitted to, or reused the demos' seeds for its rollouts."""
    seen = _spy_plot(monkeypatch)
    assert main(["plot", "ViaPoint-v0", "--n", "3", "--out", str(tmp_path / "p.png")]) == 0
    training = ProMPPolicy.read_metadata(SHIPPED)["training"]
    trained = set(range(training["demo_seed"], training["demo_seed"] + training["demonstrations"]))
    demo, repro = (set(range(seen[k]["seed"], seen[k]["seed"] + 3)) for k in ("demos", "repro"))
    assert not demo & trained and not repro & trained and not demo & repro


def test_plot_runs_the_reproductions_on_the_policys_task_variant(tmp_path, monkeypatch):
    """The reproductions of a policy of a task variant ran on the default task (only the demos on the variant)."""
    shipped = ProMPPolicy.load(SHIPPED)
    variant = ProMPPolicy(shipped.promp, "promp_gym/ViaPoint-v0", env_kwargs={"tolerance": 0.2},
                          metadata=shipped.metadata, **shipped.controller_kwargs)
    variant.save(str(tmp_path / "variant.npz"))
    seen = _spy_plot(monkeypatch)
    assert main(["plot", "ViaPoint-v0", "--policy", str(tmp_path / "variant.npz"), "--n", "2",
                 "--out", str(tmp_path / "v.png")]) == 0
    assert seen["repro"]["env_kwargs"] == {"tolerance": 0.2} == seen["demos"]["env_kwargs"]


def test_plot_marks_the_tasks_via_points(tmp_path, monkeypatch):
    """``plot ViaPoint-v0`` left the task's via-points off the figure."""
    import gymnasium as gym

    seen = _spy_plot(monkeypatch)
    assert main(["plot", "ViaPoint-v0", "--n", "2", "--out", str(tmp_path / "p.png")]) == 0
    base = gym.make("promp_gym/ViaPoint-v0").unwrapped
    np.testing.assert_array_equal(seen["draw"][4], base.via_times)
    np.testing.assert_array_equal(seen["draw"][5], base.via_targets)


def test_render_seed_reaches_the_env_and_the_policy(tmp_path):
    """``render --seed 3`` showed an episode of another seed than 3 (the env's reset or the policy's sampling)."""
    import gymnasium as gym
    from matplotlib.image import imread

    assert main(["render", "QuadLinkViaPoint-v1", "--seed", "3", "--out", str(tmp_path / "r.png")]) == 0
    task = "promp_gym/QuadLinkViaPoint-v1"   # (its controller samples: the frame depends on the policy's seed)
    policy = ProMPPolicy.load(os.path.join(os.path.dirname(SHIPPED), "QuadLinkViaPoint-v1.npz"), env=task, seed=3)
    env = gym.make(task, render_mode="rgb_array", **policy.env_kwargs)
    obs, _ = env.reset(seed=3)
    state, done = None, False
    while not done:
        act, state = policy.predict(obs, state=state)
        obs, _, term, trunc, _ = env.step(act)
        done = term or trunc
    frame = env.render()
    env.close()
    got = (imread(str(tmp_path / "r.png"))[..., :3] * 255).round().astype(np.uint8)
    np.testing.assert_array_equal(got, frame[..., :3])


def test_a_refused_command_leaves_no_folder_behind(tmp_path, capsys):
    """``demos --n 0 --out new/d.npz`` exited 2 but had already made ``new/`` (the writability probe made it)."""
    assert main(["demos", "ViaPoint-v0", "--n", "0", "--out", str(tmp_path / "new" / "deeper" / "d.npz")]) == 2
    assert "--n" in capsys.readouterr().err and not (tmp_path / "new").exists()
