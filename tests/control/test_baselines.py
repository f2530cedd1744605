"""The Table 2.2 baselines: DMP, inverse-covariance controller, model-free Gaussian controller."""
import numpy as np
import pytest

import promp_gym
from promp_gym.control.baselines import DMPController, InverseCovarianceController, ModelFreeGaussianController
from promp_gym.tasks.via_point.batch import rollout_batch
from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator
from promp_gym.tasks.via_point.env import ViaPointEnv

DT, T = 0.01, 100


def _smooth_trajectory(d=1):
    t = np.arange(T + 1) * DT
    q = np.stack([np.sin(2 * np.pi * t) * (1 + 0.5 * j) + t ** 2 for j in range(d)], axis=1)
    return q


def _lqr_demos(n, seed, noise=0.0):
    """States and actions of a linear-Gaussian policy: the LQR gains plus action noise of std ``noise``."""
    env = ViaPointEnv()
    gains = LQRDemonstrator(env).gains
    rng = np.random.default_rng(seed)

    def act(y, t):
        return np.concatenate([y, np.ones((len(y), 1))], axis=1) @ gains[t].T + noise * rng.standard_normal((len(y), 1))
    out = rollout_batch(act, n, seed=seed + 1, env=env)
    return env, gains, out


def _euler(ctrl, y0, steps=T, dt=DT):
    """Noise-free explicit Euler rollout of ``ctrl`` from ``y0`` (the via-point plant's equations, step ``dt``)."""
    y = np.asarray(y0, dtype=float)[None]
    d = y.shape[1] // 2
    out = [y[0]]
    for t in range(steps):
        u = ctrl.act(y, t, deterministic=True)
        y = np.concatenate([y[:, :d] + dt * y[:, d:], y[:, d:] + dt * u], axis=1)
        out.append(y[0])
    return np.array(out)


@pytest.fixture(scope="module")
def via_promp():
    demos = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", 40, seed=0)
    return promp_gym.ProMP.fit(demos, n_basis=30, width_factor=1.5)


# ----------------------------------------------------------------- model-free Gaussian
def test_model_free_gaussian_recovers_the_gains_of_a_linear_gaussian_policy():
    env, gains, out = _lqr_demos(2000, seed=0, noise=2.0)
    mf = ModelFreeGaussianController(out["states"], out["actions"], regularization=1e-12)
    steps = slice(10, 69)     # before step 10 the position variance is tiny; after 68 the LQR gains are 0
    rel = np.abs(mf.gains[steps] - gains[steps, :, :2]) / np.abs(gains[steps, :, :2])
    assert rel[..., 0].max() < 0.15 and rel[..., 1].max() < 0.05
    np.testing.assert_allclose(mf.offsets[steps], gains[steps, :, 2], atol=0.02 * np.abs(gains[..., 2]).max())
    std = np.sqrt(mf.noise_cov[2:, 0, 0])
    assert np.all(np.abs(std / 2.0 - 1) < 0.1)


def test_model_free_gaussian_on_noise_free_lqr_demos_is_the_lqr():
    env, gains, out = _lqr_demos(50, seed=3)
    mf = ModelFreeGaussianController(out["states"], out["actions"], regularization=1e-9)
    y = np.random.default_rng(0).normal(size=(7, 2))
    for t in (5, 40, 80):
        lqr = np.concatenate([y, np.ones((7, 1))], axis=1) @ gains[t].T
        np.testing.assert_allclose(mf.act(y, t, deterministic=True), lqr, rtol=1e-3, atol=1e-3)
    # same noise, same costs as the LQR itself
    rng = np.random.default_rng(1)
    lq = rollout_batch(lambda y, t: np.concatenate([y, np.ones((len(y), 1))], 1) @ gains[t].T, 200, seed=9, env=env)
    mo = rollout_batch(lambda y, t: mf.act(y, t, rng=rng), 200, seed=9, env=env)
    np.testing.assert_allclose(mo["costs"], lq["costs"], rtol=1e-3)


def test_model_free_gaussian_shapes_and_from_demonstrations():
    demos = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", 5, seed=0)
    mf = ModelFreeGaussianController.from_demonstrations(demos, regularization=(1e-6, 1e-4))
    assert mf.act(np.zeros(2), 0, deterministic=True).shape == (1,)
    u = mf.act(np.zeros((4, 2)), np.array([0, 1, 2, 500]), rng=np.random.default_rng(0))
    assert u.shape == (4, 1) and np.all(np.isfinite(u))


# ----------------------------------------------------------------------------- DMP
@pytest.mark.parametrize("stiffness, damping_ratio", [(30.0, 1.0), (400.0, 0.7), (5000.0, 1.0)])
def test_dmp_reproduces_its_trajectory_without_noise(stiffness, damping_ratio):
    q = _smooth_trajectory(d=2)
    dmp = DMPController(q, DT, stiffness=stiffness, damping_ratio=damping_ratio, n_basis=40)
    vel = np.diff(q, axis=0) / DT
    states = _euler(dmp, np.r_[q[0], vel[0]])
    assert np.abs(states[:, :2] - q).max() < 2e-3 * np.abs(q).max()
    assert np.abs(states[:-1, 2:] - vel).max() < 0.02 * np.abs(vel).max()


def test_dmp_forcing_term_is_scaled_by_tau_squared_so_a_2_s_movement_is_retraced():
    """The transformation system ``tau^2 qddot = alpha_z (beta_z (g - q) - tau qdot) + f(x)`` (module docstring):
    the commanded acceleration carries ``f / tau^2``.  The tests above have tau = 1 s, where ``f / tau`` would
    pass too; a 2 s movement (101 samples at dt = 0.02) is retraced to 0.2% of its range only with tau^2."""
    dt = 0.02
    t = np.arange(T + 1) * dt
    q = (np.sin(np.pi * t) + 0.25 * t ** 2)[:, None]
    dmp = DMPController(q, dt, stiffness=400.0, n_basis=40)
    assert dmp.tau == pytest.approx(2.0)
    states = _euler(dmp, np.r_[q[0], (q[1] - q[0]) / dt], dt=dt)
    assert np.abs(states[:, 0] - q[:, 0]).max() < 2e-3 * np.abs(q).max()


def test_dmp_from_the_via_point_demonstrations_mean_retraces_it():
    demos = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", 50, seed=1)
    mean = np.stack(demos.states()).mean(axis=0)
    dmp = DMPController(mean[:, :1], DT, stiffness=300.0, velocities=mean[:, 1:])
    env = ViaPointEnv(noise_std=0.0)
    out = rollout_batch(lambda y, t: dmp.act(y, t), 1, seed=0, env=env)
    assert np.abs(out["states"][0, :, 0] - mean[:, 0]).max() < 2e-3


def test_dmp_run_past_its_horizon_settles_at_its_goal():
    """A DMP is a goal attractor: past the horizon x = exp(-alpha_x t dt / tau) keeps decaying and the
    forcing term with it.  Run five times its duration without noise it ends at its goal (5e-6 off;
    the forcing decays as x does, 0.1 off after twice the duration); it settled an offset of
    f / (tau^2 K), 0.74 and 1.03 here, off it while steps past the horizon reused the last step's
    forcing (x frozen at exp(-3))."""
    q = _smooth_trajectory(d=2)
    dmp = DMPController(q, DT, stiffness=400.0, n_basis=40)
    states = _euler(dmp, np.r_[q[0], (q[1] - q[0]) / DT], steps=5 * T)
    np.testing.assert_allclose(states[-1, :2], dmp.goal, atol=1e-4)
    np.testing.assert_allclose(states[-1, 2:], 0.0, atol=1e-3)
    assert np.abs(dmp.forcing([5 * T])).max() < 1e-4 * np.abs(dmp.forcing([T - 1])).max()


def test_dmp_is_a_constant_gain_feedback_controller():
    dmp = DMPController(_smooth_trajectory(), DT, stiffness=250.0, damping_ratio=0.8)
    d_expected = 2 * 0.8 * np.sqrt(250.0)
    for t in (0, 30, 99):
        u0 = dmp.act(np.array([0.0, 0.0]), t)
        dq = dmp.act(np.array([1.0, 0.0]), t) - u0
        dv = dmp.act(np.array([0.0, 1.0]), t) - u0
        np.testing.assert_allclose([dq[0], dv[0]], [-250.0, -d_expected], rtol=1e-12)
    assert np.isclose(dmp.alpha_z * dmp.beta_z / dmp.tau ** 2, 250.0)


def test_dmp_combination_interpolates_the_trajectories():
    qa, qb = _smooth_trajectory(), -0.5 * _smooth_trajectory() + 0.3
    a, b = (DMPController(q, DT, stiffness=300.0) for q in (qa, qb))
    avg = DMPController(0.5 * (qa + qb), DT, stiffness=300.0)
    comb = DMPController.combine([a, b])
    y = np.random.default_rng(0).normal(size=(5, 2))
    for t in (0, 50, 99):
        np.testing.assert_allclose(comb.act(y, t), avg.act(y, t), rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="dmps\\[1\\] differs"):
        DMPController.combine([a, DMPController(qb, DT, stiffness=100.0)])


# -------------------------------------------------------------- inverse covariance
def test_inverse_covariance_stiffness_is_larger_where_the_variance_is_smaller(via_promp):
    ctrl = InverseCovarianceController(via_promp, DT, scale=0.5)
    z = np.arange(T + 1) * DT
    _, cov = via_promp.state_distribution(z, 1.0, DT, "forward")
    var = cov[:, 0, 0] + ctrl.position_regularization
    k = ctrl.stiffness[:, 0, 0]
    free = k < ctrl.max_stiffness
    np.testing.assert_allclose(k[free] * var[free], 0.5, rtol=1e-9)     # K = scale / variance
    assert k[40] > 10 * k[55] and k[70] > 10 * k[85]                   # stiff at the via-points
    order = np.argsort(var[free])
    assert np.all(np.diff(k[free][order]) <= 1e-9)                     # monotone in the variance
    np.testing.assert_allclose(ctrl.damping[:, 0, 0], 2 * np.sqrt(k), rtol=1e-9)
    assert k[0] == ctrl.max_stiffness                                  # the fixed start is capped


def test_inverse_covariance_follows_the_mean_exactly_without_noise(via_promp):
    ctrl = InverseCovarianceController(via_promp, DT, scale=1.0)
    np.testing.assert_allclose(_euler(ctrl, ctrl.mean[0]), ctrl.mean, atol=1e-9)
    # pushed off the mean it is pulled back
    off = _euler(ctrl, ctrl.mean[0] + [0.2, 0.0])
    assert abs(off[40, 0] - ctrl.mean[40, 0]) < 0.02
    lag = InverseCovarianceController(via_promp, DT, scale=1.0, feedforward=False)
    assert np.abs(_euler(lag, lag.mean[0])[:, 0] - ctrl.mean[:, 0]).max() > 0.05   # without feed-forward it lags


def test_inverse_covariance_from_moments_matches_the_promp_version(via_promp):
    z = np.arange(T + 1) * DT
    mean, cov = via_promp.state_distribution(z, 1.0, DT, "forward")
    a = InverseCovarianceController(via_promp, DT, scale=0.2, damping_ratio=0.6)
    b = InverseCovarianceController.from_moments(mean, cov, DT, scale=0.2, damping_ratio=0.6)
    y = np.random.default_rng(0).normal(size=(3, 2))
    np.testing.assert_allclose(a.act(y, np.array([0, 40, 99])), b.act(y, np.array([0, 40, 99])))


# ---------------------------------------------------------------------- validation
def test_bad_input_names_the_argument(via_promp):
    with pytest.raises(ValueError, match="feedforward must be True or False, got 'no'"):   # bool("no") was True
        InverseCovarianceController(via_promp, DT, feedforward="no")
    q = _smooth_trajectory()
    with pytest.raises(ValueError, match="stiffness"):
        DMPController(q, DT, stiffness=-1.0)
    with pytest.raises(ValueError, match="positions"):
        DMPController(np.full((10, 1), np.nan), DT)
    with pytest.raises(ValueError, match="dt"):
        DMPController(q, 0.0)
    with pytest.raises(ValueError, match="velocities"):
        DMPController(q, DT, velocities=np.zeros((5, 1)))
    with pytest.raises(ValueError, match="n_basis"):
        DMPController(q, DT, n_basis=1)
    with pytest.raises(ValueError, match="y must have shape"):
        DMPController(q, DT).act(np.zeros(3), 0)
    with pytest.raises(ValueError, match="t must be"):
        DMPController(q, DT).act(np.zeros((2, 2)), np.array([1, 2, 3]))
    with pytest.raises(ValueError, match=r"t must be >= 0, got -1"):     # not silently step 0
        DMPController(q, DT).act(np.zeros(2), -1)
    with pytest.raises(ValueError, match=r"t must be >= 0"):
        InverseCovarianceController(via_promp, DT).act(np.zeros((2, 2)), np.array([3, -2]))
    with pytest.raises(ValueError, match="scale"):
        InverseCovarianceController(via_promp, DT, scale=0.0)
    with pytest.raises(ValueError, match="distribution"):
        InverseCovarianceController(np.zeros(3), DT)
    with pytest.raises(ValueError, match="position_regularization"):
        InverseCovarianceController.from_moments(np.zeros((T + 1, 2)), np.zeros((T + 1, 2, 2)), DT,
                                                 position_regularization=0.0)
    with pytest.raises(ValueError, match="unknown arguments"):
        InverseCovarianceController.from_moments(np.zeros((T + 1, 2)), np.zeros((T + 1, 2, 2)), DT, gain=1.0)
    s, a = np.zeros((4, T + 1, 2)), np.zeros((4, T, 1))
    with pytest.raises(ValueError, match="states"):
        ModelFreeGaussianController(np.zeros((4, T + 1, 3)), a)
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        ModelFreeGaussianController(s[:1], a[:1])
    with pytest.raises(ValueError, match="actions contains NaN"):
        ModelFreeGaussianController(s, np.full_like(a, np.nan))
    with pytest.raises(ValueError, match="regularization"):
        ModelFreeGaussianController(s, a, regularization=-1.0)
    # found by a fourth probe: each crashed inside numpy or returned NaN
    with pytest.raises(ValueError, match="y contains NaN"):
        DMPController(q, DT).act(np.array([np.nan, 0.0]), 1)
    with pytest.raises(ValueError, match="t must be an integer step index"):
        DMPController(q, DT).act(np.zeros(2), "1")
    with pytest.raises(ValueError, match="S_yy \\+ regularization is singular"):
        ModelFreeGaussianController(s, a, regularization=0.0)
    with pytest.raises(ValueError, match="seed must be a non-negative integer or None"):
        ModelFreeGaussianController(s, a, seed=1.5)
    with pytest.raises(ValueError, match="deterministic must be True or False"):
        ModelFreeGaussianController(s, a).act(np.zeros(2), 0, deterministic="no")


def test_model_free_gaussian_draws_from_its_own_seeded_generator():
    # without a seed and an rng, act drew from fresh entropy: two identical calls differed
    env, _, out = _lqr_demos(50, seed=3, noise=0.5)
    states, actions = out["states"], out["actions"]
    y = states[0, 10]
    a = ModelFreeGaussianController(states, actions, seed=0)
    b = ModelFreeGaussianController(states, actions, seed=0)
    assert a.act(y, 10) == pytest.approx(b.act(y, 10), abs=0)
    assert not np.allclose(a.act(y, 10), a.act(y, 10))     # the generator advances


@pytest.mark.parametrize("zeta, stable", [(0.3, False), (0.5, False), (0.64, True), (1.0, True), (1.2, True),
                                          (1.3, False), (2.0, False)])
def test_inverse_covariance_warns_where_its_capped_stiffness_is_unstable(zeta, stable):
    """The max_stiffness docstring's region: with the default cap 1/dt^2 (x = sqrt(k) dt = 1) the
    explicit-Euler loop is stable for 0.5 < zeta < 1.25 only.  A 0.01 push on a distribution tight
    enough that every step sits at the cap: stable pairs pull it back, unstable ones grow it."""
    z = np.arange(T + 1)
    mean = np.zeros((T + 1, 2))
    cov = np.tile(np.eye(2) * 1e-12, (T + 1, 1, 1))
    if stable:
        ctrl = InverseCovarianceController.from_moments(mean, cov, DT, damping_ratio=zeta)
    else:
        with pytest.warns(UserWarning, match="unstable under explicit Euler"):
            ctrl = InverseCovarianceController.from_moments(mean, cov, DT, damping_ratio=zeta)
    assert ctrl.stable == stable
    assert np.all(ctrl.stiffness[:, 0, 0] == ctrl.max_stiffness) and len(z) == T + 1
    final = abs(_euler(ctrl, [0.01, 0.0])[-1, 0])
    if stable:
        assert final < 1e-4
    else:
        assert final > 0.005          # marginal at 0.5 (no decay), growing elsewhere
