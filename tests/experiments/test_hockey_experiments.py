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
    return hx.run_experiments(seed=0, episodes=2, conditioned_episodes=2, teacher_episodes=2,
                              diagnosis_episodes=2)


def test_costs_of_table_2_4():
    c = hx.costs([0.0, 3.0, -6.0], [1.5, 1.6, 1.3])
    np.testing.assert_allclose(c["distance_cost"], [0.0, 1.0, 4.0], rtol=1e-12)      # (angle / 3 deg)^2
    np.testing.assert_allclose(c["angle_cost"], [0.0, 1.0, 4.0], rtol=1e-9)          # ((d - 1.5) / 0.1)^2
    np.testing.assert_allclose(c["combination_cost"], c["distance_cost"] + c["angle_cost"])


def _info(angle, distance, hit=True, unstable=False, success=False):
    info = {"rest_angle": angle, "rest_distance": distance, "is_success": success, "n_torque_clipped": 0, "hit": hit}
    if unstable:
        info["sim_unstable"] = True
    return info


def test_unstable_and_missed_shots_are_left_out_of_the_costs_and_counted():
    """A blown-up shot (the env resets the data) and a shot whose blade missed the puck both rest at
    angle 0, distance 0: the distance-set cost ``(angle / 3 deg)^2`` would score them 0, the best.
    They are left out of every cost and counted (``unstable``, ``missed``, ``unscored``)."""
    good = [hx._shot_row(_info(a, 1.5, success=True)) for a in (3.0, -3.0, 3.0)]     # distance cost 1 each
    blown = hx._shot_row(_info(0.0, 0.0, unstable=True))
    missed = hx._shot_row(_info(0.0, 0.0, hit=False))
    assert (blown["sim_unstable"], blown["hit"], missed["sim_unstable"], missed["hit"]) == (True, True, False, False)
    row = hx.stats(good + [blown, missed])
    assert row["distance_cost"]["mean"] == pytest.approx(1.0, rel=1e-12)          # 0.6 with the two zeros kept
    assert row["angle_cost"]["mean"] == pytest.approx(0.0, abs=1e-12)             # 45 with them
    assert row["distance"]["mean"] == pytest.approx(1.5) and row["angle"]["min"] == -3.0
    assert (row["episodes"], row["scored"], row["unscored"], row["unstable"], row["missed"]) == (5, 3, 2, 1, 1)
    assert row["unscored_shots"] == [3, 4] and len(row["rest_positions"]) == 5
    assert row["success_rate"] == pytest.approx(0.6)                               # over every shot
    np.testing.assert_array_equal(hx.scored_mask(row), [True, True, True, False, False])
    # the bad shots do not lower the cost, wherever they are; a clean row is unchanged
    assert hx.stats([blown] + good + [missed])["distance_cost"]["mean"] == row["distance_cost"]["mean"]
    clean = hx.stats(good)
    assert clean["unscored"] == 0 and clean["distance_cost"] == row["distance_cost"]
    # a row of nothing but bad shots has no cost rather than the best one
    empty = hx.stats([blown, missed])
    assert np.isnan(empty["distance_cost"]["mean"]) and empty["unscored"] == 2
    # infos without the flag (recorded before it existed): a hit means the puck moved
    legacy = {k: v for k, v in _info(0.0, 0.0).items() if k != "hit"}
    assert not hx._shot_row(legacy)["hit"] and hx._shot_row({**legacy, "rest_distance": 1.2})["hit"]
    assert hx.scored_mask({"rest_positions": [[0.0, 1.0]] * 2}).tolist() == [True, True]


def test_the_experiment_functions_name_bad_input():
    """A gym.make'd env crashed with "'OrderEnforcing' object has no attribute 'dynamics_model'";
    1-D or mis-sized weights, and angles and distances of different lengths, failed inside numpy;
    stats of no rows returned a NaN success rate (a fourth probe)."""
    import gymnasium as gym

    from promp_gym import ProMP
    from promp_gym.core import GaussianBasis

    promp = ProMP(GaussianBasis(3), 7, np.zeros(21), np.eye(21) * 1e-4)
    made = gym.make(hx.ENV_ID)
    with pytest.raises(TypeError, match="env must be a Hockey-v0 environment"):
        hx.execute(gym.make("promp_gym/ViaPoint-v0"), promp, 1, 0)
    assert hx._hockey_env(made) is made.unwrapped
    for bad in (promp.weight_mean, np.zeros((1, 5))):
        with pytest.raises(ValueError, match=r"weights must be \(n, 21\) weight vectors"):
            hx.playback(made, promp, bad)
    with pytest.raises(ValueError, match="angle and distance must have one value per shot"):
        hx.costs([0.0, 3.0, 1.0], [1.5, 1.6])
    # a column of angles against a row of distances broadcast to a (3, 3) table of every pair
    with pytest.raises(ValueError, match=r"one value per shot .* got shapes \(3, 1\) and \(3,\)"):
        hx.costs([[1.0], [-2.0], [3.0]], [1.5, 1.9, 1.4])
    assert hx.costs(2.0, [1.5, 1.6])["combination_cost"].shape == (2,)      # a scalar still broadcasts
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got True"):
        hx.cost_ratio_interval([1.0, 2.0], [1.0, 3.0], seed=True)
    with pytest.raises(ValueError, match="rows must hold at least one execution"):
        hx.stats([])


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


def test_execution_settings_are_checked_and_recorded(result):
    for kwargs, name in (({"feedback": "state"}, "feedback"), ({"tracking_gains": (1.0,)}, "tracking_gains"),
                         ({"tracking_gains": (-1.0, 2.0)}, "tracking_gains"),
                         ({"teacher_episodes": -1}, "teacher_episodes"),
                         ({"covariance_target": "exact", "episodes": 1, "conditioned_episodes": 1,
                           "teacher_episodes": 0}, "covariance_target")):
        with pytest.raises(ValueError, match=name):
            hx.run_experiments(**kwargs)
    s = result["settings"]
    assert (s["feedback"], s["covariance_target"], s["tracking_gains"], s["teacher_episodes"]) == \
        ("reference", "closed_loop", list(hx.TRACKING_GAINS), 2)
    # the teacher's fresh shots: same sets, other reset seeds than the demonstrations
    assert set(result["teacher"]) == {"distance", "angle"}
    for name, row in result["teacher"].items():
        assert row["episodes"] == 2 and row["rest_positions"] != result["demonstrations"][name]["rest_positions"][:2]


def test_context_features_are_checked_and_recorded(result):
    """(f)'s context vector: ``[a, a^2]`` by default, the thesis's ``a`` on request; anything else is named."""
    with pytest.raises(ValueError, match="context_features"):
        hx.run_experiments(context_features="rbf")
    assert result["settings"]["context_features"] == hx.CONTEXT_FEATURES[0] == "quadratic"
    assert len(result["reproductions"]["conditioned"]["rest_positions"]) == 2


def test_playing_back_a_demonstrations_own_fit_repeats_its_shot(result):
    """The diagnosis rows: each demonstration's 15-basis fit, played back through the stiff reference
    loop, lands where the demonstration did (seed 0, measured: worst 0.40 deg and 0.057 m over the 20,
    +0.01 to +0.02 m on average; the fit smooths the impact, so not exactly); ProMP samples are
    ``episodes`` further shots."""
    for name in ("distance", "angle"):
        demo = np.array(result["demonstrations"][name]["rest_positions"])
        own = np.array(result["diagnosis"][name]["demo_fits"]["rest_positions"])
        assert own.shape == demo.shape == (10, 2)
        assert np.max(np.abs(own[:, 0] - demo[:, 0])) < 1.0 and np.max(np.abs(own[:, 1] - demo[:, 1])) < 0.1, name
        for row in ("promp_samples", "demo_midpoints", "empirical_samples"):
            assert result["diagnosis"][name][row]["episodes"] == 2, row


def test_playback_reference_is_the_played_trajectory():
    """``playback``: the reference the env's computed-torque loop tracks is the weights' trajectory
    itself, ``reference_state()[:7]`` after step ``t`` equal to ``q[t + 1] = Psi((t + 1) / T) w`` to
    rounding (the env integrates velocity first; starting at the first difference and commanding
    the differences of the differences left the reference one step early, q[t + 2] - (q[1] - q[0]),
    2.9e-3 rad off on a strike)."""
    from promp_gym.core.promp import ProMP
    from promp_gym.tasks.hockey.demonstrator import StrikePlan
    from promp_gym.tasks.hockey.env import HockeyEnv, start_posture

    env = HockeyEnv(kp=hx.TRACKING_GAINS[0], kd=hx.TRACKING_GAINS[1])
    plan = StrikePlan(env.model, start_posture(), 5.0, 1.5)
    traj = np.array([plan(t)[0] for t in np.arange(env.horizon + 1) * env.dt])
    promp = ProMP.fit([traj, traj], n_basis=hx.N_BASIS, dt=env.dt)
    w = promp.weight_mean
    q = promp.basis_matrix(np.arange(env.horizon + 1) / env.horizon)[:, : promp.n_dof] @ w

    class Recorder:
        """The env, recording the reference after reset()/set_reference_state() and every step."""

        def __init__(self, inner):
            self.inner, self.refs, self.clipped = inner, [], []

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def set_reference_state(self, y):
            self.inner.set_reference_state(y)
            self.refs.append(self.inner.reference_state()[: promp.n_dof].copy())

        def step(self, action):
            self.clipped.append(np.max(np.abs(action)) > self.inner.acceleration_limit)
            out = self.inner.step(action)
            self.refs.append(self.inner.reference_state()[: promp.n_dof].copy())
            return out

    rec = Recorder(env)
    try:
        row, = hx.playback(rec, promp, [w])
    finally:
        env.close()
    refs = np.array(rec.refs)
    assert refs.shape == q.shape and not any(rec.clipped) and not row["sim_unstable"]
    assert np.max(np.abs(refs - q)) < 1e-12
    assert row["hit"] and row["distance"] > 0.5


def test_reference_feedback_starts_the_reference_in_the_promp_and_tracks_it():
    """``execute(feedback="reference")``: the controller acts on the env's reference state, whose start is a
    sample of the ProMP's start distribution; with ``"measured"`` the reference starts at the arm."""
    from promp_gym.control.model_based import ModelBasedController
    from promp_gym.core.promp import ProMP
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.tasks.hockey.env import HockeyEnv

    ds = collect_demonstration_sets(hx.ENV_ID, names=["distance"], seed=0)["distance"]
    promp = ProMP.fit(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
    env = HockeyEnv(kp=hx.TRACKING_GAINS[0], kd=hx.TRACKING_GAINS[1])
    seen = []
    real_act = ModelBasedController.act

    def spy(self, y, t, rng=None, deterministic=False):
        if t == 0:
            seen.append((np.array(y), env.state_from_observation(env._get_obs())))
        return real_act(self, y, t, rng, deterministic)

    ModelBasedController.act = spy
    try:
        rows = {fb: hx.execute(env, promp, 2, 0, feedback=fb) for fb in hx.FEEDBACK}
    finally:
        ModelBasedController.act = real_act
    (ref0, arm0), (ref1, arm1), (meas0, arm2), _ = seen
    assert np.max(np.abs(ref0 - arm0)) > 1e-4 and np.max(np.abs(ref1 - ref0)) > 1e-4   # ProMP start samples
    np.testing.assert_array_equal(meas0, arm2)                                          # measured: the arm
    for fb, r in rows.items():
        assert len(r) == 2 and all(np.isfinite(x["distance"]) and not x["sim_unstable"] for x in r), fb
    with pytest.raises(ValueError, match="feedback"):
        hx.execute(env, promp, 1, 0, feedback="state")


def test_deterministic_execution_shoots_the_mean():
    """``execute(deterministic=True)``: the reference starts at the ProMP's start mean and the
    controller adds no noise, so the shot does not depend on the seed; the stochastic one does."""
    from promp_gym.core.promp import ProMP
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.tasks.hockey.env import HockeyEnv

    ds = collect_demonstration_sets(hx.ENV_ID, names=["distance"], seed=0)["distance"]
    promp = ProMP.fit(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
    env = HockeyEnv(kp=hx.TRACKING_GAINS[0], kd=hx.TRACKING_GAINS[1])
    try:
        det = [hx.execute(env, promp, 1, s, deterministic=True)[0]["distance"] for s in (0, 1)]
        sto = [hx.execute(env, promp, 1, s)[0]["distance"] for s in (0, 1)]
        # episode i is reset with its own seed (10000 + i): on the measured state the reset postures differ,
        # so two noise-free shots of one call do too (with reference feedback the PD pulls the arm onto the
        # same reference before the strike, and they agree)
        measured = [row["distance"] for row in hx.execute(env, promp, 2, 0, deterministic=True, feedback="measured")]
    finally:
        env.close()
    assert det[0] == det[1]
    assert sto[0] != sto[1]
    assert abs(measured[0] - measured[1]) > 1e-3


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
    # meaningless samples are refused rather than giving [nan, nan] or a flattened ratio
    for bad_demo, match in (([1.0, np.nan, 2.0], "finite"), ([0.0, 0.0, 0.0], "not all zero"),
                            ([[1.0, 2.0], [3.0, 4.0]], "1-D")):
        with pytest.raises(ValueError, match=match):
            hx.cost_ratio_interval(bad_demo, rep)


def test_execute_and_run_experiments_check_their_counts_and_seeds_before_any_work():
    """A negative or fractional number of executions, goals of another length and a fractional seed are
    named errors (they returned [], raised deep inside numpy, or truncated the seed for the
    demonstrations and failed ten seconds later)."""
    for n, match in ((-1, "n must be a positive integer"), (2.5, "n must be a positive integer")):
        with pytest.raises(ValueError, match=match):
            hx.execute(None, None, n, 0)
    with pytest.raises(ValueError, match=r"goals must hold one .* per execution \(2\), got 1"):
        hx.execute(None, None, 2, 0, goals=[(0.0, 1.5)])
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        hx.execute(None, None, 2, 1.5)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        hx.run_experiments(seed=1.5, episodes=2, conditioned_episodes=2, teacher_episodes=0, diagnose=False)


def test_run_reports_every_primitive(result):
    assert set(result["demonstrations"]) == {"distance", "angle"}
    assert set(result["reproductions"]) == set(hx.PRIMITIVES)
    assert result["settings"]["fit"]["n_basis"] == hx.N_BASIS == 15
    for name, row in {**result["demonstrations"], **result["reproductions"]}.items():
        assert len(row["rest_positions"]) == row["episodes"] and row["unstable"] == 0 == row["unscored"], name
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
    assert calls == [{"seed": 0, "episodes": 2, "conditioned_episodes": 2, "teacher_episodes": 0,
                     "diagnose": False}]
    assert out.stat().st_size > 10_000 and str(out) in capsys.readouterr().out


def test_fit_and_train_refuse_the_goal_task_clearly(capsys, tmp_path):
    """The goal task has no fitted policy to ship; ``train`` refines its conditioned primitive with
    contextual REPS only (tests/test_cli.py runs it) and names that for another algorithm."""
    assert main(["fit", "promp_gym/Hockey-v0", "--out", str(tmp_path / "f.npz")]) == 2
    assert "no 'fit' settings" in capsys.readouterr().err
    assert main(["train", "promp_gym/Hockey-v0", "--algo", "reps", "--out", str(tmp_path / "t.npz"),
                 "--out-dir", str(tmp_path / "run")]) == 2
    assert "--algo must be contextual_reps, got 'reps'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_impact_speed_is_the_strikes_planned_speed():
    """``impact_speeds``: the kinematic blade speed of a ProMP fitted to one noise-free strike, at the
    planned impact instant, is the strike's planned speed (the fit's 15 bases smooth the swing: 2 %)."""
    from promp_gym.core.promp import ProMP
    from promp_gym.tasks.hockey.demonstrator import IMPACT_TIME, StrikePlan
    from promp_gym.tasks.hockey.env import HockeyEnv, start_posture

    env = HockeyEnv()
    for aim, speed in ((0.0, 1.5), (15.0, 2.0)):
        plan = StrikePlan(env.model, start_posture(), aim, speed)
        q = np.array([plan(t)[0] for t in np.arange(env.horizon + 1) * env.dt])
        promp = ProMP.fit([q, q], n_basis=hx.N_BASIS, dt=env.dt)
        got = hx.impact_speeds(env.model, promp, promp.weight_mean, IMPACT_TIME)[0]
        assert got == pytest.approx(speed, rel=0.02), (aim, got)
        # half-way down the hit the blade is slower: the time scaling is the ProMP's
        assert hx.impact_speeds(env.model, promp, promp.weight_mean, IMPACT_TIME - 0.1)[0] < 0.8 * speed
    with pytest.raises(ValueError, match="t_impact"):
        hx.impact_speeds(env.model, promp, promp.weight_mean, 1.5)
    with pytest.raises(ValueError, match="weights"):
        hx.impact_speeds(env.model, promp, promp.weight_mean[:-1])


def test_impact_speed_diagnosis_separates_the_curved_part():
    """Seed-0 demonstration sets, 1000 ProMP samples (default_rng(0)): the sampled spread of the
    first-order part matches its analytic ``sqrt(g^T Sigma g)`` within 10 %; the straight-shot set is a
    nearly linear family (remainder < 1 % of the speed spread), while on the angle set the ProMP's
    samples spread their impact speed more than the demonstrations do (measured 0.062 vs 0.038 m/s)
    because the remainder no longer cancels part of the linear term (fits' correlation -0.47)."""
    from promp_gym.core.promp import ProMP
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.tasks.hockey.env import HockeyEnv

    sets = collect_demonstration_sets(hx.ENV_ID, seed=0)
    model = HockeyEnv().model
    out = {}
    for name, ds in sets.items():
        promp = ProMP.fit(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
        fits = hx.own_fits(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
        samples = np.random.default_rng(0).multivariate_normal(promp.weight_mean, promp.weight_cov, 1000)
        out[name] = d = hx.impact_speed_diagnosis(model, promp, fits, samples)
        assert d["promp_samples"]["linear"]["std"] == pytest.approx(d["linear_std_of_promp"], rel=0.1), name
        assert d["demo_fits"]["n"] == 10 and d["promp_samples"]["n"] == 1000
    dist, ang = out["distance"], out["angle"]
    assert dist["promp_samples"]["remainder"]["std"] < 0.01 * dist["promp_samples"]["speed"]["std"]
    assert ang["promp_samples"]["speed"]["std"] > 1.3 * ang["demo_fits"]["speed"]["std"]
    assert ang["demo_fits"]["corr_linear_remainder"] < -0.2 < ang["promp_samples"]["corr_linear_remainder"]


def test_the_speed_distance_correlation_leaves_unscored_shots_out():
    """An unscored shot (nan distance: blown up or missed, resting at 0 m) is left out of the correlation of
    the impact speed with the resting distance instead of pulling it (or making it nan)."""
    from promp_gym.core.promp import ProMP
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.tasks.hockey.env import HockeyEnv

    ds = collect_demonstration_sets(hx.ENV_ID, ["distance"], seed=0)["distance"]
    promp = ProMP.fit(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
    fits = hx.own_fits(ds.positions(), n_basis=hx.N_BASIS, dt=ds.dt)
    model = HockeyEnv().model
    speeds = hx.impact_speeds(model, promp, fits)
    dist = 1.0 + 2.0 * speeds + np.linspace(0.0, 0.05, len(fits))
    with_gap = dist.copy()
    with_gap[3] = np.nan
    d = hx.impact_speed_diagnosis(model, promp, fits, fits[:3], distances={"demo_fits": with_gap})
    keep = np.arange(len(fits)) != 3
    expected = np.corrcoef(speeds[keep], dist[keep])[0, 1]
    assert d["demo_fits"]["corr_speed_distance"] == pytest.approx(expected, rel=1e-12)


def test_diagnosis_rows_carry_the_impact_speed(result):
    for name in ("distance", "angle"):
        d = result["diagnosis"][name]["impact_speed"]
        assert d["t_impact"] == pytest.approx(0.55) and d["demo_fits"]["n"] == 10 and d["promp_samples"]["n"] == 2
        assert -1 <= d["demo_fits"]["corr_speed_distance"] <= 1
