"""Tests of promp_gym.core.learning and ProMP.fit (Alg. 1-2, Eq. 2.11-2.19, footnote 2, Higham).

Two kinds of tolerance appear below:

* analytic identities (a formula evaluated two ways) are checked to round-off, scaled by the
  condition number of the matrices involved;
* statistics of samples are checked against the population value in units of their standard
  error, computed for the sample size used (N = 2000 weight samples); with a fixed seed the result
  is deterministic, and a 5-standard-error bound on each of ~100-200 entries would be exceeded
  by a correct implementation with probability < 1e-4 for a fresh seed.
"""
import numpy as np
import pytest

from promp_gym import ProMP
from promp_gym.core import GaussianBasis, VonMisesBasis, em_weight_distribution, fit_weights, nearest_spd
from promp_gym.core.learning import check_spd, weight_distribution


def random_spd(rng, n, lo=0.1, hi=2.0):
    """SPD matrix with eigenvalues uniform in [lo, hi] and random (dense) eigenvectors."""
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * rng.uniform(lo, hi, n)) @ q.T


def trajectories_from_weights(basis, weights, n_samples, n_dof):
    """Positions (N, T, d) of y_j = Phi w_j, w = [w_1 (K), ..., w_d (K)] stacked DoF by DoF."""
    z = np.linspace(0.0, 1.0, n_samples)
    phi = basis(z)
    k = basis.n_basis
    w = weights.reshape(len(weights), n_dof, k)
    return np.einsum("tk,ndk->ntd", phi, w)


# ------------------------------------------------------------------- Higham
def test_nearest_spd_of_indefinite_matrix_is_spd_and_nearest():
    rng = np.random.default_rng(0)
    n = 6
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.array([-1.0, -0.2, 0.0, 0.5, 1.0, 3.0])
    a = (q * eig) @ q.T
    x = nearest_spd(a)
    np.testing.assert_array_equal(x, x.T)
    np.linalg.cholesky(x)                               # raises if not positive definite
    assert np.linalg.eigvalsh(x).min() > 0
    # Higham (1988): for symmetric A the nearest PSD matrix removes the negative eigenvalues,
    # so ||A - X||_F = ||negative part||_F; the eigenvalue floor (1e-12 * 3) changes it by ~1e-12.
    assert np.linalg.norm(a - x) == pytest.approx(np.sqrt(1.0 + 0.04), abs=1e-9)
    # ... and keeps the positive part: same eigenvectors, eigenvalues max(eig, floor)
    np.testing.assert_allclose(q.T @ x @ q, np.diag(np.maximum(eig, 0.0)), atol=1e-9)


def test_nearest_spd_of_nonsymmetric_matrix_projects_symmetric_part():
    # for non-symmetric A = B + C (B symmetric, C skew) the nearest PSD matrix is that of B,
    # at squared distance ||C||^2 + ||B_-||^2
    rng = np.random.default_rng(1)
    b = random_spd(rng, 5) - 0.3 * np.eye(5)
    c = rng.standard_normal((5, 5))
    c = c - c.T
    x = nearest_spd(b + c)
    vals = np.linalg.eigvalsh(b)
    expected = np.sqrt(np.linalg.norm(c) ** 2 + np.sum(np.minimum(vals, 0) ** 2))
    assert np.linalg.norm(b + c - x) == pytest.approx(expected, rel=1e-9)
    np.linalg.cholesky(x)


@pytest.mark.parametrize("scale", [1.0, 1e-6, 1e4])
def test_nearest_spd_leaves_spd_matrix_unchanged(scale):
    # scales of weight covariances in practice (m^2 for positions, 1e-6 for mm-level spreads)
    rng = np.random.default_rng(2)
    a = scale * random_spd(rng, 8, lo=1e-3, hi=10.0)
    # round trip through eigh: error ~ n * eps * ||A|| = 8 * 2e-16 * 10 * scale
    np.testing.assert_allclose(nearest_spd(a), a, rtol=0, atol=1e-12 * scale)


def test_nearest_spd_rank_deficient_gets_floor_and_min_eig():
    rng = np.random.default_rng(3)
    v = rng.standard_normal((6, 2))
    a = v @ v.T                                        # rank 2, PSD but not PD
    x = nearest_spd(a)
    np.linalg.cholesky(x)
    x = nearest_spd(a, min_eig=1e-3)
    assert np.linalg.eigvalsh(x).min() == pytest.approx(1e-3, rel=1e-6)


def test_nearest_spd_on_stack():
    rng = np.random.default_rng(4)
    a = rng.standard_normal((3, 4, 4))
    x = nearest_spd(a)
    assert x.shape == (3, 4, 4)
    for m in x:
        np.linalg.cholesky(m)


@pytest.mark.parametrize("a", [np.ones((2, 3)), np.ones(3), np.array([[1.0, np.nan], [0.0, 1.0]])])
def test_nearest_spd_rejects_bad_input(a):
    with pytest.raises(ValueError, match="a must"):
        nearest_spd(a)


def test_check_spd_names_the_argument():
    with pytest.raises(ValueError, match="my_cov must be symmetric positive definite.*eigenvalue"):
        check_spd(np.array([[1.0, 2.0], [2.0, 1.0]]), "my_cov")
    with pytest.raises(ValueError, match="my_cov must be symmetric"):
        check_spd(np.array([[1.0, 0.5], [0.0, 1.0]]), "my_cov")
    with pytest.raises(ValueError, match="my_cov must be a square"):
        check_spd(np.eye(3)[:2], "my_cov")


# ------------------------------------------------------------------- Eq. 2.11-2.12
def test_fit_weights_recovers_weights_in_the_span():
    rng = np.random.default_rng(5)
    b = GaussianBasis(12)
    phi = b(np.linspace(0, 1, 80))
    w = rng.standard_normal((3, 12))
    y = phi @ w.T
    # ridge 1e-12 against Phi^T Phi with eigenvalues >= ~1e-2: bias ~ 1e-10 relative
    np.testing.assert_allclose(fit_weights(phi, y), w, atol=1e-8)
    # it is Eq. 2.11 with an explicit inverse
    lam = 1e-2
    ref = (np.linalg.inv(phi.T @ phi + lam * np.eye(12)) @ phi.T @ y).T
    np.testing.assert_allclose(fit_weights(phi, y, ridge=lam), ref, rtol=1e-10, atol=1e-12)
    # Eq. 2.12 (with Psi^T Psi) and an explicit inverse
    gam = b(np.linspace(0, 1, 80), 3)
    ref = (np.linalg.inv(phi.T @ phi + 1e-12 * np.eye(12) + 1e-6 * gam.T @ gam) @ phi.T @ y).T
    np.testing.assert_allclose(fit_weights(phi, y, jerk=gam, jerk_weight=1e-6), ref, rtol=1e-7, atol=1e-9)


def test_fit_weights_singular_system_names_ridge():
    phi = GaussianBasis(10)(np.linspace(0, 1, 3))       # 3 samples, 10 weights
    with pytest.raises(ValueError, match="ridge"):
        fit_weights(phi, np.ones((3, 1)), ridge=0.0)


def test_jerk_regularisation_lowers_mean_squared_jerk_on_noisy_demos():
    # 20 noisy demonstrations (white noise, std 1 cm) of smooth strokes, a rich basis (K = 40,
    # where the issue says jerk regularisation pays off).  Ridge follows the noise, whose jerk
    # is huge; the jerk penalty removes it.  Over seeds 0-7 the ratio of mean squared jerks of the
    # mean was 0.21-0.46 (per demonstration at most 0.23), and both fits stayed within the noise
    # level of the demonstrations' mean, 0.01 / sqrt(20) = 2.2e-3 RMS (measured 1.3-1.7e-3), so
    # 0.6 and 2.2e-3 are margins, not thresholds fitted to one seed.
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 101)
    clean, demos = [], []
    for _ in range(20):
        y = (1 + 0.1 * rng.standard_normal()) * np.sin(2 * np.pi * t) + 0.5 * t
        clean.append(y)
        demos.append((y + 0.01 * rng.standard_normal(t.size))[:, None])
    ridge = ProMP.fit(demos, n_basis=40, regularization="ridge", dt=0.01)
    jerk = ProMP.fit(demos, n_basis=40, regularization="jerk", jerk_weight=1e-11, dt=0.01)
    assert ridge.duration == pytest.approx(1.0) and jerk.duration == pytest.approx(1.0)
    zz = np.linspace(0, 1, 501)

    def msj(p):
        return np.mean((p.basis(zz, 3) / p.duration ** 3 @ p.weight_mean) ** 2)

    def rms(p):
        return np.sqrt(np.mean((p.basis(t) @ p.weight_mean - np.mean(clean, axis=0)) ** 2))

    assert msj(jerk) < 0.6 * msj(ridge)
    assert rms(jerk) < 2.2e-3                             # still fits the movement itself
    # every single demonstration's fit is smoother too
    jr = np.mean((ridge.basis(zz, 3) @ ridge.demo_weights.T) ** 2, axis=0)
    jj = np.mean((jerk.basis(zz, 3) @ jerk.demo_weights.T) ** 2, axis=0)
    assert np.all(jj < 0.5 * jr)


def test_jerk_penalty_is_invariant_to_the_time_scale():
    """Eq. 2.12 with Gamma the jerk in seconds, d^3 phi / dz^3 / T^3: the same samples read at twice the step
    (T = 2 s instead of 1 s) have 2^-6 times the squared jerk, so ``jerk_weight`` x 2^6 must give the same
    weights.  Five noisy sines (seed 0), K = 20, jerk_weight 1e-7; the penalty moves the weights by > 1e-2
    from the ridge fit, and the two jerk fits agree to round-off (rtol 1e-7)."""
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 101)
    demos = [np.sin(3 * t)[:, None] + 0.05 * rng.standard_normal((101, 1)) for _ in range(5)]
    one = ProMP.fit(demos, n_basis=20, regularization="jerk", jerk_weight=1e-7, dt=0.01)
    two = ProMP.fit(demos, n_basis=20, regularization="jerk", jerk_weight=1e-7 * 2 ** 6, dt=0.02)
    ridge = ProMP.fit(demos, n_basis=20, dt=0.01)
    assert np.abs(one.weight_mean - ridge.weight_mean).max() > 1e-2          # the penalty bites
    np.testing.assert_allclose(two.weight_mean, one.weight_mean, rtol=1e-7, atol=1e-9)


# ------------------------------------------------------------------- Eq. 2.13-2.14
def test_weight_distribution_is_inverse_wishart_map():
    rng = np.random.default_rng(6)
    w = rng.standard_normal((30, 5)) @ rng.standard_normal((5, 5))
    n = len(w)
    lam_w, lam = 0.3, 4.0
    mean, cov = weight_distribution(w, prior_scale=lam_w, prior_dof=lam)
    np.testing.assert_allclose(mean, w.mean(axis=0), rtol=1e-13)
    sigma_hat = np.cov(w, rowvar=False)                 # unbiased, Eq. 2.13
    expected = (n * sigma_hat + lam_w * np.eye(5)) / (n + lam)   # Eq. 2.14
    np.testing.assert_allclose(cov, expected, rtol=1e-12, atol=1e-14)


def test_weight_distribution_prior_makes_covariance_pd_with_few_demos():
    # N = 4 demonstrations of 12 weights: the sample covariance has rank 3; lambda_w I makes the
    # MAP estimate positive definite with smallest eigenvalue lambda_w / (N + lambda)
    rng = np.random.default_rng(7)
    w = rng.standard_normal((4, 12))
    _, cov = weight_distribution(w, prior_scale=1e-4, prior_dof=1.0)
    np.linalg.cholesky(cov)
    assert np.linalg.eigvalsh(cov).min() == pytest.approx(1e-4 / 5, rel=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    ({"prior_dof": float("nan")}, "prior_dof must be a number >= 0, got nan"),   # (was nearest_spd's "a must be finite")
    ({"prior_scale": float("inf")}, "prior_scale must be a number >= 0, got inf"),
    ({"prior_scale": "1"}, "prior_scale must be a number >= 0, got '1'"),          # (was a bare TypeError)
    ({"prior_scale": -5.0, "alpha": 0.1}, "prior_scale must be a number >= 0"),    # (checked with alpha too)
])
def test_weight_distribution_names_a_bad_prior(kwargs, match):
    w = np.random.default_rng(0).standard_normal((4 if "alpha" not in kwargs else 1, 3))
    with pytest.raises(ValueError, match=match):
        weight_distribution(w, **kwargs)


def test_single_demonstration_prior_alpha_identity():
    # footnote 2: with one demonstration the prior variance profile alpha I is the covariance
    w = np.array([[1.0, -2.0, 3.0]])
    mean, cov = weight_distribution(w, alpha=0.25)
    np.testing.assert_array_equal(mean, w[0])
    np.testing.assert_array_equal(cov, 0.25 * np.eye(3))
    with pytest.raises(ValueError, match="alpha"):
        weight_distribution(w)
    with pytest.raises(ValueError, match="alpha must be a positive"):
        weight_distribution(w, alpha=-1.0)


def test_fit_single_demonstration_with_alpha():
    b = GaussianBasis(7)
    w = np.linspace(-1, 1, 7)
    demo = trajectories_from_weights(b, w[None], 50, 1)[0]
    p = ProMP.fit([demo], n_basis=7, alpha=1e-3)
    np.testing.assert_allclose(p.weight_mean, w, atol=1e-8)
    np.testing.assert_array_equal(p.weight_cov, 1e-3 * np.eye(7))


def test_fit_uses_eq_2_14_on_the_demo_weights():
    rng = np.random.default_rng(8)
    demos = [np.cumsum(rng.standard_normal((60, 2)), axis=0) * 0.01 for _ in range(10)]
    p = ProMP.fit(demos, n_basis=6, prior_scale=1e-3, prior_dof=2.0)
    w = p.demo_weights
    expected = (10 * np.cov(w, rowvar=False) + 1e-3 * np.eye(12)) / 12.0
    np.testing.assert_allclose(p.weight_cov, expected, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(p.weight_mean, w.mean(0), rtol=1e-12, atol=1e-15)


# ------------------------------------------------------------------- recovery
def test_fit_recovers_weight_distribution_from_2000_samples():
    # Known mu_w, Sigma_w for 2 DoFs x 8 basis functions (dense, correlated across DoFs);
    # 2000 weight samples -> noise-free trajectories through the same basis -> ProMP.fit.
    rng = np.random.default_rng(42)
    k, d, n = 8, 2, 2000
    basis = GaussianBasis(k)
    mu = rng.uniform(-1, 1, d * k)
    sigma = random_spd(rng, d * k, lo=0.05, hi=1.0)
    w = rng.multivariate_normal(mu, sigma, size=n)
    demos = trajectories_from_weights(basis, w, 101, d)
    p = ProMP.fit(demos, n_basis=k)
    assert p.n_dof == d and p.basis == basis
    # 1) each demonstration's weights come back to round-off (cond(Phi^T Phi) ~ 2e3, ridge 1e-12)
    np.testing.assert_allclose(p.demo_weights, w, atol=1e-8)
    # 2) mu_w within sampling error: SE_i = sqrt(Sigma_ii / N); 5 SE on each of 16 entries
    se_mu = np.sqrt(np.diag(sigma) / n)
    assert np.max(np.abs(p.weight_mean - mu) / se_mu) < 5.0
    # 3) Sigma_w within sampling error: for Gaussian samples
    #    Var(hat Sigma_ij) = (Sigma_ii Sigma_jj + Sigma_ij^2) / (N - 1); 5 SE on each of 136 entries.
    #    (prior_scale 1e-6 / N shifts the diagonal by 5e-10, far below SE ~ 1e-2.)
    dg = np.diag(sigma)
    se_cov = np.sqrt((np.outer(dg, dg) + sigma ** 2) / (n - 1))
    assert np.max(np.abs(p.weight_cov - sigma) / se_cov) < 5.0
    # the bound is tight enough to catch a wrong estimator: a covariance off by 10% fails it
    assert np.max(np.abs(1.1 * p.weight_cov - sigma) / se_cov) > 5.0


def test_demonstrations_of_different_lengths_are_aligned_by_phase():
    # The same 6 trajectories (exactly in the basis' span) sampled at 101 and at 257 points, or
    # each at its own length: Alg. 1 maps each onto z in [0, 1], so the weights agree up to the
    # round-off of the regression (cond ~ 2e3 -> atol 1e-8).
    rng = np.random.default_rng(9)
    basis = GaussianBasis(10)
    w = rng.standard_normal((6, 2 * 10))
    short = list(trajectories_from_weights(basis, w, 101, 2))
    long = list(trajectories_from_weights(basis, w, 257, 2))
    mixed = [trajectories_from_weights(basis, w[i:i + 1], n, 2)[0]
             for i, n in enumerate([40, 101, 257, 77, 150, 500])]
    p_short = ProMP.fit(short, n_basis=10, dt=0.01)
    p_long = ProMP.fit(long, n_basis=10, dt=0.01)
    p_mixed = ProMP.fit(mixed, n_basis=10, dt=0.01)
    np.testing.assert_allclose(p_short.demo_weights, w, atol=1e-8)
    np.testing.assert_allclose(p_long.demo_weights, p_short.demo_weights, atol=1e-8)
    np.testing.assert_allclose(p_mixed.demo_weights, p_short.demo_weights, atol=1e-8)
    # the duration is the mean demonstration duration (T_i - 1) * dt
    assert p_short.duration == pytest.approx(1.0)
    assert p_long.duration == pytest.approx(2.56)
    assert p_mixed.duration == pytest.approx(np.mean([39, 100, 256, 76, 149, 499]) * 0.01)


def test_smooth_trajectories_resampled_give_the_same_weights():
    # not in the span: sin/cos strokes sampled at 100 and 400 points.  The least-squares fit is
    # then a discretised projection; the weights differ only by the quadrature error of the
    # sampling (~1e-3 relative here), while a time-based instead of phase-based alignment would
    # fit a 4x longer movement and differ by O(1).
    basis_k = 15
    demos_a, demos_b = [], []
    for a in (0.8, 1.0, 1.3):
        for n, out in ((100, demos_a), (400, demos_b)):
            z = np.linspace(0, 1, n)
            out.append(np.c_[a * np.sin(np.pi * z), np.cos(2 * np.pi * z) * z])
    pa = ProMP.fit(demos_a, n_basis=basis_k)
    pb = ProMP.fit(demos_b, n_basis=basis_k)
    zz = np.linspace(0, 1, 200)
    ma, _ = pa.state_distribution(zz)
    mb, _ = pb.state_distribution(zz)
    np.testing.assert_allclose(ma[:, :2], mb[:, :2], atol=2e-3)


# ------------------------------------------------------------------- bad input
def test_fit_warns_when_a_demonstration_has_fewer_samples_than_basis_functions():
    """Eight samples cannot pin twenty weights: the ridge fit says so, the jerk fit (which fixes the
    weights between the samples by smoothness, Eq. 2.12) and a well-posed fit do not."""
    import warnings

    t = np.linspace(0, 1, 8)
    demos = [np.sin(np.pi * t + 0.05 * i)[:, None] for i in range(10)]
    with pytest.warns(UserWarning, match="8 samples for 20 basis functions: its ridge fit is underdetermined"):
        ProMP.fit(demos, n_basis=20)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ProMP.fit(demos, n_basis=20, regularization="jerk")
        ProMP.fit(demos, n_basis=8)


def test_fit_rejects_mixed_dof_counts():
    demos = [np.zeros((50, 2)), np.zeros((50, 2)), np.zeros((50, 3))]
    with pytest.raises(ValueError, match=r"demos must all have the same number of DoFs.*demos\[2\] has 3"):
        ProMP.fit(demos, n_basis=5)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_fit_rejects_nan_demonstrations(bad):
    demos = [np.zeros((50, 1)), np.zeros((50, 1))]
    demos[1][17, 0] = bad
    with pytest.raises(ValueError, match=r"demos\[1\] contains NaN"):
        ProMP.fit(demos, n_basis=5)


def test_fit_needs_two_demonstrations_or_alpha():
    with pytest.raises(ValueError, match=r"fewer than two demonstrations.*alpha"):
        ProMP.fit([np.zeros((50, 1))], n_basis=5)
    with pytest.raises(ValueError, match=r"fewer than two demonstrations.*alpha"):
        ProMP.fit(np.zeros((1, 50, 2)), n_basis=5)


@pytest.mark.parametrize("kwargs, match", [
    ({"regularization": "lasso"}, "regularization"),
    ({"basis": "fourier"}, "basis"),
    ({"ridge": -1.0}, "ridge"),
    ({"jerk_weight": -1.0}, "jerk_weight"),
    ({"n_basis": 1}, "n_basis"),
    ({"dt": 0.0}, "dt"),
])
def test_fit_rejects_bad_settings(kwargs, match):
    demos = [np.zeros((50, 1)), np.ones((50, 1))]
    args = {"n_basis": 5, **kwargs}
    with pytest.raises(ValueError, match=match):
        ProMP.fit(demos, **args)


@pytest.mark.parametrize("demos, err, match", [
    ("not demos", TypeError, "demos must be"),
    ([], ValueError, "demos is empty"),
    ([np.zeros((1, 1)), np.zeros((5, 1))], ValueError, r"demos\[0\] must have at least 2 samples"),
    ([np.zeros((5, 1, 1)), np.zeros((5, 1))], ValueError, r"demos\[0\] must be a \(T, n_dof\) array"),
])
def test_fit_rejects_malformed_demos(demos, err, match):
    with pytest.raises(err, match=match):
        ProMP.fit(demos, n_basis=5)


# ------------------------------------------------------------------- EM (Alg. 2)
@pytest.mark.parametrize("min_eig", [-1.0, 0.0, np.nan, "1e-3"])
def test_nearest_spd_refuses_a_floor_that_is_not_positive(min_eig):
    # min_eig = -1 returned eigenvalues [-1, 3] from a function that promises a positive definite result
    with pytest.raises(ValueError, match="min_eig must be a positive number"):
        nearest_spd(np.array([[1.0, 2.0], [2.0, 1.0]]), min_eig=min_eig)


def _em_problem():
    b = VonMisesBasis(4)
    z = np.linspace(0.0, 0.5, 10)
    return [b(z), b(z + 0.3)], [np.ones(10), np.zeros(10)], np.zeros(4), np.eye(4)


@pytest.mark.parametrize("change, match", [
    ({"mean0": np.zeros(5)}, r"cov0 must have shape \(5, 5\)"),
    ({"cov0": np.eye(3)}, r"cov0 must have shape \(4, 4\)"),
    ({"obs_noise": 0.0}, "obs_noise must be a positive variance"),
    ({"obs_noise": -1.0}, "obs_noise must be a positive variance"),
    ({"tol": -1.0}, "tol must be a number >= 0"),
    ({"max_iter": 0}, "max_iter must be a positive integer"),
    ({"phis": [], "ys": []}, "phis and ys must be non-empty lists of the same length"),
    ({"ys": [np.ones(10)]}, "same length"),
    ({"ys": [np.ones(9), np.zeros(10)]}, r"segment 0: phis\[0\] must have shape \(T_i, 4\)"),
    ({"ys": [np.full(10, np.nan), np.zeros(10)]}, "segment 0: .* must be finite"),
])
def test_em_names_bad_input(change, match):
    # these crashed inside numpy (matmul core dimension, "8-th leading minor", broadcasting)
    phis, ys, mean0, cov0 = _em_problem()
    args = {"phis": phis, "ys": ys, "mean0": mean0, "cov0": cov0, "obs_noise": 1e-4, **change}
    with pytest.raises(ValueError, match=match):
        em_weight_distribution(**args)


def test_em_learns_rhythmic_distribution_from_partial_segments():
    # 150 segments, each a third to two thirds of a period starting at a random phase (so they
    # wrap past z = 1), with 1e-3 observation noise.  No segment alone covers the period,
    # EM has to combine them.  Reference: the sample statistics of the 150 true weight vectors
    # (so no sampling tolerance is needed, only EM's own error): mean within 0.01 (std ~0.1-0.2)
    # and std ratio within [0.95, 1.05] (measured 0.99-1.00).
    rng = np.random.default_rng(3)
    k = 6
    b = VonMisesBasis(k)
    mu = rng.normal(size=k)
    w = rng.multivariate_normal(mu, 0.05 * random_spd(rng, k, 0.3, 1.5), size=150)
    phis, ys = [], []
    for wi in w:
        z = rng.uniform(0, 1) + np.arange(rng.integers(20, 40)) / 60.0
        p = b(z)
        phis.append(p)
        ys.append(p @ wi + 1e-3 * rng.standard_normal(len(z)))
    m, c, ll = em_weight_distribution(phis, ys, np.zeros(k), np.eye(k), obs_noise=1e-6)
    assert np.all(np.diff(ll) >= -1e-8 * np.abs(ll[:-1])), "EM log-likelihood must not decrease"
    zz = np.linspace(0, 1, 50)
    p = b(zz)
    np.testing.assert_allclose(p @ m, p @ w.mean(0), atol=0.01)
    ratio = np.sqrt(np.einsum("tk,kl,tl->t", p, c, p) / np.einsum("tk,kl,tl->t", p, np.cov(w.T), p))
    assert np.all((ratio > 0.95) & (ratio < 1.05))


def test_em_and_fit_weights_refuse_what_they_would_misread():
    """A (T, d) segment passed the size check and was flattened time-major against DoF-major rows (a
    wrong mean); a negative jerk_weight, or a jerk matrix without a weight, was silently ignored."""
    z = np.linspace(0.0, 0.4, 30)
    phi = np.kron(np.eye(2), GaussianBasis(5)(z))          # DoF-major rows, as fit_periodic builds them
    seg = np.column_stack([np.sin(z), np.cos(z)])          # (30, 2)
    with pytest.raises(ValueError, match=r"segment 0: ys\[0\] must be a 1-D vector of T_i observations .* "
                                         r"got shape \(30, 2\)"):
        em_weight_distribution([phi], [seg], np.zeros(10), np.eye(10))
    mean, _, _ = em_weight_distribution([phi] * 2, [seg.T.reshape(-1)] * 2, np.zeros(10), np.eye(10))
    assert np.all(np.isfinite(mean))
    b = GaussianBasis(5)
    p1, jerk = b(z), b(z, 3)
    with pytest.raises(ValueError, match="jerk_weight must be a number >= 0, got -1"):
        fit_weights(p1, seg, jerk=jerk, jerk_weight=-1)
    with pytest.raises(ValueError, match="jerk is given but jerk_weight is 0"):
        fit_weights(p1, seg, jerk=jerk)


def test_the_jerk_penalty_is_in_time_units_so_a_slower_demonstration_fits_the_same_shape():
    """Eq. 2.12's Gamma is the third *time* derivative, phi'''(z) / T^3, so the penalty scales as T^-6:
    the same samples recorded at dt = 0.02 (T = 2 s) with jerk_weight * 2^6 fit exactly the weights of
    dt = 0.01 (T = 1 s).  With a 1 / T^2 scaling (a mutant no test saw: every jerk fit was 1 s long)
    they differ by 0.10 on weights of about 1."""
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 101)
    demos = np.array([np.sin(2 * np.pi * t * (1 + 0.1 * rng.normal())) + 0.01 * rng.normal(size=t.size)
                      for _ in range(5)])[..., None]
    one = ProMP.fit(demos, n_basis=20, regularization="jerk", jerk_weight=1e-8, dt=0.01)
    two = ProMP.fit(demos, n_basis=20, regularization="jerk", jerk_weight=1e-8 * 2 ** 6, dt=0.02)
    assert two.duration == 2 * one.duration == 2.0
    np.testing.assert_allclose(two.demo_weights, one.demo_weights, rtol=0, atol=1e-9)
    # and the penalty matters here: without it the fit differs
    ridge = ProMP.fit(demos, n_basis=20, dt=0.01)
    assert np.abs(ridge.demo_weights - one.demo_weights).max() > 1e-3
