"""Model-free ProMPs and their controller (thesis Sec. 3.3, Eq. 3.1-3.25; Sec. 3.4.1).

The plant is the 1-DoF double integrator of ``_double_integrator.py`` (dt 0.01 s, T 1 s,
explicit Euler, acceleration noise); rollouts are simulated for the whole batch at once.
"""
import json

import numpy as np
import pytest
from scipy.special import expit

from _double_integrator import DT, HORIZON, KD, KP, NOISE_STD, demonstrations, min_jerk_references, plant_noise, simulate
from promp_gym.control.model_free import ModelFreeController, ModelFreeProMP
from promp_gym.core.basis import GaussianBasis

Z = np.arange(HORIZON + 1) / HORIZON
LATE = Z >= 0.05 - 1e-9


@pytest.fixture(scope="module")
def promp():
    """Issue 4 acceptance 1: 30 demonstrations (seed 0), 20 basis functions per channel."""
    states, actions = demonstrations(30, seed=0)
    return ModelFreeProMP.fit(states, actions, dt=DT, n_basis=20)


def _rollouts(ctl, n, noise_seed, ctrl_seed, deterministic=False):
    rng = np.random.default_rng(ctrl_seed)
    return simulate(lambda y, t: ctl.act(y, t, rng=rng, deterministic=deterministic), n, plant_noise(n, noise_seed))


def _band(p):
    mean, cov = p.state_distribution(Z)
    return mean, np.sqrt(np.einsum("tii->ti", cov))


# ------------------------------------------------------------------ acceptance 1
def test_acceptance_1_reproduces_the_distribution(promp):
    """1000 rollouts: >= 88% of (rollout, step) pairs inside +-2 sigma, median std ratio in
    [0.85, 1.45], mean offset <= 0.5 sigma at every step, for t >= 0.05 s (positions).

    Seeds: demonstrations 0, plant noise 2, controller 1.  Measured: 93.0% inside, median
    std ratio 1.105 (range 0.82-1.30), largest mean offset 0.32 sigma (mean over steps 0.13),
    correction active at 0.26% of the (rollout, step) pairs.
    """
    ctl = ModelFreeController(promp, seed=1)
    states, _ = _rollouts(ctl, 1000, noise_seed=2, ctrl_seed=1)
    mean, std = _band(promp)
    x, m, s = states[:, LATE, 0], mean[LATE, 0], std[LATE, 0]
    inside = np.mean(np.abs(x - m) <= 2 * s)
    ratio = x.std(axis=0, ddof=1) / s
    offset = np.abs(x.mean(axis=0) - m) / s
    assert inside >= 0.88, inside
    assert 0.85 <= np.median(ratio) <= 1.45, np.median(ratio)
    assert offset.max() <= 0.5, offset.max()
    assert ctl.correction_fraction <= 0.02, ctl.correction_fraction
    assert ctl.total_steps == 1000 * HORIZON


@pytest.mark.parametrize("target", [0.5, 0.8, 1.3])
def test_acceptance_1_conditioning_on_a_position(promp, target):
    """Conditioned to q = target at t = 0.75 s (accuracy 1e-6): the mean of q(0.75 s) over 200
    rollouts is within 0.03 of the target.  Seeds: plant noise 4, controller 3.
    Measured: 0.5114, 0.8057, 1.2974 (rollout std 0.027; correction active 1.0 / 0.2 / 0.3%)."""
    cond = promp.condition(0.75, q=[target], cov=1e-6)
    ctl = ModelFreeController(cond, seed=3)
    states, _ = _rollouts(ctl, 200, noise_seed=4, ctrl_seed=3)
    assert abs(states[:, 75, 0].mean() - target) <= 0.03, states[:, 75, 0].mean()


# ---------------------------------------------------------- exact linear-Gaussian
SIGMA_C = 2.0      # the linear-Gaussian demonstrator's own (commanded) action noise


def _exact_joint(record="commanded"):
    """The exact Gaussian over ``[q_0..q_T, u_0..u_T]`` of a linear-Gaussian demonstrator.

    The demonstrator is ``u = a_ref + KP (q_ref - q) + KD (v_ref - qdot) + eps_c`` around one fixed
    minimum-jerk reference; every state and action is affine in the noises, so the moments
    are exact.  With one basis function per step (width 1e-10: the normalised basis is the
    unit vector of the step) the model-free ProMP *is* this joint.
    """
    ref = min_jerk_references(1, np.random.default_rng(0))[0]
    vref = np.r_[np.diff(ref) / DT, 0.0]
    aref = np.r_[np.diff(vref) / DT]
    t1 = HORIZON + 1
    n_xi = t1 + HORIZON                       # eps_c for u_0..u_T, eps_p for steps 0..T-1
    sd = np.r_[np.full(t1, SIGMA_C), np.full(HORIZON, NOISE_STD / np.sqrt(DT))]
    a = np.zeros(2)
    m = np.zeros((2, n_xi))
    q_rows, u_rows, q_mean, u_mean = [], [], [], []
    for t in range(t1):
        ff = (aref[t] if t < HORIZON else 0.0) + KP * ref[t] + KD * vref[t]
        gain = np.array([-KP, -KD])
        u_a, u_m = gain @ a + ff, gain @ m
        u_m = u_m.copy()
        u_m[t] += 1.0                                           # + eps_c,t
        q_rows.append(m[0].copy())
        q_mean.append(a[0])
        rec = u_m.copy()
        if record == "executed" and t < HORIZON:
            rec[t1 + t] += 1.0                                  # command + plant noise
        u_rows.append(rec)
        u_mean.append(u_a)
        if t < HORIZON:
            a = np.array([a[0] + DT * a[1], a[1] + DT * u_a])
            new = np.empty_like(m)
            new[0] = m[0] + DT * m[1]
            new[1] = m[1] + DT * u_m
            new[1, t1 + t] += DT                                # plant noise eps_p,t
            m = new
    g = np.vstack([q_rows, u_rows]) * sd
    basis = GaussianBasis(t1, width=1e-10)
    return ModelFreeProMP(1, 1, np.r_[q_mean, u_mean], g @ g.T, basis, basis, duration=1.0, dt=DT)


def test_exact_linear_gaussian_joint_is_reproduced_exactly():
    """The conditional of an exact joint is the demonstrator itself (gains -KP, -KD and noise
    SIGMA_C^2, Eq. 3.21 with the corrected sign), so 1000 rollouts on the noisy plant have the
    joint's spread: std ratio 1.00 (measured median 0.986, range 0.95-1.01; the median over four
    seed pairs lies in 0.97-1.01, i.e. sampling error).  Seeds: noise 6, controller 5."""
    p = _exact_joint()
    ctl = ModelFreeController(p, regularization=1e-12, seed=5)
    np.testing.assert_allclose(ctl.gains["K"][5:, 0], np.tile([-KP, -KD], (HORIZON - 5, 1)), rtol=1e-6)
    np.testing.assert_allclose(ctl.gains["noise"][5:, 0, 0], SIGMA_C ** 2, rtol=1e-6)
    states, actions = _rollouts(ctl, 1000, noise_seed=6, ctrl_seed=5)
    mean, std = _band(p)
    ratio = states[:, LATE, 0].std(axis=0, ddof=1) / std[LATE, 0]
    assert 0.97 <= np.median(ratio) <= 1.03, np.median(ratio)
    assert 0.9 <= ratio.min() and ratio.max() <= 1.1, (ratio.min(), ratio.max())
    offset = np.abs(states[:, LATE, 0].mean(axis=0) - mean[LATE, 0]) / std[LATE, 0]
    assert offset.max() < 0.15
    u_ratio = actions[:, 5:, 0].std(axis=0, ddof=1) / std[5:HORIZON, 2]
    assert 0.95 <= np.median(u_ratio) <= 1.05


def test_recording_the_executed_action_double_counts_the_plant_noise():
    """Recording command + plant noise instead of the command puts the plant noise into Sigma_u
    as well, so the plant noise acts twice: here it dominates the spread, and the rollouts come out
    sqrt(2) times too wide (measured median 1.41)."""
    p = _exact_joint("executed")
    ctl = ModelFreeController(p, regularization=1e-12, correction=False, seed=5)
    states, _ = _rollouts(ctl, 300, noise_seed=6, ctrl_seed=5)
    _, std = _band(_exact_joint())
    ratio = states[:, LATE, 0].std(axis=0, ddof=1) / std[LATE, 0]
    assert np.median(ratio) > 1.3, np.median(ratio)


# -------------------------------------------------------------------- correction
def _pushed(ctl, push, at_step=30, n=200):
    """Rollouts pushed by ``push`` ProMP standard deviations in position at ``at_step``."""
    _, std = _band(ctl.promp)
    rng = np.random.default_rng(1)
    eps = plant_noise(n, 5)
    states = np.zeros((n, HORIZON + 1, 2))
    for t in range(HORIZON):
        y = states[:, t]
        if t == at_step:
            y[:, 0] += push * std[t, 0]
        u = ctl.act(y, t, rng=rng)
        states[:, t + 1, 0] = y[:, 0] + DT * y[:, 1]
        states[:, t + 1, 1] = y[:, 1] + DT * (u[:, 0] + eps[:, t])
    return states


def test_correction_pulls_a_pushed_rollout_back_into_the_band(promp):
    """Pushed by 8 sigma at t = 0.3 s: with the correction 92% of the steps after 0.5 s are inside
    +-2 sigma (as many as without a push), without it 28% (the learned gains read the pushed
    state as another plausible trajectory and keep it there)."""
    mean, std = _band(promp)
    late = Z >= 0.5
    frac = {}
    for corr in (True, False):
        x = _pushed(ModelFreeController(promp, correction=corr), 8.0)
        frac[corr] = np.mean(np.abs(x[:, late, 0] - mean[late, 0]) <= 2 * std[late, 0])
    assert frac[True] >= 0.85 and frac[False] <= 0.5, frac


def test_correction_is_rarely_active_without_a_push(promp):
    ctl = ModelFreeController(promp, seed=0)
    _rollouts(ctl, 300, noise_seed=9, ctrl_seed=0)
    assert 0.0 <= ctl.correction_fraction <= 0.03, ctl.correction_fraction
    assert ctl.last_correction_weight.shape == (300,)
    ctl.reset_statistics()
    assert ctl.total_steps == 0 and ctl.correction_fraction == 0.0


def test_correction_weight_switches_at_mahalanobis_distance_4(promp):
    """Eq. 3.25 with the defaults alpha = 8, beta = 1 and the relative log-likelihood: 1 - sigma = 0.5
    at a Mahalanobis distance of 4, ~0.03 at 3 and ~0.99 at 5."""
    ctl = ModelFreeController(promp)
    t = 50
    mean = ctl.tables["lik_mean"][t]
    l_mat = np.linalg.inv(ctl.tables["pv_whiten"][t])           # L with L L^T = covariance of [q, qdot]
    direction = np.array([0.6, 0.8])
    for dist, expected in ((4.0, 0.5), (3.0, 1 - 1 / (1 + np.exp(-3.5))), (5.0, 1 - 1 / (1 + np.exp(4.5)))):
        y = mean + l_mat @ (dist * direction)
        assert ctl.correction_weight(y, t) == pytest.approx(expected, rel=1e-9)
    # the blended action: weight 1 is exactly the PD correction of Eq. 3.23-3.24
    far = mean + l_mat @ (40.0 * direction)
    u = ctl.act(far, t, deterministic=True)
    uc = ctl.kp @ (mean[:1] - far[:1]) + ctl.kd @ (mean[1:2] - far[1:2]) + ctl.tables["mean_u"][t]
    np.testing.assert_allclose(u, uc, rtol=1e-9)
    assert ctl.last_correction_weight[0] == pytest.approx(1.0)


def _state_at_distance(p, ctl, t, dist, observation_noise=True):
    """``[q, qdot]`` at Mahalanobis distance ``dist`` (whitened direction (0.6, 0.8)) from ``p``'s state mean at
    step ``t``, under the covariance the correction's likelihood should use: Sigma_qq + Lambda (+ Sigma_y)."""
    mean, cov = p.state_distribution(ctl.phases())
    s = cov[t, :2, :2] + ctl.regularization[:2, :2] + (np.diag(p.observation_noise[:2]) if observation_noise else 0.0)
    return mean[t, :2] + np.linalg.cholesky(s) @ (dist * np.array([0.6, 0.8]))


def test_correction_likelihood_adds_the_residual_noise_sigma_y(promp):
    """Eq. 3.7 / 3.25: the likelihood of ``[q, qdot]`` is taken under ``N(mu, Sigma + Lambda + Sigma_y)`` with
    ``Sigma_y`` the ProMP's residual estimate (``observation_noise=True``, default), without it for ``False``.
    At Mahalanobis distance 4 under the respective covariance 1 - sigma is 0.5 (alpha 8, beta 1) to rel 1e-9."""
    t = 50
    assert np.all(promp.observation_noise[:2] > 0)
    with_noise = ModelFreeController(promp)
    assert with_noise.correction_weight(_state_at_distance(promp, with_noise, t, 4.0), t) == pytest.approx(0.5, rel=1e-9)
    without = ModelFreeController(promp, observation_noise=False)
    y = _state_at_distance(promp, without, t, 4.0, observation_noise=False)
    assert without.correction_weight(y, t) == pytest.approx(0.5, rel=1e-9)


def test_beta_divides_the_log_likelihood_in_the_correction_sigmoid(promp):
    """Eq. 3.25: ``sigma = 1 / (1 + exp(-log p / beta - alpha))``.  With alpha 8 and beta 2 the relative
    log-likelihood -d^2/2 reaches -alpha beta at d^2 = 32: 1 - sigma = 0.5 there, and 1 - expit(4) = 0.018 at
    d = 4 (where beta = 1 switches); rel 1e-9."""
    ctl = ModelFreeController(promp, alpha=8.0, beta=2.0)
    t = 50
    assert ctl.correction_weight(_state_at_distance(promp, ctl, t, np.sqrt(32.0)), t) == pytest.approx(0.5, rel=1e-9)
    assert ctl.correction_weight(_state_at_distance(promp, ctl, t, 4.0), t) == pytest.approx(1 - expit(4.0), rel=1e-9)


def test_correction_reference_is_the_demonstrated_distribution_unless_current_is_asked(promp):
    """Sec. 3.3.4 and the ``reference`` parameter: after conditioning (q = 0.8 at z = 0.5) the correction still
    measures the state against the demonstrated distribution by default, so the demonstrated mean is where
    it is weakest, 1 - sigma = 1 - expit(alpha) (relative likelihood 0); with ``reference="current"`` that
    holds at the conditioned mean instead, and the demonstrated mean lies outside the conditioned
    distribution (weight > 0.5)."""
    cond = promp.condition(0.5, q=[0.8])
    t, floor = 50, 1 - expit(8.0)
    demonstrated, current = ModelFreeController(cond), ModelFreeController(cond, reference="current")
    m_demo = promp.state_distribution(demonstrated.phases())[0][t, :2]
    m_cond = cond.state_distribution(current.phases())[0][t, :2]
    assert demonstrated.correction_weight(m_demo, t) == pytest.approx(floor, rel=1e-9)
    assert current.correction_weight(m_cond, t) == pytest.approx(floor, rel=1e-9)
    assert current.correction_weight(m_demo, t) > 0.5


def test_speed_shortens_the_default_horizon(promp):
    """Eq. 2.5 temporal modulation of the model-free controller: at ``speed=2`` the 1 s primitive takes
    ``round(duration / (2 dt)) = 50`` steps, whose phases advance by 2 dt / duration per step."""
    with pytest.warns(UserWarning, match="re-times the states but not the controls"):
        ctl = ModelFreeController(promp, speed=2.0)
    assert ctl.horizon == 50
    np.testing.assert_allclose(ctl.phases(), 2 * DT * np.arange(50) / promp.duration, atol=1e-12)


def _largest_mean_offset(promp, speed, n=500, seed=1):
    """Largest |rollout mean - ProMP mean| / ProMP std of the position over the steps >= 5, for ``n``
    rollouts of the tests' double integrator at ``speed``."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        ctl = ModelFreeController(promp, speed=speed, seed=0)
    rng = np.random.default_rng(seed)
    y = np.zeros((n, 2))
    ys = [y]
    for t in range(ctl.horizon):
        u = ctl.act(y, t, rng=rng)
        eps = rng.standard_normal(n) * NOISE_STD / np.sqrt(DT)
        y = np.stack([y[:, 0] + DT * y[:, 1], y[:, 1] + DT * (u[:, 0] + eps)], axis=1)
        ys.append(y)
    z = np.minimum(np.arange(ctl.horizon + 1) * speed * DT / promp.duration, 1.0)
    mean, cov = promp.state_distribution(z, speed, DT)
    err = (np.array(ys)[:, :, 0].mean(axis=1) - mean[:, 0]) / np.sqrt(cov[:, 0, 0])
    return float(np.abs(err[5:]).max())


def test_speed_re_times_the_states_but_not_the_controls():
    """The ``speed`` docstring's numbers (200 demonstrations, seed 0; 500 rollouts, seed 1): the
    demonstrated controls keep their tempo, so the rollouts leave the re-timed distribution.  The
    standard error of a 500-rollout mean is 0.045 of a standard deviation, so 0.4 (the bound at speed
    1) is 9 SE and 1.5 (the bound at 0.5 and 2) is far above it."""
    states, actions = demonstrations(200, seed=0)
    p = ModelFreeProMP.fit(states, actions, dt=DT, n_basis=20)
    offsets = {s: _largest_mean_offset(p, s) for s in (1.0, 0.5, 2.0)}
    print(offsets)
    assert offsets[1.0] < 0.4
    assert offsets[0.5] > 1.5 and offsets[2.0] > 1.5


# ------------------------------------------------------------ controller algebra
def test_gains_are_the_gaussian_conditional_of_eq_3_18_to_3_22(promp):
    reg = np.diag([1e-6, 1e-4])
    ctl = ModelFreeController(promp, regularization=reg, correction=False)
    t = 37
    mean, cov = promp.state_distribution([t / HORIZON])
    syy, syu, suu = cov[0, :2, :2] + reg, cov[0, :2, 2:], cov[0, 2:, 2:]
    k_gain = np.linalg.solve(syy, syu).T
    np.testing.assert_allclose(ctl.gains["K"][t], k_gain, rtol=1e-8)
    np.testing.assert_allclose(ctl.gains["k"][t], mean[0, 2:] - k_gain @ mean[0, :2], rtol=1e-8)
    np.testing.assert_allclose(ctl.gains["noise"][t], suu - k_gain @ syu, rtol=1e-8)   # minus sign (Eq. 3.21 typo)
    y = np.array([[0.3, 1.0], [0.5, 2.0], [0.2, 0.0]])
    batched = ctl.act(y, t, deterministic=True)
    np.testing.assert_allclose(batched, y @ k_gain.T + ctl.gains["k"][t], rtol=1e-8)
    for i in range(3):
        np.testing.assert_allclose(ctl.act(y[i], t, deterministic=True), batched[i], rtol=1e-12)
    mixed = ctl.act(y, np.array([0, t, 500]), deterministic=True)   # past the horizon: last step
    np.testing.assert_allclose(mixed[1], batched[1], rtol=1e-12)
    np.testing.assert_allclose(mixed[2], ctl.act(y[2], HORIZON - 1, deterministic=True), rtol=1e-12)
    # the stochastic action has the conditional covariance Sigma_u
    draws = ctl.act(np.repeat(y[:1], 20000, axis=0), t, rng=np.random.default_rng(0))
    assert draws.std() == pytest.approx(np.sqrt(ctl.gains["noise"][t, 0, 0]), rel=0.03)


def test_velocity_rows_are_forward_differences_of_the_position_rows(promp):
    rows = promp.basis_matrix(Z[:-1])
    nxt = promp.basis_matrix(Z[1:])
    np.testing.assert_allclose(rows[:, 1], (nxt[:, 0] - rows[:, 0]) / DT, atol=1e-9)
    analytic = ModelFreeProMP.fit(*demonstrations(5, seed=0), dt=DT, n_basis=20, velocity="analytic")
    assert not np.allclose(analytic.basis_matrix(Z)[:, 1], rows[:1, 1])


def test_velocity_rows_are_in_seconds_for_a_primitive_longer_than_one_second():
    """Eq. 2.5 in the forward-difference rows: ``(phi(z + zdot dt) - phi(z)) / dt`` with ``zdot = 1 / T``.
    The 100-step demonstrations read at dt = 0.02 s make a 2 s primitive; one step moves the phase by 0.01,
    so the velocity rows are the position rows' differences between neighbouring steps over 0.02 s (1e-9)."""
    p = ModelFreeProMP.fit(*demonstrations(10, seed=0), dt=2 * DT, n_basis=20)
    assert p.duration == pytest.approx(2.0)
    rows, nxt = p.basis_matrix(Z[:-1]), p.basis_matrix(Z[1:])
    np.testing.assert_allclose(rows[:, 1], (nxt[:, 0] - rows[:, 0]) / (2 * DT), atol=1e-9)


def test_action_samples_sit_at_phase_j_over_t_like_the_states():
    """``ModelFreeProMP.fit`` (Eq. 3.10-3.14): action j, commanded in state j, sits at phase j / T, also when a
    demonstration has T actions for T + 1 states.  Actions generated exactly from control weights v at those
    phases (12 basis functions, 10 demonstrations, seed 1) are fitted back to v (atol 1e-5; placing them at
    j / (T - 1) instead stretches them and misses v by up to 0.37)."""
    rng = np.random.default_rng(1)
    basis, n = GaussianBasis(12), 10
    w, v = rng.standard_normal((n, 12)), rng.standard_normal((n, 12))
    q = w @ basis(Z).T
    states = np.stack([q, np.gradient(q, axis=1) / DT], -1)
    actions = (v @ basis(Z[:-1]).T)[..., None]
    p = ModelFreeProMP.fit(states, actions, dt=DT, n_basis=12)
    np.testing.assert_allclose(p.demo_weights[:, p.weight_slices["u"]], v, atol=1e-5)


def test_observation_noise_is_the_residual_variance():
    """Sigma_y of Eq. 3.7 is a variance per channel: positions generated from 10 basis functions plus white
    noise of std 0.01 (40 demonstrations of 101 samples, seed 0) give about 1e-4 x (101 - 10) / 101 (the
    regression absorbs 10 of each demonstration's 101 degrees of freedom) = 0.90e-4, within 10% (SE 2.3%;
    measured 0.905e-4; a standard deviation would be 0.0095)."""
    rng = np.random.default_rng(0)
    basis, n = GaussianBasis(10), 40
    w = rng.standard_normal((n, 10))
    q = w @ basis(Z).T + 0.01 * rng.standard_normal((n, HORIZON + 1))
    states = np.stack([q, np.gradient(q, axis=1) / DT], -1)
    p = ModelFreeProMP.fit(states, (w @ basis(Z[:-1]).T)[..., None], dt=DT, n_basis=10)
    assert abs(p.observation_noise[0] / (1e-4 * 91 / 101) - 1) < 0.1, p.observation_noise[0]


# ----------------------------------------------------------- sensors, conditioning
SPRING = 20.0      # a "force sensor": s = -SPRING (q - 0.8) + noise


def _sensor_demos(n, seed):
    states, actions = demonstrations(n, seed)
    rng = np.random.default_rng(seed + 100)
    force = -SPRING * (states[:, :, :1] - 0.8) + 0.3 * rng.standard_normal(states[:, :, :1].shape)
    return states, actions, force


def test_sensor_channel_and_force_conditioning():
    """Conditioning on a desired sensor value (-8 at t = 0.75 s, i.e. q ~ 1.2) moves the
    position and the control weights; closed loop, the measured force hits it within 1
    (measured mean -8.01, std 0.81 over 200 rollouts)."""
    states, actions, force = _sensor_demos(30, seed=0)
    p = ModelFreeProMP.fit(states, actions, sensors=force, dt=DT, n_basis=20, sensor_basis=15, control_basis=25)
    assert (p.n_state, p.n_channels, p.dim) == (3, 4, 20 + 15 + 25)
    assert p.sensor_basis.n_basis == 15 and p.control_basis.n_basis == 25
    mean, _ = p.state_distribution(Z)
    np.testing.assert_allclose(mean[:, 2], -SPRING * (mean[:, 0] - 0.8), atol=0.1)
    cond = p.condition(0.75, s=[-8.0], cov=0.01)
    cm, cc = cond.state_distribution([0.75])
    assert cm[0, 2] == pytest.approx(-8.0, abs=0.05) and cc[0, 2, 2] < 0.011
    assert cm[0, 0] == pytest.approx(0.8 + 8.0 / SPRING, abs=0.03)
    su = cond.weight_slices["u"]
    assert np.abs(cond.weight_mean[su] - p.weight_mean[su]).max() > 1.0         # the controls moved too
    ctl = ModelFreeController(cond, seed=2)
    rng = np.random.default_rng(2)
    noise_rng = np.random.default_rng(3)

    def policy(y, t):
        s = -SPRING * (y[:, :1] - 0.8) + 0.3 * noise_rng.standard_normal((len(y), 1))
        return ctl.act(np.hstack([y, s]), t, rng=rng)

    x, _ = simulate(policy, 200, plant_noise(200, 4))
    measured = -SPRING * (x[:, 75, 0] - 0.8)
    assert abs(measured.mean() + 8.0) <= 1.0, measured.mean()


def test_sensor_feedback_off_conditions_the_action_on_position_and_velocity_only():
    """``sensor_feedback=False``: K has zero sensor columns and equals the Gaussian conditional of u
    on [q, qdot] alone; the likelihoods still use the sensor channel."""
    states, actions, force = _sensor_demos(30, seed=0)
    p = ModelFreeProMP.fit(states, actions, sensors=force, dt=DT, n_basis=15)
    reg = (1e-6, 1e-4, 1e-2)
    on, off = ModelFreeController(p, regularization=reg), ModelFreeController(p, regularization=reg, sensor_feedback=False)
    assert np.abs(on.gains["K"][:, :, 2]).max() > 0 and np.all(off.gains["K"][:, :, 2] == 0)
    mean, cov = p.state_distribution(on.phases())
    lam = np.diag([1e-6, 1e-4])
    t = 40
    k_ref = cov[t, 3:, :2] @ np.linalg.inv(cov[t, :2, :2] + lam)
    np.testing.assert_allclose(off.gains["K"][t, :, :2], k_ref, rtol=1e-6)
    np.testing.assert_allclose(off.gains["noise"][t], cov[t, 3:, 3:] - k_ref @ cov[t, :2, 3:], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(off.tables["state_whiten"], on.tables["state_whiten"])
    with pytest.raises(ValueError, match="sensor_feedback"):
        ModelFreeController(p, sensor_feedback="no")


def test_condition_on_position_and_velocity(promp):
    cond = promp.condition(0.5, q=[0.7], qd=[0.0], cov=[1e-6, 1e-4])
    mean, cov = cond.state_distribution([0.5])
    assert mean[0, 0] == pytest.approx(0.7, abs=1e-3) and mean[0, 1] == pytest.approx(0.0, abs=0.02)
    assert cond.demonstrated is promp and promp.demonstrated is promp
    assert cond.condition(0.9, q=[1.0]).demonstrated is promp
    back = ModelFreeProMP.from_dict(cond.to_dict())
    np.testing.assert_allclose(back.weight_mean, cond.weight_mean)
    np.testing.assert_allclose(back.demonstrated.weight_cov, promp.weight_cov)
    assert ModelFreeProMP.from_dict(promp.to_dict())._demonstrated is None


def test_sample_has_the_distribution_moments(promp):
    x = promp.sample(4000, rng=0)
    assert x.shape == (4000, HORIZON + 1, 3)
    mean, std = _band(promp)
    np.testing.assert_allclose(x.mean(axis=0)[50], mean[50], atol=4 * std[50].max() / np.sqrt(4000))
    np.testing.assert_allclose(x.std(axis=0)[50], std[50], rtol=0.06)


def test_fit_accepts_a_demonstration_set_and_roundtrips_through_a_dict():
    from promp_gym.demonstrations import DemonstrationSet

    states, actions, force = _sensor_demos(6, seed=1)
    eps = [{"observations": np.hstack([s, f]), "actions": a, "rewards": np.zeros(HORIZON), "infos": {}}
           for s, a, f in zip(states, actions, force)]
    demos = DemonstrationSet(eps, "none", DT, 1)
    p = ModelFreeProMP.fit(demos, sensors=lambda obs: obs[:, 2:3], n_basis=10)
    q = ModelFreeProMP.fit(states, actions, sensors=force, dt=DT, n_basis=10)
    np.testing.assert_allclose(p.weight_mean, q.weight_mean)
    d = p.to_dict()
    meta = {k: v for k, v in d.items() if not isinstance(v, np.ndarray)}
    json.dumps(meta)                                         # settings are JSON; arrays go to npz
    r = ModelFreeProMP.from_dict(d)
    np.testing.assert_allclose(r.state_distribution(Z)[1], p.state_distribution(Z)[1])
    np.testing.assert_allclose(r.observation_noise, p.observation_noise)
    assert (r.n_dof, r.n_sensor, r.n_control, r.velocity, r.dt) == (1, 1, 1, "forward", DT)
    # residual variances (Sigma_y of Eq. 3.7) are per channel and positive
    assert p.observation_noise.shape == (4,) and np.all(p.observation_noise > 0)


def test_different_lengths_are_aligned_by_phase():
    states, actions = demonstrations(4, seed=3)
    short_s, short_a = states[:, ::2], actions[:, ::2]       # 51 states, 50 actions (dt 0.02)
    p = ModelFreeProMP.fit(list(states[:2]) + list(short_s[2:]), list(actions[:2]) + list(short_a[2:]),
                           dt=DT, n_basis=10)
    assert p.duration == pytest.approx(0.75)                 # mean of 1.0, 1.0, 0.5, 0.5 s at dt = 0.01


# ------------------------------------------------------------------ bad input
def test_bad_input_raises_value_errors_that_name_the_argument(promp):
    states, actions = demonstrations(3, seed=0)
    with pytest.raises(ValueError, match="states"):
        ModelFreeProMP.fit(states[:, :, :1], actions, dt=DT)
    with pytest.raises(ValueError, match="actions"):
        ModelFreeProMP.fit(states, actions[:2], dt=DT)
    with pytest.raises(ValueError, match="actions"):
        ModelFreeProMP.fit(states, actions[:, :40], dt=DT)
    with pytest.raises(ValueError, match="dt"):
        ModelFreeProMP.fit(states, actions)
    with pytest.raises(ValueError, match="states"):
        ModelFreeProMP.fit(states[:1], actions[:1], dt=DT)
    with pytest.raises(ValueError, match="states"):
        ModelFreeProMP.fit(np.where(np.arange(2) == 0, np.nan, states), actions, dt=DT)
    with pytest.raises(ValueError, match="velocity"):
        ModelFreeProMP.fit(states, actions, dt=DT, velocity="central")
    with pytest.raises(ValueError, match="weight_mean"):
        ModelFreeProMP(1, 1, np.zeros(3), np.eye(40), promp.position_basis, promp.control_basis)
    with pytest.raises(TypeError, match="sensor_basis"):
        ModelFreeProMP(1, 1, np.zeros(40), np.eye(40), promp.position_basis, promp.control_basis, n_sensor=1)
    with pytest.raises(ValueError, match="q, qd and/or s"):
        promp.condition(0.5)
    with pytest.raises(ValueError, match="sensors selects the channels of s, but s is None"):   # (ignored)
        promp.condition(0.5, q=[0.1], sensors=[5])
    with pytest.raises(ValueError, match="s given"):
        promp.condition(0.5, s=[1.0])
    with pytest.raises(ValueError, match="cov"):
        promp.condition(0.5, q=[1.0], cov=-1.0)
    with pytest.raises(ValueError, match="z must lie"):
        promp.condition(1.5, q=[1.0])
    with pytest.raises(ValueError, match="dofs"):
        promp.condition(0.5, q=[1.0], dofs=[3])
    with pytest.raises(ValueError, match="regularization"):
        ModelFreeController(promp, regularization=-1.0)
    with pytest.raises(ValueError, match="kp"):
        ModelFreeController(promp, kp=np.ones((2, 2)))
    with pytest.raises(ValueError, match="beta"):
        ModelFreeController(promp, beta=0.0)
    with pytest.raises(ValueError, match="likelihood"):
        ModelFreeController(promp, likelihood="log")
    with pytest.raises(ValueError, match="horizon"):
        ModelFreeController(promp, horizon=0)
    with pytest.raises(TypeError, match="promp"):
        ModelFreeController("not a promp")
    two = ModelFreeProMP.fit(states, np.concatenate([actions, 2 * actions], 2), dt=DT, n_basis=8)
    assert two.n_control == 2
    with pytest.raises(ValueError, match="kp"):
        ModelFreeController(two)                       # scalar gains need as many controls as DoFs
    assert ModelFreeController(two, kp=np.ones((2, 1)), kd=np.ones((2, 1))).act(np.zeros(2), 0).shape == (2,)
    assert ModelFreeController(two, correction=False).act(np.zeros((4, 2)), 3).shape == (4, 2)
    ctl = ModelFreeController(promp)
    with pytest.raises(ValueError, match="y must have shape"):
        ctl.act(np.zeros(3), 0)
    with pytest.raises(ValueError, match="t must"):
        ctl.act(np.zeros((2, 2)), np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="t must"):
        ctl.act(np.zeros(2), 1.5)
    with pytest.raises(ValueError, match=r"t must be >= 0, got -1"):    # not silently step 0
        ctl.act(np.zeros(2), -1)
    with pytest.raises(ValueError, match="y contains"):
        ctl.act(np.array([np.nan, 0.0]), 0)
    # loose settings that were read as something else or crashed in numpy
    for kwargs, match in (({"correction": "no"}, "correction must be True or False"),
                          ({"kp": -400.0}, "kp must be >= 0"), ({"kp": "a"}, "kp must be a finite scalar"),
                          ({"alpha": "x"}, "alpha must be a finite number"),
                          ({"observation_noise": "yes"}, "observation_noise must be numeric"),
                          ({"seed": 1.5}, "seed must be a non-negative integer or None")):
        with pytest.raises(ValueError, match=match):
            ModelFreeController(promp, **kwargs)
    with pytest.raises(ValueError, match="deterministic must be True or False"):
        ctl.act(np.zeros(2), 0, deterministic="no")
    with pytest.raises(ValueError, match="format"):
        ModelFreeProMP.from_dict({"format": "promp"})
    with pytest.raises(ValueError, match="missing"):
        ModelFreeProMP.from_dict({"n_dof": 1})
    # cast before: "0.05" s, and True as a 1-s offset
    for offset in ("0.05", True):
        with pytest.raises(ValueError, match=r"time_offset must be a finite number of seconds, got"):
            ModelFreeController(promp, time_offset=offset)


def test_from_dict_takes_only_what_to_dict_wrote(promp):
    """A dictionary without ``velocity`` or ``duration`` loaded with the constructor's defaults ('forward',
    a 1-s movement) where the primitive was 'analytic' or 2 s long; n_dof=1.5 was cut to 1.  Refused now;
    the whole dictionary still round-trips."""
    d = promp.to_dict()
    back = ModelFreeProMP.from_dict(d)
    np.testing.assert_array_equal(back.weight_mean, promp.weight_mean)
    assert (back.duration, back.dt, back.velocity) == (promp.duration, promp.dt, promp.velocity)
    for key in ("velocity", "duration", "dt", "n_sensor", "observation_noise"):
        with pytest.raises(ValueError, match=rf"d is missing the entries \['{key}'\]"):
            ModelFreeProMP.from_dict({k: v for k, v in d.items() if k != key})
    with pytest.raises(ValueError, match=r"n_dof must be a positive integer, got 1.5"):
        ModelFreeProMP.from_dict({**d, "n_dof": 1.5})
    with pytest.raises(ValueError, match=r"weight_mean must have shape \(\d+,\)"):
        ModelFreeProMP.from_dict({**d, "weight_mean": d["weight_mean"].reshape(-1, 1)})


def _random_promp(n_control=2, k=5, seed=0, **kwargs):
    """A 1-DoF ModelFreeProMP with random, strongly correlated weights (no fitting)."""
    rng = np.random.default_rng(seed)
    dim = k + n_control * k
    a = rng.standard_normal((dim, dim))
    return ModelFreeProMP(1, n_control, rng.standard_normal(dim), a @ a.T + 0.1 * np.eye(dim), GaussianBasis(k),
                          GaussianBasis(k), **kwargs)


@pytest.mark.parametrize("mode", ["analytic", "backward"])
def test_velocity_rows_of_a_two_second_primitive_are_time_derivatives(mode):
    """Analytic rows without the 1 / T phase speed, or backward rows of the wrong sign, gave wrong velocities."""
    p = _random_promp(duration=2.0, dt=0.01, velocity=mode)
    b, z = p.position_basis, np.linspace(0.1, 0.9, 9)
    rows = p.basis_matrix(z)[:, 1, :5]
    if mode == "analytic":
        h = 1e-6
        expected = (b(z + h / 2.0, 0, check=False) - b(z - h / 2.0, 0, check=False)) / (2 * h)
    else:
        expected = (b(z, 0) - b(z - 0.01 / 2.0, 0)) / 0.01
    np.testing.assert_allclose(rows, expected, rtol=1e-4, atol=1e-6)


def test_control_noise_has_the_covariance_sigma_u_with_two_controls():
    """A transposed noise root drew the actions with R^T R instead of Sigma_u (20000 draws, seed 0, 5% tolerance)."""
    ctl = ModelFreeController(_random_promp(), correction=False)
    y, t = np.tile([0.3, -0.2], (20000, 1)), 50
    eps = ctl.act(y, t, rng=np.random.default_rng(0)) - ctl.act(y, t, deterministic=True)
    target = ctl.tables["noise"][t]
    assert abs(target[0, 1]) > 0.2 * np.sqrt(target[0, 0] * target[1, 1])   # the controls are correlated
    assert np.linalg.norm(np.cov(eps.T) - target) <= 0.05 * np.linalg.norm(target)


def test_act_draws_its_noise_from_the_rng_it_is_given():
    """act(..., rng=...) ignored the generator and used the controller's own: a seeded rollout did not repeat."""
    ctl = ModelFreeController(_random_promp(), correction=False)
    y = np.array([[0.3, -0.2], [0.1, 0.0]])
    first = ctl.act(y, 10, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(ctl.act(y, 10, rng=np.random.default_rng(7)), first)
    assert not np.allclose(ctl.act(y, 10, rng=np.random.default_rng(8)), first)


def test_sample_is_reproducible_with_a_seed():
    """ModelFreeProMP.sample(rng=seed) ignored the seed: the same seed gave different trajectories."""
    p = _random_promp()
    np.testing.assert_array_equal(p.sample(3, rng=4), p.sample(3, rng=4))
    assert not np.allclose(p.sample(3, rng=4), p.sample(3, rng=5))


def test_fit_residual_noise_is_zero_for_exact_demonstrations_of_different_lengths():
    """Sigma_y of demonstrations of unequal duration was computed with the velocity rows of the mean duration."""
    rng, basis = np.random.default_rng(3), GaussianBasis(6)
    w = rng.standard_normal((2, 6))
    states, actions = [], []
    for n_steps in (80, 120):            # 0.8 s and 1.2 s at dt 0.01
        z = np.arange(n_steps + 2) / n_steps
        q = basis(z, 0, check=False) @ w[0]
        states.append(np.c_[q[:-1], np.diff(q) / 0.01])      # forward-difference velocities (explicit Euler)
        actions.append(basis(z[:-2], 0) @ w[1])
    p = ModelFreeProMP.fit(states, actions, dt=0.01, n_basis=basis, ridge=1e-14)
    scale = np.mean([np.var(s, axis=0) for s in states], axis=0)
    assert np.all(p.observation_noise[:2] <= 1e-6 * scale), (p.observation_noise, scale)
