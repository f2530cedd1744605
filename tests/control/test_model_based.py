"""The model-based stochastic feedback controller (thesis Sec. 2.4.4, Eq. 2.27-2.45)."""
import warnings

import gymnasium as gym
import numpy as np
import pytest

import promp_gym
from promp_gym.control import ModelBasedController
from promp_gym.core.dynamics import LinearDynamics
from promp_gym.tasks import TASKS
from promp_gym.tasks.via_point.batch import rollout_batch
from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator

ENV_ID = "promp_gym/ViaPoint-v0"


def _rollout_stats(promp, env, n=1000, noise_seed=2, ctrl_seed=1, deterministic=False, **ctrl_kwargs):
    ctl = ModelBasedController(promp, env.dynamics_model(), horizon=env.horizon, **ctrl_kwargs)
    rng = np.random.default_rng(ctrl_seed)
    out = rollout_batch(lambda y, t: ctl.act(y, t, rng=rng, deterministic=deterministic), n, seed=noise_seed, env=env)
    z = np.arange(env.horizon + 1) / env.horizon
    mean, cov = promp.state_distribution(z, dt=env.dt, velocity=env.dynamics_model().velocity)
    return out, z, mean, np.sqrt(np.einsum("tii->ti", cov)), ctl


@pytest.fixture(scope="module")
def shipped_promp():
    """The ViaPoint-v0 ProMP with the shipped settings: 200 LQR demonstrations, seed 0."""
    cfg = dict(TASKS[ENV_ID]["fit"])
    demos = promp_gym.collect_demonstrations(ENV_ID, n=cfg.pop("n_demos"), seed=cfg.pop("seed"))
    return promp_gym.ProMP.fit(demos, **cfg)


def test_1000_rollouts_reproduce_the_promp_mean_and_std(shipped_promp):
    """Issue 2 acceptance: mean within 3 SE at >= 99% of the steps, std ratio in [0.9, 1.1]
    at every step, for t >= 0.05 s (positions and velocities).

    Seeds: demonstrations 0..199, plant noise 2, controller noise 1.  With 1000 rollouts
    the standard error of a sample std ratio is 1/sqrt(2*999) = 0.022, so [0.9, 1.1] is a
    4.5-SE band at each of the 96 steps; the measured range is [0.915, 1.042].
    """
    env = gym.make(ENV_ID).unwrapped
    out, z, mean, std, _ = _rollout_stats(shipped_promp, env)
    x = out["states"]
    keep = z >= 0.05 - 1e-9
    m, s = x.mean(axis=0)[keep], x.std(axis=0, ddof=1)[keep]
    se = s / np.sqrt(len(x))
    within = np.abs(m - mean[keep]) <= 3 * se
    assert within.mean(axis=0).min() >= 0.99, within.mean(axis=0)
    ratio = s / std[keep]
    assert ratio.min() >= 0.9 and ratio.max() <= 1.1, (ratio.min(axis=0), ratio.max(axis=0))
    assert not out["unstable"].any()


def test_reproduction_cost_is_close_to_optimal(shipped_promp):
    """The reproduction costs about 1.1 x the optimal expected cost (thesis Table 2.2: 1.135
    for ridge); 1000 rollouts estimate the mean cost to about 1% (cost std ~1e4)."""
    env = gym.make(ENV_ID).unwrapped
    out, *_ = _rollout_stats(shipped_promp, env, noise_seed=5)
    optimal = LQRDemonstrator(env).expected_cost
    assert out["costs"].mean() <= 1.2 * optimal
    assert out["success"].mean() >= 0.95


def test_precomputed_gains_shapes_and_single_equals_batched(shipped_promp):
    env = gym.make(ENV_ID).unwrapped
    ctl = ModelBasedController(shipped_promp, env.dynamics_model(), horizon=env.horizon)
    assert ctl.gains["K"].shape == (100, 1, 2) and ctl.gains["k"].shape == (100, 1)
    y = np.array([[0.1, 0.5], [-0.2, 1.0], [0.3, 0.0]])
    batched = ctl.act(y, 40, deterministic=True)
    for i in range(3):
        np.testing.assert_allclose(ctl.act(y[i], 40, deterministic=True), batched[i], rtol=1e-12)
    # u = K_t y + k_t with deterministic=True (Eq. 2.28 without eps_u)
    np.testing.assert_allclose(batched, y @ ctl.gains["K"][40].T + ctl.gains["k"][40], rtol=1e-12)
    # per-environment time indices in one call
    mixed = ctl.act(y, np.array([0, 40, 99]), deterministic=True)
    np.testing.assert_allclose(mixed[1], batched[1], rtol=1e-12)


def test_feed_forward_compensates_the_plants_drift(shipped_promp):
    """Eq. 2.40 (exact discretisation): ``k_t = B_d^+ (mu_{t+1} - F_t mu_t - c_d)``.  On the via-point plant with
    a constant drift c = (0, -9.81) (gravity on the acceleration), the noise-free closed loop started at the
    ProMP's start mean follows its mean at every step to 1e-8; without ``- c_d`` each step would add c_d once more."""
    env = gym.make(ENV_ID).unwrapped
    lti = env.dynamics_model()
    dyn = LinearDynamics(lti.A, lti.B, np.array([0.0, -9.81]), lti.dt, lti.system_noise, lti.velocity)
    ctl = ModelBasedController(shipped_promp, dyn, horizon=env.horizon)
    mean, _ = shipped_promp.state_distribution(ctl.phases(), dt=env.dt, velocity=dyn.velocity)
    ad, bd, cd = dyn.discrete()
    y = ctl.start_distribution()[0]
    for t in range(env.horizon):
        y = ad @ y + bd @ ctl.act(y, t, deterministic=True) + cd
        np.testing.assert_allclose(y, mean[t + 1], atol=1e-8)


def test_single_state_and_batched_actions_draw_the_same_control_noise(shipped_promp):
    """Eq. 2.28: ``eps_u ~ N(0, Sigma_u / dt)`` whether ``act`` gets one state (the fast per-step path) or a
    batch.  On a plant quieter than the demonstrations' (noise_std 0.5) the controller injects noise at step
    40; the same generator seed (3) must give the same noisy action on both paths (rtol 1e-12)."""
    env = gym.make(ENV_ID, noise_std=0.5).unwrapped
    ctl = ModelBasedController(shipped_promp, env.dynamics_model(), horizon=env.horizon)
    assert np.abs(ctl.gains["noise"][40]).max() > 0
    y = ctl.start_distribution()[0]
    single = ctl.act(y, 40, rng=np.random.default_rng(3))
    batched = ctl.act(y[None], np.array([40]), rng=np.random.default_rng(3))[0]
    assert not np.allclose(single, ctl.act(y, 40, deterministic=True))
    np.testing.assert_allclose(single, batched, rtol=1e-12)


def test_speed_shortens_the_default_horizon_and_later_steps_reuse_the_last_gains(shipped_promp):
    """Eq. 2.5 temporal modulation: at ``speed=2`` the phase runs twice as fast, so the default horizon is
    ``round(duration / (2 dt))`` steps, and steps past it reuse the last step's gains (the ``act`` docstring)."""
    env = gym.make(ENV_ID).unwrapped
    ctl = ModelBasedController(shipped_promp, env.dynamics_model(), speed=2.0)
    assert ctl.horizon == round(shipped_promp.duration / (2 * env.dt)) == env.horizon // 2
    y = ctl.start_distribution()[0]
    np.testing.assert_allclose(ctl.act(y, ctl.horizon + 5, deterministic=True),
                               ctl.act(y, ctl.horizon - 1, deterministic=True), rtol=1e-12)


def test_unmatched_flags_the_steps_where_the_plant_is_noisier_than_the_distribution(shipped_promp):
    """``gains["unmatched"]`` (``compute_gains``): where the plant's own noise exceeds what Eq. 2.32 leaves for it,
    no gain reproduces ``Sigma_{t+1}``.  With plant noise std 50 (the demonstrations had 4) most steps are
    flagged; on a plant quieter than the demonstrations' (0.5) none is."""
    noisy = ModelBasedController(shipped_promp, gym.make(ENV_ID, noise_std=50.0).unwrapped.dynamics_model(), horizon=100)
    assert noisy.gains["unmatched"].mean() > 0.5
    quiet = ModelBasedController(shipped_promp, gym.make(ENV_ID, noise_std=0.5).unwrapped.dynamics_model(), horizon=100)
    assert not quiet.gains["unmatched"].any()


def test_injected_noise_recreates_variance_the_plant_lacks(shipped_promp):
    """On a plant quieter than the demonstrations' (sigma 0.5 instead of 4), the noise required
    by Eq. 2.43-2.44 exceeds the plant's, so Eq. 2.45 injects the difference: with it the
    rollouts keep the demonstrated spread; with ``deterministic=True`` they are far narrower."""
    env = gym.make(ENV_ID, noise_std=0.5).unwrapped
    out, z, _, std, ctl = _rollout_stats(shipped_promp, env)
    assert np.all(np.linalg.norm(ctl.gains["noise"].reshape(100, -1), axis=1) > 0)
    ratio = out["states"].std(axis=0, ddof=1)[10:, 0] / std[10:, 0]
    # the smooth basis under-represents the step-to-step noise (see the module docstring),
    # so the band is wider than for the matched plant; it is far from the deterministic 0.2
    assert 0.8 <= np.median(ratio) <= 1.2, np.median(ratio)
    quiet, *_ = _rollout_stats(shipped_promp, env, deterministic=True)
    q_ratio = quiet["states"].std(axis=0, ddof=1)[10:, 0] / std[10:, 0]
    assert np.median(q_ratio) < 0.5


def test_online_linearisation_equals_precomputed_gains_for_a_linear_plant(shipped_promp):
    env = gym.make(ENV_ID).unwrapped
    lti = env.dynamics_model()
    calls = []

    def linearize(y, t):
        calls.append(t)
        return lti.A, lti.B, lti.c

    online = LinearDynamics(lti.A, lti.B, lti.c, lti.dt, lti.system_noise, lti.velocity, linearize=linearize)
    fixed = ModelBasedController(shipped_promp, lti, horizon=env.horizon)
    live = ModelBasedController(shipped_promp, online, horizon=env.horizon)
    assert live.gains is None
    y = np.array([[0.2, 1.0], [0.5, -1.0]])
    for t in (0, 37, 99):
        np.testing.assert_allclose(live.act(y, t, deterministic=True), fixed.act(y, t, deterministic=True),
                                   rtol=1e-9, atol=1e-9)
    assert len(calls) == 6


def test_blended_distribution_is_controllable(shipped_promp):
    """A blend with activations (1, 0) everywhere is the first primitive: same gains (Eq. 2.26)."""
    other = promp_gym.ProMP(shipped_promp.basis, 1, -shipped_promp.weight_mean, shipped_promp.weight_cov)
    mix = promp_gym.blend([shipped_promp, other], activations=lambda z: np.stack([np.ones_like(z), np.zeros_like(z)], -1))
    env = gym.make(ENV_ID).unwrapped
    a = ModelBasedController(shipped_promp, env.dynamics_model(), horizon=env.horizon)
    b = ModelBasedController(mix, env.dynamics_model(), horizon=env.horizon)
    np.testing.assert_allclose(b.gains["K"], a.gains["K"], rtol=1e-6, atol=1e-6 * np.abs(a.gains["K"]).max())
    np.testing.assert_allclose(b.gains["k"], a.gains["k"], rtol=1e-6, atol=1e-6 * np.abs(a.gains["k"]).max())


def test_a_controlled_blend_stays_within_two_standard_deviations_of_eq_2_26():
    """Blending the via-point primitive into one for the other via-points (Fig. 2.5(d)), activations
    (1 - z, z): 1000 controlled rollouts (plant noise seed 2, controller seed 1) lie within two standard
    deviations of the blend of Eq. 2.26 on at least 80 % of the steps after 0.05 s, positions and
    velocities (thesis Sec. 2.5.4 measures 92.7 % and 93.4 % for its maracas blends).  Measured 82.7 % and
    88.8 %; the product of the primitives' pair distributions gave 79.7 % and 81.0 %.  A per-step blend
    is not kinematically consistent (the blended velocity is not the difference of blended positions),
    so no controller reproduces it exactly: 3 of the 100 steps are unmatched."""
    env = gym.make(ENV_ID).unwrapped
    first = promp_gym.ProMP.fit(promp_gym.collect_demonstrations(ENV_ID, n=100, seed=0), n_basis=40,
                                width_factor=1.5)
    other = promp_gym.collect_demonstrations(ENV_ID, n=100, seed=5000,
                                             env_kwargs={"via_points": ((0.2, 0.6), (0.9, -0.8))})
    second = promp_gym.ProMP.fit(other, n_basis=40, width_factor=1.5)
    mix = promp_gym.blend([first, second], activations=lambda z: np.stack([1 - np.asarray(z), np.asarray(z)], -1))
    out, z, mean, std, _ = _rollout_stats(mix, env)
    keep = z >= 0.05 - 1e-9
    inside = (np.abs(out["states"] - mean) <= 2 * std)[:, keep].mean(axis=(0, 1))
    assert inside.min() >= 0.8, inside


def test_continuous_discretisation_is_the_thesis_formula_and_works(shipped_promp):
    """``discretization="continuous"`` (Eq. 2.38/2.40 literally) reproduces less exactly but still
    passes the via-points; the issue's note measured about 1.07-1.10 x optimal.  Why the default is
    ``"exact"``: 1000 rollouts (seeds of the test above) against the ProMP with analytic velocity
    rows leave a mean offset of up to 0.69 standard deviations in the positions (0.40 in the
    velocities) and position std ratios of 0.84-1.12; ``"exact"`` has 0.05 / 0.09 and 0.93-1.02."""
    env = gym.make(ENV_ID).unwrapped
    out, z, *_ = _rollout_stats(shipped_promp, env, n=1000, discretization="continuous")
    assert out["success"].mean() >= 0.9
    assert out["costs"].mean() <= 1.3 * LQRDemonstrator(env).expected_cost
    mean, cov = shipped_promp.state_distribution(z, velocity="analytic")
    std = np.sqrt(np.einsum("tii->ti", cov))
    keep = z >= 0.05 - 1e-9
    x = out["states"]
    offset = (np.abs(x.mean(axis=0) - mean) / std)[keep, 0]
    ratio = (x.std(axis=0, ddof=1) / std)[keep, 0]
    assert 0.4 < offset.max() < 1.0, offset.max()
    assert ratio.min() < 0.9, ratio.min()


def test_two_dof_reproduction():
    env = gym.make(ENV_ID, n_dof=2).unwrapped
    demos = promp_gym.collect_demonstrations(ENV_ID, n=100, seed=0, env_kwargs={"n_dof": 2})
    promp = promp_gym.ProMP.fit(demos, n_basis=30, width_factor=2.0)
    out, z, mean, std, ctl = _rollout_stats(promp, env, n=500)
    assert ctl.gains["K"].shape == (100, 2, 4)
    ratio = out["states"].std(axis=0, ddof=1)[5:] / std[5:]
    # 500 rollouts: SE of a std ratio 0.032; a 5-SE band
    assert 0.84 <= ratio.min() and ratio.max() <= 1.16, (ratio.min(), ratio.max())


@pytest.mark.parametrize("covariance_target", ["regularized", "closed_loop"])
def test_two_motors_on_one_joint_get_the_minimum_norm_split_of_one_motors_control(covariance_target):
    """A rank-deficient ``B`` (two actuators driving the same acceleration) has no unique exact gain:
    the controller takes the pseudo-inverse's minimum-norm choice (thesis Eq. 2.38/2.44's ``B^+``), so
    each motor gets half of what a single motor with the same total plant noise is given, and the
    plant sees the same closed loop (gains, feed-forward, injected noise and sampled actions)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((10, 10)) * 0.3
    promp = promp_gym.ProMP(promp_gym.core.GaussianBasis(10), 1, rng.standard_normal(10), a @ a.T + 1e-3 * np.eye(10))
    b1, b2 = np.array([[0.0], [1.0]]), np.array([[0.0, 0.0], [1.0, 1.0]])
    one = ModelBasedController(promp, LinearDynamics([[0, 1], [0, 0]], b1, None, 0.01, 0.2 * np.eye(1)),
                               covariance_target=covariance_target, seed=1)
    two = ModelBasedController(promp, LinearDynamics([[0, 1], [0, 0]], b2, None, 0.01, 0.1 * np.eye(2)),
                               covariance_target=covariance_target, seed=2)
    g1, g2 = one.gains, two.gains
    np.testing.assert_allclose(g2["K"][:, 0], g2["K"][:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b2 @ g2["K"], b1 @ g1["K"], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(g2["k"] @ b2.T, g1["k"] @ b1.T, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(b2 @ g2["noise"] @ b2.T, b1 @ g1["noise"] @ b1.T, rtol=1e-10, atol=1e-12)
    assert np.abs(g1["noise"]).max() > 1.0   # this ProMP asks for more noise than the plant has
    y = np.array([0.3, -0.2])
    np.testing.assert_allclose(b2 @ two.act(y, 40, deterministic=True), b1 @ one.act(y, 40, deterministic=True),
                               rtol=1e-10)
    n = 20000   # sampled actions: the std of the plant's acceleration; SE of a std ratio 0.005, 4-SE band
    acc1 = (one.act(np.tile(y, (n, 1)), np.full(n, 40)) @ b1.T)[:, 1]
    acc2 = (two.act(np.tile(y, (n, 1)), np.full(n, 40)) @ b2.T)[:, 1]
    assert abs(acc2.std() / acc1.std() - 1) < 0.02, (acc1.std(), acc2.std())


def test_bad_arguments_are_clear_errors(shipped_promp):
    env = gym.make(ENV_ID).unwrapped
    with pytest.raises(TypeError, match="dynamics"):
        ModelBasedController(shipped_promp, "double integrator")
    with pytest.raises(ValueError, match="DoFs"):
        ModelBasedController(shipped_promp, LinearDynamics.double_integrator(2, 0.01))
    with pytest.raises(ValueError, match="discretization"):
        ModelBasedController(shipped_promp, env.dynamics_model(), discretization="euler")
    with pytest.raises(ValueError, match="horizon"):
        ModelBasedController(shipped_promp, env.dynamics_model(), horizon=0)
    # a non-symmetric matrix was symmetrised silently (the controller ran on another regularisation)
    with pytest.raises(ValueError, match=r"regularization must be symmetric .* largest asymmetry is 0.0005"):
        ModelBasedController(shipped_promp, env.dynamics_model(), regularization=[[1e-3, 5e-4], [0.0, 1e-3]])
    # a negative variance would shrink Sigma_t before the gains invert it
    with pytest.raises(ValueError, match="regularization must be finite and positive semi-definite"):
        ModelBasedController(shipped_promp, env.dynamics_model(), regularization=(-1e-3, 1e-3))
    with pytest.raises(TypeError, match="distribution"):
        ModelBasedController(np.zeros(3), env.dynamics_model())
    with pytest.raises(ValueError, match="covariance_target"):
        ModelBasedController(shipped_promp, env.dynamics_model(), covariance_target="exact")
    with pytest.raises(ValueError, match="covariance_target"):
        ModelBasedController(shipped_promp, env.dynamics_model(), covariance_target="closed_loop",
                             discretization="continuous")
    with pytest.raises(ValueError, match="closed_loop_iterations"):
        ModelBasedController(shipped_promp, env.dynamics_model(), covariance_target="closed_loop",
                             closed_loop_iterations=0)
    # a float horizon ran (the policy's episode check only knew ints); a string speed crashed in numpy
    with pytest.raises(ValueError, match="horizon must be a positive integer, got 50.0"):
        ModelBasedController(shipped_promp, env.dynamics_model(), horizon=50.0)
    with pytest.raises(ValueError, match="speed must be a positive number"):
        ModelBasedController(shipped_promp, env.dynamics_model(), speed="2")
    with pytest.raises(ValueError, match="control_noise must be one of"):
        ModelBasedController(shipped_promp, env.dynamics_model(), control_noise="zero")
    # a derived horizon of 0 steps said "horizon must be a positive integer, got 0" to a caller who gave none
    with pytest.raises(ValueError, match=r"the movement \(1 s at speed 1\) is shorter than half a control step of 2 s"):
        ModelBasedController(shipped_promp, LinearDynamics.double_integrator(1, 2.0))


@pytest.mark.parametrize("y, t, match", [
    ([np.nan, 0.0], 3, "y contains NaN or inf"),
    ([0.0, 0.0, 0.0], 3, r"y must have shape \(2,\) or \(B, 2\)"),
    ([0.0, 0.0], -5, "t must be >= 0, got -5"),
    ([0.0, 0.0], 3.7, "t must be an integer step index"),
    ([0.0, 0.0], "3", "t must be an integer step index"),
    ([0.0, 0.0], True, "t must be an integer step index"),
    ([[0.0, 0.0], [0.0, 0.0]], [1, 2, 3], "t must be an int or have one entry per state"),
])
def test_act_refuses_bad_states_and_steps(shipped_promp, y, t, match):
    # a NaN state returned NaN actions, t = -5 ran step 0, t = 3.7 step 3, t = "3" step 3 (for the
    # single-state path and the batched one alike)
    env = gym.make(ENV_ID).unwrapped
    ctl = ModelBasedController(shipped_promp, env.dynamics_model(), horizon=env.horizon)
    with pytest.raises(ValueError, match=match):
        ctl.act(y, t)
    if np.ndim(y) == 1 and not isinstance(t, (list, str, bool)):   # the batched path too
        with pytest.raises(ValueError, match=match.split(",")[0]):
            ctl.act(np.atleast_2d(y), np.atleast_1d(t))


def test_a_singular_state_covariance_without_regularisation_names_itself():
    # a fixed start (zero weight covariance) with regularization=0 raised a bare LinAlgError
    p = promp_gym.ProMP(promp_gym.GaussianBasis(5), 1, np.ones(5), np.zeros((5, 5)), 1.0)
    with pytest.raises(ValueError, match=r"Sigma_t \+ regularization is not positive definite at 100 step\(s\)"):
        ModelBasedController(p, LinearDynamics.double_integrator(1, 0.01, 0.1), regularization=0.0)


def _conditioned_rollouts(p, dyn, n=4000, steps=50, **kwargs):
    """``n`` rollouts of the 1-DoF double integrator (noise std 0.1) for ``steps`` steps: the positions."""
    ctl = ModelBasedController(p, dyn, **kwargs)
    ad, bd, _ = dyn.discrete()
    rng = np.random.default_rng(1)
    y = rng.multivariate_normal(*ctl.start_distribution(), size=n)
    for t in range(steps):
        u = ctl.act(y, np.full(n, t), rng=rng) + rng.normal(size=(n, 1)) * 0.1 / np.sqrt(dyn.dt)
        y = y @ ad.T + u @ bd.T
    return y[:, 0], ctl


def test_the_regularisation_floors_the_reproduced_variance_of_a_tight_via_point():
    # the module docstring's numbers: conditioned to a 1e-6 variance (std 0.001) at z = 0.5, the
    # default regularisation (1e-5 on positions) reproduces about sqrt(1e-5) = 0.0032 and none 0.001.
    # 4000 rollouts: the sample std has a relative standard error of 1.1 %; 10 % bands are 9 SE.
    rng = np.random.default_rng(0)
    a = rng.normal(size=(10, 10)) * 0.3
    p = promp_gym.ProMP(promp_gym.GaussianBasis(10), 1, rng.normal(size=10), a @ a.T + 1e-3 * np.eye(10))
    pc = p.condition(0.5, q=[1.0], cov=1e-6)
    dyn = LinearDynamics.double_integrator(1, 0.01, 0.1)
    target = np.sqrt(pc.state_distribution([0.5])[1][0, 0, 0])
    assert target == pytest.approx(1e-3, rel=0.01)
    default, ctl = _conditioned_rollouts(pc, dyn)
    assert default.std() == pytest.approx(np.sqrt(1e-5), rel=0.1)
    assert np.sqrt(ctl.closed_loop_covariance()[50, 0, 0]) == pytest.approx(default.std(), rel=0.1)
    none, _ = _conditioned_rollouts(pc, dyn, regularization=0.0)
    assert none.std() == pytest.approx(target, rel=0.1)
    assert abs(none.mean() - 1.0) < 5 * target / np.sqrt(len(none))


def test_thesis_control_noise_rule_injects_nothing_where_eq_2_45_is_indefinite():
    # two actuators on two DoFs; the plant is noisy on the first only, so Sigma_u - Sigma'_u has a
    # negative and a positive direction wherever the distribution asks for noise the second lacks
    rng = np.random.default_rng(3)
    a = rng.normal(size=(16, 16)) * 0.3
    p = promp_gym.ProMP(promp_gym.GaussianBasis(8), 2, rng.normal(size=16), a @ a.T + 1e-3 * np.eye(16))
    dyn = LinearDynamics(np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]]),
                         np.vstack([np.zeros((2, 2)), np.eye(2)]), dt=0.01, system_noise=np.diag([50.0, 0.0]))
    part = ModelBasedController(p, dyn, control_noise="positive_part")
    thesis = ModelBasedController(p, dyn, control_noise="thesis")
    diff = np.linalg.eigvalsh(part.gains["required_noise"] - dyn.system_noise)
    indefinite = (diff[:, 0] < 0) & (diff[:, 1] > 0)
    assert indefinite.sum() > 10
    np.testing.assert_array_equal(thesis.gains["noise"][indefinite], 0.0)
    assert np.all(np.linalg.eigvalsh(part.gains["noise"][indefinite])[:, 1] > 0)
    # where the difference is positive semi-definite the two rules agree
    np.testing.assert_allclose(thesis.gains["noise"][~indefinite], part.gains["noise"][~indefinite], atol=1e-12)


def test_closed_loop_target_hands_back_the_variance_the_regularisation_swallows():
    """``covariance_target="closed_loop"`` reproduces the ProMP's spread where the regularised gains lose it.

    ViaPoint-v0's ProMP fitted on only 10 demonstrations (seed 0; rank-deficient, like hockey's
    sets), a deliberately large regularisation (1e-3, 1e-1), 4000 rollouts of the controller on
    its own plant (the env's double-integrator model with its noise) started from the ProMP's
    start distribution (seed 5).  Std ratio executed / ProMP of positions and velocities, median
    over the steps after 0.05 s (its standard error ~1/sqrt(8000) = 1.1 %): the regularised gains
    lose 17 % (analytic median 0.832), the closed-loop target gives it back (analytic 0.996).
    """
    cfg = dict(TASKS[ENV_ID]["fit"])
    cfg.pop("n_demos")
    demos = promp_gym.collect_demonstrations(ENV_ID, n=10, seed=cfg.pop("seed"))
    promp = promp_gym.ProMP.fit(demos, **cfg)
    env = gym.make(ENV_ID).unwrapped
    dyn = env.dynamics_model()
    ad, bd, cd = dyn.discrete()
    noise_chol = np.linalg.cholesky(dyn.system_noise / env.dt)
    z = np.arange(env.horizon + 1) / env.horizon
    _, cov = promp.state_distribution(z, dt=env.dt, velocity=dyn.velocity)
    sd = np.sqrt(np.einsum("tii->ti", cov))
    medians = {}
    for target in ("regularized", "closed_loop"):
        ctl = ModelBasedController(promp, dyn, horizon=env.horizon, regularization=(1e-3, 1e-1),
                                   covariance_target=target)
        rng = np.random.default_rng(5)
        y = rng.multivariate_normal(*ctl.start_distribution(), size=4000)
        ratios = []
        for t in range(env.horizon):
            u = ctl.act(y, np.full(len(y), t), rng)
            y = y @ ad.T + (u + rng.standard_normal(u.shape) @ noise_chol.T) @ bd.T + cd
            if t + 1 >= 5 and t + 1 < env.horizon:
                ratios.append(y.std(0) / sd[t + 1])
        medians[target] = float(np.median(ratios))
        # the analytic closed-loop covariance says the same as the 4000 rollouts
        analytic = np.sqrt(np.einsum("tii->ti", ctl.closed_loop_covariance())) / sd
        assert abs(float(np.median(analytic[5:-1])) - medians[target]) < 0.02, target
    print(medians)
    assert medians["regularized"] < 0.88, medians
    assert abs(medians["closed_loop"] - 1) < 0.04, medians


def test_a_blend_whose_gains_make_the_loop_diverge_is_flagged():
    """A per-step blend (Eq. 2.26) of a 2-DoF primitive and its own via-point conditioning on a noise-free
    double integrator: with ``regularization=(1e-9, 1e-8)`` the gains that chase the blend's inconsistent
    consecutive states reached 1e5 and the closed loop's covariance 1e160 times the blend's, silently (a
    probe's rollouts blew up to 1e80).  Now ``divergent`` is set and a RuntimeWarning says so; the default
    regularisation keeps that loop bounded, and a ProMP (consistent with its plant) skips the check."""
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 101)
    demos = []
    for _ in range(30):
        a, b, c = rng.standard_normal(3)
        demos.append(np.c_[np.sin(2 * t) * (1 + .3 * a) + .2 * b * t ** 2, np.cos(3 * t) * (1 + .2 * c) - .3 * a * t])
    promp = promp_gym.ProMP.fit(demos, n_basis=10, dt=0.01, prior_scale=1e-6)
    dyn = LinearDynamics.double_integrator(2, 0.01, noise_std=0.0)
    mix = promp_gym.blend([promp, promp.condition(0.5, q=[1.0, 0.2], cov=1e-4)],
                          activations=lambda z: np.stack([1 - np.asarray(z), np.asarray(z)], -1))
    with pytest.warns(RuntimeWarning, match="the closed loop diverges from the distribution"):
        tight = ModelBasedController(mix, dyn, regularization=(1e-9, 1e-8))
    assert tight.divergent
    assert not np.all(np.isfinite(tight.closed_loop_covariance())) or \
        np.max(np.einsum("tii->ti", tight.closed_loop_covariance())) > 1e10
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not ModelBasedController(mix, dyn).divergent
        assert not ModelBasedController(promp, dyn, regularization=(1e-9, 1e-8)).divergent


def test_each_closed_loop_iteration_moves_the_gains_towards_the_fixed_point():
    """``closed_loop_iterations`` counts fixed-point steps from the regularised gains: one step already
    changes them, and the analytic closed-loop spread comes closer to the ProMP's with each of 1, 2, 3
    steps (a mutation test: one iteration fewer passed the 4000-rollout test above).  ViaPoint-v0's
    ProMP on 10 demonstrations (seed 0), regularisation (1e-3, 1e-1), median |std ratio - 1| over the
    steps after 0.05 s."""
    cfg = dict(TASKS[ENV_ID]["fit"])
    cfg.pop("n_demos")
    promp = promp_gym.ProMP.fit(promp_gym.collect_demonstrations(ENV_ID, n=10, seed=cfg.pop("seed")), **cfg)
    env = gym.make(ENV_ID).unwrapped
    dyn = env.dynamics_model()
    z = np.arange(env.horizon + 1) / env.horizon
    sd = np.sqrt(np.einsum("tii->ti", promp.state_distribution(z, dt=env.dt, velocity=dyn.velocity)[1]))
    kw = dict(horizon=env.horizon, regularization=(1e-3, 1e-1))
    regularized = ModelBasedController(promp, dyn, **kw)
    misses = []
    for iterations in (1, 2, 3):
        ctl = ModelBasedController(promp, dyn, covariance_target="closed_loop", closed_loop_iterations=iterations, **kw)
        if iterations == 1:
            assert not np.allclose(ctl.gains["K"], regularized.gains["K"], rtol=1e-6)
        ratio = np.sqrt(np.einsum("tii->ti", ctl.closed_loop_covariance())) / sd
        misses.append(float(np.median(np.abs(ratio[5:-1] - 1))))
    assert misses[0] > misses[1] > misses[2], misses


@pytest.mark.parametrize("reg", [0.0, 1e-3])
def test_required_noise_is_eq_2_43_2_44_with_the_gains_regularised_inverse(reg):
    # a random joint distribution of (y_t, y_{t+1}) for one double-integrator DoF; regularization=0
    # is Eq. 2.43-2.44 as written, otherwise Sigma_t^-1 is the (Sigma_t + R)^-1 the gains invert
    from promp_gym.control.model_based import compute_gains
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 4))
    joint = a @ a.T + 0.1 * np.eye(4)
    cov_t, cross, cov_n = joint[:2, :2], joint[:2, 2:], joint[2:, 2:]
    dt = 0.01
    dyn = LinearDynamics.double_integrator(1, dt, noise_std=0.0, velocity="forward")
    ad, bd, cd = dyn.discrete()
    r = reg * np.eye(2)
    got = compute_gains(ad[None], bd[None], cd[None], np.zeros((1, 2)), cov_t[None], np.zeros((1, 2)),
                        cov_n[None], cross[None], dyn.system_noise, dt, r)["required_noise"][0]
    sigma_s_dt = cov_n - cross.T @ np.linalg.solve(cov_t + r, cross)            # Eq. 2.43
    bp = np.linalg.pinv(bd)
    np.testing.assert_allclose(got, dt * bp @ sigma_s_dt @ bp.T, rtol=1e-10)    # Eq. 2.44
    literal = dt * bp @ (cov_n - cross.T @ np.linalg.inv(cov_t) @ cross) @ bp.T
    assert (abs(got - literal).max() < 1e-12 * abs(literal).max()) == (reg == 0)
