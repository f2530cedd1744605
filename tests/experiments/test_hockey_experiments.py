"""promp_gym.experiments.hockey (Fig. 2.12 / Table 2.4) and ``promp-gym plot promp_gym/Hockey-v0``.

One real run (seed 0, two executions per primitive) is shared by the tests; the full benchmark
is ``scripts/bench_hockey.py`` (its smoke test is slow-marked in tests/scripts/test_bench_hockey.py).
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import promp_gym.experiments.hockey as hx  # noqa: E402
from promp_gym.cli import main  # noqa: E402

COSTS = ("distance_cost", "angle_cost", "combination_cost")


@pytest.fixture(scope="module")
def result():
    return hx.run_experiments(seed=0, episodes=2, conditioned_episodes=2)


def test_costs_of_table_2_4():
    c = hx.costs([0.0, 3.0, -6.0], [1.5, 1.6, 1.3])
    np.testing.assert_allclose(c["distance_cost"], [0.0, 1.0, 4.0], rtol=1e-12)      # (angle / 3 deg)^2
    np.testing.assert_allclose(c["angle_cost"], [0.0, 1.0, 4.0], rtol=1e-9)          # ((d - 1.5) / 0.1)^2
    np.testing.assert_allclose(c["combination_cost"], c["distance_cost"] + c["angle_cost"])


def test_bad_arguments_name_the_argument():
    with pytest.raises(ValueError, match="episodes"):
        hx.run_experiments(episodes=0)
    with pytest.raises(ValueError, match="n_basis"):
        hx.run_experiments(n_basis=1.5)


def test_regularization_is_checked_and_recorded(result):
    for bad in ((1e-5,), (0.0, 1e-3), "small", (1e-5, float("nan"))):
        with pytest.raises(ValueError, match="regularization"):
            hx.run_experiments(regularization=bad)
    assert result["settings"]["regularization"] == list(hx.REGULARIZATION) == [1e-5, 1e-3]


def test_cost_ratio_interval():
    # constant samples: every resample has the same ratio
    assert hx.cost_ratio_interval([1.0, 1.0, 1.0], [2.0, 2.0]) == pytest.approx([2.0, 2.0], rel=1e-12)
    rng = np.random.default_rng(3)
    demo, rep = rng.chisquare(1, 10), rng.chisquare(1, 50)
    lo, hi = hx.cost_ratio_interval(demo, rep, n_boot=4000, seed=1)
    point = rep.mean() / demo.mean()
    assert lo < point < hi
    # ten chi-square(1) demonstrations alone move the ratio by tens of percent
    assert hi / lo > 1.5
    # seeded: the same interval again; more executions and demonstrations narrow it
    assert hx.cost_ratio_interval(demo, rep, n_boot=4000, seed=1) == [lo, hi]
    lo2, hi2 = hx.cost_ratio_interval(rng.chisquare(1, 1000), rng.chisquare(1, 1000), n_boot=4000, seed=1)
    assert hi2 - lo2 < 0.5 * (hi - lo) and lo2 < 1.0 < hi2
    for kwargs, name in (({"n_boot": 0}, "n_boot"), ({"level": 1.0}, "level")):
        with pytest.raises(ValueError, match=name):
            hx.cost_ratio_interval(demo, rep, **kwargs)
    with pytest.raises(ValueError, match="demo_costs and rep_costs"):
        hx.cost_ratio_interval([1.0], rep)


def test_run_reports_every_primitive(result):
    assert set(result["demonstrations"]) == {"distance", "angle"}
    assert set(result["reproductions"]) == set(hx.PRIMITIVES)
    assert result["settings"]["fit"]["n_basis"] == hx.N_BASIS == 15
    for name, row in {**result["demonstrations"], **result["reproductions"]}.items():
        assert len(row["rest_positions"]) == row["episodes"] and row["unstable"] == 0, name
        for c in COSTS:
            assert np.isfinite(row[c]["mean"]) and row[c]["mean"] >= 0, (name, c)
        assert row["combination_cost"]["mean"] == pytest.approx(row["distance_cost"]["mean"] + row["angle_cost"]["mean"])
        # the costs are those of the recorded resting positions
        ang, dist = np.array(row["rest_positions"]).T
        assert row["distance_cost"]["mean"] == pytest.approx(np.mean(hx.costs(ang, dist)["distance_cost"]))
    assert result["demonstrations"]["distance"]["episodes"] == 10 == result["demonstrations"]["angle"]["episodes"]
    lo, hi = result["settings"]["conditioned_context_range"]
    assert all(lo <= a <= hi for a in result["reproductions"]["conditioned"]["target_angles"])
    assert lo < -10 and hi > 5               # the angle set's resting angles span the demonstrated range


def test_plot_command_draws_the_resting_positions(result, tmp_path, capsys, monkeypatch):
    calls = []

    def cached(**kwargs):
        calls.append(kwargs)
        return result

    monkeypatch.setattr(hx, "run_experiments", cached)
    out = tmp_path / "hockey.png"
    assert main(["plot", "promp_gym/Hockey-v0", "--out", str(out), "--n", "2", "--seed", "0"]) == 0
    assert calls == [{"seed": 0, "episodes": 2, "conditioned_episodes": 2}]
    assert out.stat().st_size > 10_000 and str(out) in capsys.readouterr().out


def test_fit_and_train_refuse_the_goal_task_clearly(capsys):
    for cmd in ("fit", "train"):
        assert main([cmd, "promp_gym/Hockey-v0"]) == 2
        assert "no 'fit' settings" in capsys.readouterr().err
