"""Tests of promp_gym.core.promp: the multi-DoF ProMP (Eq. 2.8-2.10) and its operators --
conditioning (Eq. 2.20-2.22), context (Eq. 2.23), product (Eq. 2.24), blending (Eq. 2.25-2.26),
sampling and serialisation.

Reference values are computed independently in the tests (block basis matrix built by hand,
explicit matrix inverses instead of the package's Cholesky solves).  Tolerances:

* analytic comparisons: round-off of an inverse, ~cond * eps; the random SPD matrices used here
  have eigenvalues in [0.05, 1] (cond <= 20 in weight space, <= ~1e4 in state space), so rtol
  1e-8 to 1e-9 leaves margin and any formula slip (a missing transpose, a wrong block) is O(1);
* sampled statistics: in units of their standard error for the sample size used, 5 SE per entry
  (a correct implementation exceeds that on one of a few hundred entries with probability < 1e-3
  for a fresh seed; the seeds are fixed, so the tests are deterministic).
"""
import json

import numpy as np
import pytest

from promp_gym import ContextualProMP, ProMP, blend
from promp_gym.core import GaussianBasis, VonMisesBasis


def random_spd(rng, n, lo=0.05, hi=1.0):
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * rng.uniform(lo, hi, n)) @ q.T


def make_promp(seed=0, n_dof=2, n_basis=8, duration=1.0, basis=None):
    """A ProMP with a dense (DoF-coupling) weight covariance."""
    rng = np.random.default_rng(seed)
    basis = basis or GaussianBasis(n_basis)
    dim = n_dof * basis.n_basis
    return ProMP(basis, n_dof, rng.uniform(-1, 1, dim), random_spd(rng, dim), duration)


def psi_by_hand(p, z, speed=1.0):
    """Eq. 2.8 basis matrix (2d, d*K) at scalar phase z: q rows of all DoFs, then qdot rows."""
    k, d = p.n_basis, p.n_dof
    phi = p.basis(z)
    dphi = p.basis(z, 1) * speed / p.duration         # Eq. 2.5
    out = np.zeros((2 * d, d * k))
    for j in range(d):
        out[j, j * k:(j + 1) * k] = phi
        out[d + j, j * k:(j + 1) * k] = dphi
    return out


def posterior_eq_2_22(p, h, y, c):
    """Eq. 2.21-2.22 with an explicit inverse: (mu_new, Sigma_new)."""
    s = p.weight_cov
    gain = s @ h.T @ np.linalg.inv(c + h @ s @ h.T)
    return p.weight_mean + gain @ (y - h @ p.weight_mean), s - gain @ h @ s


# ------------------------------------------------------------------ Eq. 2.8-2.10
def test_basis_matrix_layout_and_state_distribution():
    p = make_promp(n_dof=3, n_basis=7, duration=2.0)
    z = np.array([0.0, 0.3, 0.75, 1.0])
    psi = p.basis_matrix(z)
    assert psi.shape == (4, 6, 21)
    for i, zi in enumerate(z):
        np.testing.assert_allclose(psi[i], psi_by_hand(p, zi), rtol=1e-13, atol=1e-14)
    mean, cov = p.state_distribution(z)
    assert mean.shape == (4, 6) and cov.shape == (4, 6, 6)
    for i, zi in enumerate(z):
        h = psi_by_hand(p, zi)
        np.testing.assert_allclose(mean[i], h @ p.weight_mean, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(cov[i], h @ p.weight_cov @ h.T, rtol=1e-12, atol=1e-13)
    # position rows alone
    np.testing.assert_allclose(p.position_basis(z), psi[:, :3], rtol=0, atol=0)


def test_temporal_modulation_scales_velocity_only():
    # Eq. 2.5: zdot = speed / T multiplies the velocity rows, positions depend on z alone
    p = make_promp(duration=2.0)
    z = np.linspace(0, 1, 11)
    m1, _ = p.state_distribution(z)
    m2, c2 = p.state_distribution(z, speed=3.0)
    np.testing.assert_allclose(m2[:, :2], m1[:, :2], rtol=1e-14)
    np.testing.assert_allclose(m2[:, 2:], 3.0 * m1[:, 2:], rtol=1e-12)
    np.testing.assert_allclose(p.basis_matrix(z)[:, 2, :8], p.basis(z, 1) / 2.0, rtol=1e-13)
    # velocity rows of the derivative matrix are the velocity rows of Psi, then accelerations
    dpsi = p.basis_derivative_matrix(z, speed=3.0)
    np.testing.assert_allclose(dpsi[:, :2], p.basis_matrix(z, speed=3.0)[:, 2:], rtol=1e-13)
    np.testing.assert_allclose(dpsi[:, 2, :8], p.basis(z, 2) * (3.0 / 2.0) ** 2, rtol=1e-13)


def test_finite_difference_velocity_rows():
    # velocity="forward"/"backward" use (phi(z +- zdot dt) - phi(z)) / dt, the plant's difference
    p = make_promp(duration=1.0)
    z = np.array([0.2, 0.5])
    dt = 0.01
    fwd = p.basis_matrix(z, dt=dt, velocity="forward")[:, 2, :8]
    bwd = p.basis_matrix(z, dt=dt, velocity="backward")[:, 2, :8]
    np.testing.assert_allclose(fwd, (p.basis(z + dt) - p.basis(z)) / dt, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bwd, (p.basis(z) - p.basis(z - dt)) / dt, rtol=1e-12, atol=1e-12)
    # both approach the analytic derivative at O(dt): |phi''| * dt / 2 ~ 30 * 0.005
    np.testing.assert_allclose(fwd, p.basis_matrix(z)[:, 2, :8], atol=0.3)
    # the step in phase is zdot dt, not dt: at duration 2 s and speed 1.5, zdot = 0.75 (a mutation test
    # found that duration 1, speed 1 cannot tell them apart)
    slow = make_promp(duration=2.0)
    zd = 1.5 / 2.0
    fwd = slow.basis_matrix(z, speed=1.5, dt=dt, velocity="forward")[:, 2, :8]
    bwd = slow.basis_matrix(z, speed=1.5, dt=dt, velocity="backward")[:, 2, :8]
    np.testing.assert_allclose(fwd, (slow.basis(z + zd * dt) - slow.basis(z)) / dt, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bwd, (slow.basis(z) - slow.basis(z - zd * dt)) / dt, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="dt must be a positive step"):
        p.basis_matrix(z, velocity="forward")
    with pytest.raises(ValueError, match="velocity must be one of"):
        p.basis_matrix(z, velocity="central")


@pytest.mark.parametrize("z", [1.2, -0.1, [0.5, 1.01]])
def test_phase_outside_domain_is_rejected(z):
    p = make_promp()
    with pytest.raises(ValueError, match=r"z must lie in the basis' domain \[0, 1\]"):
        p.state_distribution(z)
    with pytest.raises(ValueError, match=r"z must lie in the basis' domain"):
        p.condition(np.max(z), q=[0.0, 0.0])


def test_periodic_promp_accepts_phases_beyond_one():
    p = make_promp(basis=VonMisesBasis(6))
    m0, c0 = p.state_distribution([0.3])
    m1, c1 = p.state_distribution([2.3])
    np.testing.assert_allclose(m1, m0, atol=1e-10)
    np.testing.assert_allclose(c1, c0, atol=1e-10)


@pytest.mark.parametrize("kwargs, err, match", [
    ({"basis": "gaussian"}, TypeError, "basis must be"),
    ({"n_dof": 0}, ValueError, "n_dof"),
    ({"weight_mean": np.zeros(5)}, ValueError, r"weight_mean must have shape \(16,\)"),
    ({"weight_cov": np.eye(15)}, ValueError, r"weight_cov must have shape \(16, 16\)"),
    ({"weight_mean": np.full(16, np.nan)}, ValueError, "finite"),
    ({"duration": -1.0}, ValueError, "duration"),
    ({"duration": "1"}, ValueError, "duration"),
    ({"weight_cov": -0.1 * np.eye(16)}, ValueError, r"weight_cov must be symmetric positive semi-definite, got "
                                                    r"smallest eigenvalue -0.1"),
    ({"weight_cov": np.eye(16) + np.triu(np.ones((16, 16)), 1)}, ValueError, "non-symmetric"),
])
def test_constructor_validates(kwargs, err, match):
    args = {"basis": GaussianBasis(8), "n_dof": 2, "weight_mean": np.zeros(16), "weight_cov": np.eye(16),
            "duration": 1.0, **kwargs}
    with pytest.raises(err, match=match):
        ProMP(**args)


# ------------------------------------------------------------------ conditioning
def _check_conditioned(p, new, z, rows, y, c):
    """Eq. 2.22 in weight space, the via-point in state space, variance <= requested."""
    h = psi_by_hand(p, z)[rows]
    mu_ref, cov_ref = posterior_eq_2_22(p, h, y, c)
    # analytic: explicit inverse vs Cholesky solve; cond(Sigma_w) <= 20 and cond(S + C) <= ~3 here,
    # so both agree to ~1e-15 -- rtol 1e-8 on O(1) entries is a wide margin
    np.testing.assert_allclose(new.weight_mean, mu_ref, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(new.weight_cov, cov_ref, rtol=1e-8, atol=1e-9)
    mean, cov = new.state_distribution([z])
    m_obs, s_obs = mean[0, rows], cov[0][np.ix_(rows, rows)]
    prior_m, prior_s = (psi_by_hand(p, z) @ p.weight_mean)[rows], h @ p.weight_cov @ h.T
    # the mean passes through the via-point: the exact residual is C (S + C)^-1 (y* - m), so
    # its size is at most ||C|| ||(S + C)^-1|| ||y* - m|| (+ round-off)
    bound = np.linalg.norm(c, 2) * np.linalg.norm(np.linalg.inv(prior_s + c), 2) * np.linalg.norm(y - prior_m)
    assert np.linalg.norm(m_obs - y) <= bound * (1 + 1e-6) + 1e-10
    # the variance there is at most the requested one, and equals (S^-1 + C^-1)^-1.  It is an O(C)
    # difference of O(S) numbers: relative round-off ~ eps * S / C = 3e-8 for C = 1e-8 -> rtol 1e-6
    assert np.all(np.diag(s_obs) <= np.diag(c) * (1 + 1e-6) + 1e-14)
    post = np.linalg.inv(np.linalg.inv(prior_s) + np.linalg.inv(c))
    np.testing.assert_allclose(s_obs, post, rtol=1e-6, atol=1e-6 * np.abs(post).max())
    return m_obs, s_obs


def test_condition_on_positions_of_all_dofs():
    p = make_promp(seed=1)
    y, c = np.array([1.0, -0.5]), 1e-6 * np.eye(2)
    new = p.condition(0.4, q=y, cov=1e-6)
    m_obs, _ = _check_conditioned(p, new, 0.4, [0, 1], y, c)
    # with cov = 1e-6 and prior variances >= ~1e-2 the residual is <= ~1e-4 * |y* - m|
    np.testing.assert_allclose(m_obs, y, atol=1e-3)
    # the original is unchanged
    np.testing.assert_array_equal(make_promp(seed=1).weight_mean, p.weight_mean)


def test_condition_on_velocities():
    p = make_promp(seed=2)
    y = np.array([0.7, -1.2])
    new = p.condition(0.7, qd=y, cov=1e-8)
    m_obs, _ = _check_conditioned(p, new, 0.7, [2, 3], y, 1e-8 * np.eye(2))
    np.testing.assert_allclose(m_obs, y, atol=1e-4)


def test_condition_on_subset_of_dofs_infers_the_others():
    # condition DoF 1 of 3: the other DoFs follow the Gaussian conditional m_u + S_uo (S_oo+C)^-1 (y - m_o)
    p = make_promp(seed=3, n_dof=3)
    z, y, c = 0.55, np.array([0.8]), np.array([[1e-6]])
    new = p.condition(z, q=y, dofs=[1], cov=1e-6)
    _check_conditioned(p, new, z, [1], y, c)
    psi = psi_by_hand(p, z)
    m, s = psi @ p.weight_mean, psi @ p.weight_cov @ psi.T
    o, u = [1], [0, 2, 3, 4, 5]
    expect = m[u] + s[np.ix_(u, o)] @ np.linalg.solve(s[np.ix_(o, o)] + c, y - m[o])
    mean, _ = new.state_distribution([z])
    np.testing.assert_allclose(mean[0, u], expect, rtol=1e-8, atol=1e-9)
    # it really moved them (the weight covariance couples the DoFs)
    assert np.abs(mean[0, u] - m[u]).max() > 1e-2


def test_condition_on_positions_and_velocities_with_full_covariance():
    p = make_promp(seed=4, n_dof=3)
    c = np.array([[2e-4, 5e-5, 0.0, 1e-5],
                  [5e-5, 1e-4, 0.0, 0.0],
                  [0.0, 0.0, 3e-4, 0.0],
                  [1e-5, 0.0, 0.0, 1e-4]])     # order: q of dofs (2, 0), then qdot of dofs (2, 0)
    y = np.array([0.3, -0.4, 1.5, 0.0])
    new = p.condition(0.25, q=y[:2], qd=y[2:], dofs=[2, 0], cov=c)
    _check_conditioned(p, new, 0.25, [2, 0, 5, 3], y, c)
    # variances given as a vector
    v = np.array([1e-4, 2e-4, 3e-4, 4e-4])
    new = p.condition(0.25, q=y[:2], qd=y[2:], dofs=[2, 0], cov=v)
    _check_conditioned(p, new, 0.25, [2, 0, 5, 3], y, np.diag(v))


def test_condition_with_loose_accuracy_stays_below_both_variances():
    # a requested variance larger than the prior's: the posterior is below both (Eq. 2.22)
    p = make_promp(seed=5, n_dof=1)
    _, prior = p.state_distribution([0.5])
    c = 10 * prior[0, 0, 0]
    new = p.condition(0.5, q=[2.0], cov=c)
    _check_conditioned(p, new, 0.5, [0], np.array([2.0]), np.array([[c]]))
    _, post = new.state_distribution([0.5])
    assert post[0, 0, 0] < prior[0, 0, 0]


def test_condition_twice_meets_both_via_points():
    p = make_promp(seed=6, n_dof=2)
    new = p.condition(0.4, q=[1.0, 0.0], cov=1e-8).condition(0.7, q=[-0.5, 0.5], cov=1e-8)
    mean, cov = new.state_distribution([0.4, 0.7])
    # cov 1e-8 vs prior variances >= ~1e-2: residual <= ~1e-6 * |y* - m| per via-point
    np.testing.assert_allclose(mean[:, :2], [[1.0, 0.0], [-0.5, 0.5]], atol=1e-5)
    assert np.all(np.diagonal(cov[:, :2, :2], axis1=1, axis2=2) <= 1e-8 * (1 + 1e-6))


def test_condition_with_plant_consistent_velocity_rows():
    p = make_promp(seed=7, n_dof=1)
    new = p.condition(0.5, qd=[0.9], cov=1e-8, dt=0.01, velocity="forward")
    mean, _ = new.state_distribution([0.5], dt=0.01, velocity="forward")
    np.testing.assert_allclose(mean[0, 1], 0.9, atol=1e-5)


@pytest.mark.parametrize("kwargs, match", [
    ({"q": [1.0, 0.0], "cov": np.array([[1.0, 2.0], [2.0, 1.0]])}, r"cov must be symmetric positive definite"),
    ({"q": [1.0, 0.0], "cov": -1e-6}, r"cov must be .*(positive definite|SPD)"),
    ({"q": [1.0, 0.0], "cov": 0.0}, r"cov must be a positive variance \(SPD\), got 0.0"),
    ({"q": [1.0, 0.0], "cov": [1e-6, 0.0]}, r"cov must be .*(positive definite|SPD)"),
    ({"q": [1.0, 0.0], "cov": np.nan}, r"cov must be"),
    ({"q": [1.0, 0.0], "cov": np.array([[1.0, 0.5], [0.0, 1.0]])}, r"cov must be symmetric"),
    ({"q": [1.0, 0.0], "cov": np.eye(3)}, r"cov must be \(2, 2\)"),
    ({"q": [1.0, 0.0], "cov": [1.0, 1.0, 1.0]}, r"cov as variances must have shape \(2,\)"),
    ({"q": [1.0]}, r"q must have one value per conditioned DoF \(2\)"),
    ({"qd": [1.0, np.nan]}, r"qd must be finite"),
    ({"q": [1.0], "dofs": [2]}, r"dofs must be integer indices in \[0, 2\)"),
    ({"q": [1.0], "dofs": [0.5]}, r"dofs must be integer indices"),
    ({"q": [1.0, 0.0], "dofs": [0, 0]}, r"dofs must not repeat a DoF"),
    ({}, r"q and/or qd"),
    # cast before: cov=True was a variance of 1, a (1, 2, 1) target was flattened
    ({"q": [1.0, 0.0], "cov": True}, r"cov must be a variance, variances or an SPD matrix of real numbers"),
    ({"q": [[[1.0], [0.0]]]}, r"q must be a real number or a vector of one value per conditioned DoF \(2\)"),
    ({"qd": [True, False]}, r"qd must be a real number or a vector"),
])
def test_condition_rejects_bad_input(kwargs, match):
    """Eq. 2.21-2.22 need Sigma_y* SPD: a zero variance, scalar or per entry, is refused as a negative one is
    (with cov = 0 the posterior covariance would be singular, which the controllers cannot invert)."""
    p = make_promp(seed=8)
    with pytest.raises(ValueError, match=match):
        p.condition(0.5, **kwargs)


def test_condition_refuses_a_phase_that_is_not_a_number():
    """``z=True`` conditioned at phase 1 and ``z="0.5"`` at 0.5; a one-element array still works."""
    p = make_promp(seed=8)
    for z in (True, "0.5"):
        with pytest.raises(ValueError, match=r"z must be a phase \(a real number\), got"):
            p.condition(z, q=[1.0, 0.0])
    np.testing.assert_allclose(p.condition(np.array([0.5]), q=[1.0, 0.0]).weight_mean,
                               p.condition(0.5, q=[1.0, 0.0]).weight_mean)
    # one DoF: a scalar target is that DoF's value
    one = make_promp(seed=8, n_dof=1)
    np.testing.assert_allclose(one.condition(0.5, q=0.3).weight_mean, one.condition(0.5, q=[0.3]).weight_mean)


def test_a_weight_mean_of_another_shape_is_refused_not_flattened():
    """A (K, d) array has d*K entries, and flattening it row by row put DoF 0's weights into both DoFs
    (mean at z=0 was [0.43, 0.57] for weights 0 and 1): only the documented (d*K,) vector is taken."""
    basis = GaussianBasis(5)
    w = np.vstack([np.zeros(5), np.ones(5)])              # (d, K): DoF 0 at 0, DoF 1 at 1
    for bad in (w.T, w, w.reshape(10, 1)):
        with pytest.raises(ValueError, match=r"weight_mean must have shape \(10,\) for 2 DoFs x 5 basis functions, "
                                             rf"got \({bad.shape[0]}, {bad.shape[1]}\)"):
            ProMP(basis, 2, bad, np.eye(10) * 1e-6)
    mean, _ = ProMP(basis, 2, w.reshape(-1), np.eye(10) * 1e-6).state_distribution(np.array([0.0]))
    np.testing.assert_allclose(mean[0, :2], [0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("change, match", [
    ({"n_dof": 1.9}, r"n_dof must be a positive integer, got 1.9"),
    ({"duration": True}, r"duration must be a positive number of seconds, got True"),
    ({"duration": "2.5"}, r"duration must be a positive number of seconds, got '2.5'"),
    ({"basis": {"kind": "gaussian", "n_basis": 10.7, "width": 0.01}}, r"n_basis must be an integer >= 2, got 10.7"),
    ({"basis": {"kind": "gaussian", "n_basis": 8}}, r"basis config .* is missing width"),
])
def test_from_dict_checks_its_fields_as_the_constructor_does(change, match):
    """``int()``/``float()`` in from_dict took n_dof=1.9 as 1, n_basis=10.7 as 10 and duration=True as 1 s."""
    d = make_promp(seed=3).to_dict()
    with pytest.raises(ValueError, match=match):
        ProMP.from_dict({**d, **change})


def test_fit_refuses_a_dt_other_than_the_demonstrations_own():
    """``ProMP.fit(demos, dt=0.02)`` on ViaPoint-v0's 0.01-s demonstrations made a 2-s primitive that
    succeeded in 0 % of the 1-s task's episodes (100 % without dt), silently; ModelFreeProMP.fit refused."""
    import promp_gym

    demos = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=5, seed=0)
    with pytest.raises(ValueError, match=r"dt=0.02: the demonstrations were recorded every 0.01 s; leave dt out"):
        ProMP.fit(demos, n_basis=10, dt=0.02)
    assert ProMP.fit(demos, n_basis=10, dt=0.01).duration == ProMP.fit(demos, n_basis=10).duration == 1.0


def test_condition_on_several_phases_at_once_says_to_chain():
    p = make_promp(seed=8)
    with pytest.raises(ValueError, match=r"z must be one phase .* got shape \(2,\).*chain"):
        p.condition([0.2, 0.5], q=[[1.0, 0.0], [0.5, 0.0]])


# ------------------------------------------------------------------ product (Eq. 2.24)
def _product_by_hand(promps, acts):
    prec = sum(a * np.linalg.inv(p.weight_cov) for p, a in zip(promps, acts))
    cov = np.linalg.inv(prec)
    mean = cov @ sum(a * np.linalg.inv(p.weight_cov) @ p.weight_mean for p, a in zip(promps, acts))
    return mean, cov


@pytest.mark.parametrize("acts", [(1.0, 1.0), (0.3, 0.9), (1.0, 0.25, 0.5)])
def test_product_equals_analytic_gaussian_product(acts):
    ps = [make_promp(seed=10 + i) for i in range(len(acts))]
    new = ProMP.product(ps, activations=acts)
    mean, cov = _product_by_hand(ps, acts)
    # weight covariances have cond <= 20, so explicit inverses are accurate to ~1e-14
    np.testing.assert_allclose(new.weight_mean, mean, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(new.weight_cov, cov, rtol=1e-9, atol=1e-10)
    assert new.basis == ps[0].basis and new.n_dof == ps[0].n_dof


def test_product_default_activations_are_one():
    ps = [make_promp(seed=20), make_promp(seed=21)]
    a = ProMP.product(ps)
    b = ProMP.product(ps, activations=(1, 1))
    np.testing.assert_allclose(a.weight_cov, b.weight_cov, rtol=1e-14)


def test_activations_scale_the_precision():
    # analytic: two Cholesky inversions of a cond <= 20 matrix, ~1e-14 relative; rtol 1e-10
    p = make_promp(seed=22)
    half = ProMP.product([p], activations=[0.5])
    np.testing.assert_allclose(half.weight_cov, 2 * p.weight_cov, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(half.weight_mean, p.weight_mean, rtol=1e-10, atol=1e-12)
    # the same primitive twice: precision doubles, the mean stays
    twice = ProMP.product([p, p])
    np.testing.assert_allclose(twice.weight_cov, p.weight_cov / 2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(twice.weight_mean, p.weight_mean, rtol=1e-10, atol=1e-12)
    # a zero activation drops the primitive
    q = make_promp(seed=23)
    only_p = ProMP.product([p, q], activations=(1.0, 0.0))
    np.testing.assert_allclose(only_p.weight_cov, p.weight_cov, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(only_p.weight_mean, p.weight_mean, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("promps, acts, err, match", [
    ("p12", (1.0, 2.0), ValueError, "activations must lie in"),
    ("p12", (0.0, 0.0), ValueError, "activations must lie in"),
    ("p12", (1.0,), ValueError, r"activations must have one value per primitive \(2\)"),
    ("p12", (np.nan, 1.0), ValueError, "activations must lie in"),
    # a denormal activation overflowed Sigma / a: scipy's "array must not contain infs or NaNs"
    ("p12", (1.0, 1e-310), ValueError, r"activation 1e-310 of primitive 1 is too small"),
    # functions (DESIGN's "activations=(a1, a2)" read as time-varying): float() of a function
    ("p12", (np.sin, np.cos), ValueError, r"activations must be numbers in \[0, 1\].*time-varying activations are "
                                           r"promp_gym.blend's"),
    ("other_basis", None, ValueError, "primitive 1 has a different basis"),
    ("not_promp", None, TypeError, "promps must be"),
    ("empty", None, TypeError, "promps must be"),
])
def test_product_rejects_bad_input(promps, acts, err, match):
    p1, p2 = make_promp(seed=30), make_promp(seed=31)
    lists = {"p12": [p1, p2], "other_basis": [p1, make_promp(seed=32, n_basis=9)],
             "not_promp": [p1, "p2"], "empty": []}
    with pytest.raises(err, match=match):
        ProMP.product(lists[promps], activations=acts)


def test_product_of_a_tightly_conditioned_promp_with_itself_is_itself():
    """Conditioned on five via-points with accuracy 1e-12, Sigma_w has a condition number of about
    1e13: the product with explicit inverses shifted the mean by 0.97 standard deviations here (0.43
    on the ViaPoint task's ProMP, where this was found); the pairwise form keeps p * p = N(mu, Sigma / 2)."""
    p = make_promp(seed=40, n_dof=1, n_basis=12)
    for z in (0.0, 0.25, 0.5, 0.75, 1.0):
        p = p.condition(z, q=[0.1], qd=[0.0], cov=1e-12)
    ev = np.linalg.eigvalsh(p.weight_cov)
    assert ev.max() / max(ev.min(), 1e-300) > 1e8
    twice = ProMP.product([p, p])
    z = np.linspace(0, 1, 51)
    m, c = p.state_distribution(z)
    m2, c2 = twice.state_distribution(z)
    sd = np.sqrt(np.einsum("tii->ti", c))[:, 0]
    assert np.max(np.abs(m2 - m)[:, 0] / sd) < 1e-6
    np.testing.assert_allclose(twice.weight_cov, p.weight_cov / 2, atol=1e-12 * np.abs(p.weight_cov).max())


@pytest.mark.parametrize("call, match", [
    (lambda p: p.sample_weights(-1), "n must be a non-negative integer"),
    (lambda p: p.sample_weights(2.5), "n must be a non-negative integer"),
    (lambda p: p.sample_weights("3"), "n must be a non-negative integer"),
    (lambda p: p.state_distribution(np.zeros((3, 2))), r"z must be a scalar phase or a 1-D array"),
    (lambda p: p.state_distribution([0.5], speed="1"), "speed must be a positive number"),
    (lambda p: p.state_distribution([0.5], dt="0.01", velocity="forward"), "dt must be a positive step"),
])
def test_numbers_of_the_core_api_are_checked(call, match):
    with pytest.raises(ValueError, match=match):
        call(make_promp(seed=41))


# ------------------------------------------------------------------ blending (Eq. 2.25-2.26)
def _constant(acts):
    return lambda z: np.tile(np.asarray(acts, float), (len(np.atleast_1d(z)), 1))


def test_blend_with_activations_one_zero_returns_first_primitive_exactly():
    p1, p2 = make_promp(seed=40), make_promp(seed=41)
    z = np.linspace(0, 1, 21)
    b = blend([p1, p2], _constant((1.0, 0.0)))
    m, c = b.state_distribution(z)
    m1, c1 = p1.state_distribution(z)
    np.testing.assert_array_equal(m, m1)
    np.testing.assert_array_equal(c, c1)
    # also the pair moments the controller uses
    jm, jc = b.joint_moments(z[:-1], z[1:])
    jm1, jc1 = p1.joint_moments(z[:-1], z[1:])
    np.testing.assert_array_equal(jm, jm1)
    np.testing.assert_array_equal(jc, jc1)
    # (0, 1) gives the second one
    m, c = blend([p1, p2], _constant((0.0, 1.0))).state_distribution(z)
    np.testing.assert_array_equal(c, p2.state_distribution(z)[1])


def _eq_2_26(moments, acts):
    prec = sum(np.linalg.inv(c / a) for (_, c), a in zip(moments, acts) if a > 0)
    cov = np.linalg.inv(prec)
    mean = cov @ sum(np.linalg.inv(c / a) @ m for (m, c), a in zip(moments, acts) if a > 0)
    return mean, cov


def test_blend_half_half_matches_eq_2_26():
    p1, p2 = make_promp(seed=42), make_promp(seed=43)
    z = np.linspace(0, 1, 11)
    m, c = blend([p1, p2], _constant((0.5, 0.5))).state_distribution(z)
    s1, s2 = p1.state_distribution(z), p2.state_distribution(z)
    for t in range(len(z)):
        mean, cov = _eq_2_26([(s1[0][t], s1[1][t]), (s2[0][t], s2[1][t])], (0.5, 0.5))
        # the package adds jitter 1e-9 I before inverting; the state covariances here have
        # eigenvalues >= ~1e-3, so that changes the result by <= ~1e-6 relative
        np.testing.assert_allclose(m[t], mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(c[t], cov, rtol=1e-5, atol=1e-6 * np.abs(cov).max())
    # with equal activations (0.5, 0.5) the product has the covariance of the (1, 1) product
    # times 2 -- a check that the activations enter as Sigma / alpha
    _, c11 = blend([p1, p2], _constant((1.0, 1.0))).state_distribution(z)
    np.testing.assert_allclose(c, 2 * c11, rtol=1e-8, atol=1e-12)


def test_blend_of_a_primitive_alone_at_half_activation_is_eq_2_26_without_a_jump():
    """One active primitive with activation a: Eq. 2.26 gives Sigma / a (as ProMP.product does); the
    covariance must not jump by 1/a when a second activation falls from 1e-9 to exactly 0."""
    p1, p2 = make_promp(seed=46), make_promp(seed=47)
    z = np.linspace(0, 1, 11)
    m1, c1 = p1.state_distribution(z)
    m, c = blend([p1], _constant((0.5,))).state_distribution(z)
    np.testing.assert_array_equal(m, m1)
    np.testing.assert_allclose(c, 2 * c1, rtol=1e-14)
    _, c_tiny = blend([p1, p2], _constant((0.5, 1e-9))).state_distribution(z)
    _, c_zero = blend([p1, p2], _constant((0.5, 0.0))).state_distribution(z)
    np.testing.assert_allclose(c_zero, c_tiny, rtol=1e-5, atol=1e-6 * np.abs(c_tiny).max())
    np.testing.assert_allclose(c_zero, ProMP.product([p1], activations=(0.5,)).state_distribution(z)[1],
                               rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("step", [0.01, 0.05])
def test_blend_pair_moments_have_the_eq_2_26_marginals_at_both_phases(step):
    """The controller's pair distribution of a blend (activations (1 - z, z)) has Eq. 2.26 at ``z`` and at
    ``z + step`` as its marginals, so consecutive pairs agree on the state they share, and it is a
    covariance.  The product of the primitives' pair distributions, used before, missed Eq. 2.26's means
    here by up to 0.18 (step 0.01) and 0.24 (step 0.05) standard deviations."""
    p1, p2 = make_promp(seed=48), make_promp(seed=49)
    acts = lambda z: np.stack([1 - np.asarray(z), np.asarray(z)], axis=1)  # noqa: E731
    b = blend([p1, p2], acts)
    z = np.arange(0.0, 1.0 - step / 2, step)
    z_next = z + step
    n = 2 * p1.n_dof
    jm, jc = b.joint_moments(z, z_next)
    for sl, phases in ((slice(0, n), z), (slice(n, 2 * n), z_next)):
        m, c = b.state_distribution(phases)
        np.testing.assert_allclose(jm[:, sl], m, rtol=0, atol=1e-10)
        np.testing.assert_allclose(jc[:, sl, sl], c, rtol=0, atol=1e-10 * np.abs(c).max())
    for t in range(len(z)):
        vals = np.linalg.eigvalsh(jc[t])
        assert vals.min() >= -1e-10 * vals.max()
    # the cross-covariance keeps the primitives' coupling of consecutive states (not independent)
    assert np.abs(jc[:, :n, n:]).max() > 0.1 * np.abs(jc[:, :n, :n]).max()
    # ... and it is the one the docstring defines: whitened, it is K = S11^-1/2 S12 S22^-1/2 of the
    # product of the pair distributions (a mutation test: K transposed passed every check above)
    from promp_gym.core.promp import _psd_root

    _, s = b._combine([p.joint_moments(z, z_next) for p in (p1, p2)], acts(z))
    k = _psd_root(s[:, :n, :n], inverse=True) @ s[:, :n, n:] @ _psd_root(s[:, n:, n:], inverse=True)
    whitened = _psd_root(jc[:, :n, :n], inverse=True) @ jc[:, :n, n:] @ _psd_root(jc[:, n:, n:], inverse=True)
    np.testing.assert_allclose(whitened, k, rtol=0, atol=1e-8)


def test_blend_time_varying_activations():
    p1, p2 = make_promp(seed=44), make_promp(seed=45)
    z = np.linspace(0, 1, 9)
    acts = lambda z: np.stack([1 - np.asarray(z), np.asarray(z)], axis=1)  # noqa: E731
    m, c = blend([p1, p2], acts).state_distribution(z)
    s1, s2 = p1.state_distribution(z), p2.state_distribution(z)
    np.testing.assert_array_equal(m[0], s1[0][0])       # z = 0: only the first is active
    np.testing.assert_array_equal(m[-1], s2[0][-1])     # z = 1: only the second
    for t in range(1, len(z) - 1):
        mean, cov = _eq_2_26([(s1[0][t], s1[1][t]), (s2[0][t], s2[1][t])], acts(z[t:t + 1])[0])
        np.testing.assert_allclose(m[t], mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(c[t], cov, rtol=1e-5, atol=1e-6 * np.abs(cov).max())


@pytest.mark.parametrize("acts, err, match", [
    ((1.0, 0.0), TypeError, "activations must be a callable"),
    ("shape", ValueError, r"activations\(z\) must return shape"),
    ("negative", ValueError, "activations must lie in"),
])
def test_blend_rejects_bad_activations(acts, err, match):
    p1, p2 = make_promp(seed=46), make_promp(seed=47)
    fns = {"shape": _constant((1.0, 0.0, 0.0)), "negative": _constant((-0.5, 1.0))}
    with pytest.raises(err, match=match):
        blend([p1, p2], fns.get(acts, acts)).state_distribution(np.linspace(0, 1, 3))


@pytest.mark.parametrize("jitter", [np.nan, -1.0, "a", np.inf])
def test_blend_rejects_a_bad_jitter(jitter):
    with pytest.raises(ValueError, match="jitter must be a finite number >= 0"):
        blend([make_promp(seed=46), make_promp(seed=47)], _constant((0.5, 0.5)), jitter=jitter)


# ------------------------------------------------------------------ sampling
def test_sampled_trajectories_match_state_distribution():
    # 20000 trajectories; per-entry standard errors: SE(mean) = sqrt(S_ii / N) and, for Gaussian
    # samples, SE(cov_ij) = sqrt((S_ii S_jj + S_ij^2) / N); 5 SE on 84 means and 210 covariances.
    p = make_promp(seed=50, n_dof=2)
    z = np.linspace(0, 1, 21)
    n = 20000
    y = p.sample_trajectories(z, n, rng=123)
    assert y.shape == (n, 21, 4)
    mean, cov = p.state_distribution(z)
    se = np.sqrt(np.diagonal(cov, axis1=1, axis2=2) / n)
    assert np.max(np.abs(y.mean(0) - mean) / se) < 5.0
    d = y - y.mean(0)
    emp = np.einsum("nti,ntj->tij", d, d) / (n - 1)
    var = np.diagonal(cov, axis1=1, axis2=2)
    se_c = np.sqrt((var[:, :, None] * var[:, None, :] + cov ** 2) / n)
    assert np.max(np.abs(emp - cov) / se_c) < 5.0
    # and the test would notice a 10% error in the spread
    assert np.max(np.abs(1.1 * emp - cov) / se_c) > 5.0


def test_sample_weights_statistics_and_seed():
    p = make_promp(seed=51, n_dof=1)
    n = 20000
    w = p.sample_weights(n, rng=7)
    assert w.shape == (n, 8)
    se = np.sqrt(np.diag(p.weight_cov) / n)
    assert np.max(np.abs(w.mean(0) - p.weight_mean) / se) < 5.0
    dg = np.diag(p.weight_cov)
    se_c = np.sqrt((np.outer(dg, dg) + p.weight_cov ** 2) / n)
    assert np.max(np.abs(np.cov(w, rowvar=False) - p.weight_cov) / se_c) < 5.0
    # same seed, same numbers; another seed, others
    np.testing.assert_array_equal(p.sample_weights(5, rng=7), w[:5])
    assert not np.allclose(p.sample_weights(5, rng=8), w[:5])
    z = np.linspace(0, 1, 5)
    np.testing.assert_array_equal(p.sample_trajectories(z, 3, rng=1), p.sample_trajectories(z, 3, rng=1))


def test_sampling_a_tightly_conditioned_promp_keeps_its_tiny_spread():
    # conditioned on q = 1 at z = 0.5 with variance 1e-14 (std 1e-7): the weights were lifted onto
    # the SPD cone (floor 1e-12 of the largest eigenvalue) before sampling, and the samples spread
    # 8.8e-7 there.  20000 samples: the sample std has a relative standard error of 0.5 %; 5 % is 10 SE.
    p = make_promp(seed=52, n_dof=1).condition(0.5, q=[1.0], cov=1e-14)
    mean, cov = p.state_distribution(np.array([0.5]))
    q = p.sample_trajectories(np.array([0.5]), 20000, rng=1)[:, 0, 0]
    assert np.sqrt(cov[0, 0, 0]) < 1.1e-7
    assert q.std() == pytest.approx(np.sqrt(cov[0, 0, 0]), rel=0.05)
    # a singular covariance (rank 1, norm 19) is sampled inside its span to round-off: the samples
    # leave it by 1.9e-7 at most (the Cholesky's sqrt(eps)-sized pivots); lifted by the floor they
    # left it by 1.7e-5
    v = np.linspace(1.0, 2.0, 8)
    r = ProMP(GaussianBasis(8), 1, np.zeros(8), np.outer(v, v), 1.0)
    w = r.sample_weights(1000, rng=2)
    assert np.abs(w - np.outer(w @ v / (v @ v), v)).max() < 1e-6
    assert np.std(w @ v / np.linalg.norm(v)) == pytest.approx(np.linalg.norm(v), rel=0.1)


@pytest.mark.parametrize("rng", [1.5, "1", -1])
def test_sampling_names_a_bad_seed(rng):
    with pytest.raises(ValueError, match="rng must be a non-negative integer or None"):
        make_promp().sample_weights(2, rng=rng)


# ------------------------------------------------------------------ context (Eq. 2.23)
def _contextual_data(rng, n, noise):
    k, d = 6, 2
    basis = GaussianBasis(k)
    o_true = rng.uniform(-1, 1, (d * k, 2))
    off_true = rng.uniform(-1, 1, d * k)
    s = rng.uniform(-1, 1, (n, 2))
    res_cov = noise * random_spd(rng, d * k, 0.2, 1.0)
    w = s @ o_true.T + off_true
    if noise > 0:
        w = w + rng.multivariate_normal(np.zeros(d * k), res_cov, size=n)
    phi = basis(np.linspace(0, 1, 60))
    demos = np.einsum("tk,ndk->ntd", phi, w.reshape(n, d, k))
    return demos, s, o_true, off_true, res_cov


def test_contextual_promp_recovers_linear_context_map_exactly_without_noise():
    rng = np.random.default_rng(60)
    demos, s, o_true, off_true, _ = _contextual_data(rng, 50, 0.0)
    cp = ContextualProMP.fit(demos, s, n_basis=6)
    # ridge 1e-6 on X^T X ~ 50 / 3: bias ~ 1e-7 relative
    np.testing.assert_allclose(cp.gain, o_true, atol=1e-5)
    np.testing.assert_allclose(cp.offset, off_true, atol=1e-5)
    new = np.array([0.3, -0.8])
    np.testing.assert_allclose(cp.promp(new).weight_mean, o_true @ new + off_true, atol=1e-5)


def test_contextual_promp_recovers_map_and_residual_covariance_with_noise():
    # w = O s + o + eps, eps ~ N(0, Sigma): ordinary least squares has Cov(coef_i) =
    # Sigma_ii (X^T X)^-1 with X = [s, 1]; 5 SE per entry.  The residual covariance has
    # N - 3 degrees of freedom; SE as for a sample covariance.
    rng = np.random.default_rng(61)
    n = 1000
    demos, s, o_true, off_true, res_cov = _contextual_data(rng, n, 0.01)
    cp = ContextualProMP.fit(demos, s, n_basis=6)
    assert cp.n_context == 2
    x = np.hstack([s, np.ones((n, 1))])
    xtx_inv = np.linalg.inv(x.T @ x)
    se_coef = np.sqrt(np.outer(np.diag(res_cov), np.diag(xtx_inv)))   # (D, 3)
    coef = np.hstack([cp.gain, cp.offset[:, None]])
    truth = np.hstack([o_true, off_true[:, None]])
    assert np.max(np.abs(coef - truth) / se_coef) < 5.0
    dg = np.diag(res_cov)
    se_cov = np.sqrt((np.outer(dg, dg) + res_cov ** 2) / (n - 3))
    assert np.max(np.abs(cp.weight_cov - res_cov) / se_cov) < 5.0
    # a context-free ProMP's covariance would also hold the context's spread (O Cov(s) O^T)
    plain = ProMP.fit(demos, n_basis=6)
    assert np.trace(plain.weight_cov) > 10 * np.trace(cp.weight_cov)


def test_contextual_promp_residual_covariance_is_unbiased_with_few_demonstrations():
    # With N = 8 demonstrations and 2 contexts the residuals have N - 3 = 5 degrees of
    # freedom; dividing by N - 1 would shrink the covariance by 5/7.  Averaged over 400
    # datasets the ratio to the true diagonal has SE ~ sqrt(2/5/400) = 0.03 per entry and
    # ~0.013 averaged over the 12 weights; [0.93, 1.07] is a 5-SE band that excludes 5/7.
    rng = np.random.default_rng(63)
    ratios = []
    for _ in range(400):
        demos, s, _, _, res_cov = _contextual_data(rng, 8, 0.01)
        cp = ContextualProMP.fit(demos, s, n_basis=6, prior_scale=0.0)
        ratios.append(np.diag(cp.weight_cov) / np.diag(res_cov))
    assert 0.93 < np.mean(ratios) < 1.07, np.mean(ratios)


def test_contextual_promp_leaves_the_offset_unpenalised_so_the_mean_context_gets_the_mean_weights():
    """Eq. 2.23: ``context_ridge`` shrinks the gain O, never the offset o.  With o unpenalised its normal
    equation makes the residuals sum to zero, so at the demonstrations' mean context the ProMP's mean is
    their mean weight vector (Eq. 2.13) exactly, however large the ridge (here 10 on 20 demonstrations,
    seed 2, contexts in [2, 3] so that a penalised o would be pulled far from it).  Round-off: rtol 1e-8."""
    rng = np.random.default_rng(2)
    basis, n = GaussianBasis(6), 20
    s = rng.uniform(2, 3, (n, 1))
    w = s @ rng.standard_normal((1, 6)) + rng.standard_normal(6) + 0.01 * rng.standard_normal((n, 6))
    demos = np.einsum("tk,nk->nt", basis(np.linspace(0, 1, 60)), w)[..., None]
    cp = ContextualProMP.fit(demos, s, context_ridge=10.0, n_basis=6)
    base = ProMP.fit(demos, n_basis=6)
    np.testing.assert_allclose(cp.promp(s.mean(0)).weight_mean, base.demo_weights.mean(0), rtol=1e-8, atol=1e-10)


def test_contextual_promp_residual_covariance_uses_the_given_prior_scale():
    """Eq. 2.14 on the residuals of Eq. 2.23: ``Sigma_w = (N Sigma_hat + lambda_w I) / (N + lambda)``, so with
    ``prior_dof = 0`` changing ``prior_scale`` from 1e-6 to 1 adds exactly ``(1 - 1e-6) / N`` times the
    identity (N = 5 demonstrations, seed 3); rtol 1e-6 of that shift, atol 1e-12 off the diagonal."""
    rng = np.random.default_rng(3)
    basis, n = GaussianBasis(6), 5
    s = rng.uniform(-1, 1, (n, 1))
    w = s @ rng.standard_normal((1, 6)) + 0.01 * rng.standard_normal((n, 6))
    demos = np.einsum("tk,nk->nt", basis(np.linspace(0, 1, 60)), w)[..., None]
    wide = ContextualProMP.fit(demos, s, n_basis=6, prior_scale=1.0)
    tight = ContextualProMP.fit(demos, s, n_basis=6, prior_scale=1e-6)
    np.testing.assert_allclose(wide.weight_cov - tight.weight_cov, (1.0 - 1e-6) / n * np.eye(6), rtol=1e-6, atol=1e-12)


def test_contextual_promp_rejects_bad_contexts():
    rng = np.random.default_rng(62)
    demos, s, *_ = _contextual_data(rng, 10, 0.0)
    with pytest.raises(ValueError, match=r"contexts must have one row per demonstration \(10\)"):
        ContextualProMP.fit(demos, s[:9], n_basis=6)
    bad = s.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="contexts must be finite"):
        ContextualProMP.fit(demos, bad, n_basis=6)
    cp = ContextualProMP.fit(demos, s, n_basis=6)
    with pytest.raises(ValueError, match=r"context must have shape \(2,\)"):
        cp.promp([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="context must be finite"):
        cp.promp([1.0, np.inf])
    collinear = np.stack([s[:, 0], 2 * s[:, 0]], axis=1)   # without the ridge the map is not determined
    with pytest.raises(ValueError, match=r"Gram matrix .* is singular: the contexts are collinear .*rank 2 of 3"):
        ContextualProMP.fit(demos, collinear, n_basis=6, context_ridge=0.0)
    ContextualProMP.fit(demos, collinear, n_basis=6)   # the default ridge fixes it


def test_joint_moments_refuses_phases_outside_the_stroke():
    """``z_next`` was clamped silently to the end (1.5 read as 1) and extrapolated below 0."""
    p = make_promp(seed=48)
    z = np.array([0.9, 1.0])
    p.joint_moments(z, [1.0, 1.0 + 1e-7])   # (a hair past the end is the end)
    for bad in ([1.0, 1.5], [-0.5, 1.0], [np.nan, 1.0]):
        with pytest.raises(ValueError, match="z_next must"):
            p.joint_moments(z, bad)
    with pytest.raises(ValueError, match="z_next must have the shape of z"):
        p.joint_moments(z, [1.0])


def test_contextual_promp_constructor_checks_its_arguments():
    """As ProMP's constructor does: a negative-definite covariance was projected to about 1e-12 I, a gain
    of the wrong shape failed later inside numpy."""
    b, ok = GaussianBasis(5), dict(gain=np.zeros((5, 1)), offset=np.zeros(5), weight_cov=np.eye(5), duration=1.0)
    assert ContextualProMP(b, 1, **ok).n_context == 1
    for change, err, match in ((dict(weight_cov=-np.eye(5)), ValueError, "weight_cov must be symmetric positive"),
                               (dict(gain=np.zeros((4, 1))), ValueError, r"gain must have shape \(5, n_context\)"),
                               (dict(offset=np.zeros(4)), ValueError, r"offset must have shape \(5,\)"),
                               (dict(gain=np.full((5, 1), np.nan)), ValueError, "must be finite"),
                               (dict(duration=0.0), ValueError, "duration must be a positive")):
        with pytest.raises(err, match=match):
            ContextualProMP(b, 1, **{**ok, **change})
    with pytest.raises(TypeError, match="basis must be a promp_gym Basis"):
        ContextualProMP("g", 1, **ok)


# ------------------------------------------------------------------ serialisation
@pytest.mark.parametrize("basis", [GaussianBasis(8), VonMisesBasis(8, width_factor=0.7)])
def test_to_dict_from_dict_round_trip(basis, tmp_path):
    p = make_promp(seed=70, basis=basis, duration=1.7)
    d = p.to_dict()
    json.dumps({k: v for k, v in d.items() if not isinstance(v, np.ndarray)})   # metadata is JSON
    q = ProMP.from_dict(d)
    assert q.basis == p.basis and q.n_dof == p.n_dof and q.duration == p.duration
    np.testing.assert_array_equal(q.weight_mean, p.weight_mean)
    np.testing.assert_array_equal(q.weight_cov, p.weight_cov)
    # through an npz file without pickle, as policy files store it
    path = tmp_path / "p.npz"
    np.savez(path, weight_mean=d["weight_mean"], weight_cov=d["weight_cov"],
             meta=json.dumps({"basis": d["basis"], "n_dof": d["n_dof"], "duration": d["duration"]}))
    with np.load(path, allow_pickle=False) as f:
        meta = json.loads(str(f["meta"]))
        r = ProMP.from_dict({**meta, "weight_mean": f["weight_mean"], "weight_cov": f["weight_cov"]})
    z = np.linspace(0, 1, 13)
    for a, b in zip(r.state_distribution(z), p.state_distribution(z)):
        np.testing.assert_array_equal(a, b)


def test_from_dict_names_what_is_missing():
    d = make_promp().to_dict()
    del d["n_dof"], d["duration"]
    with pytest.raises(ValueError, match="not a ProMP dictionary .*: missing n_dof, duration"):
        ProMP.from_dict(d)
    with pytest.raises(TypeError, match="d must be a dict"):
        ProMP.from_dict([("basis", None)])


# ------------------------------------------------------------------ rhythmic learning (Alg. 2)
def _rhythmic_trajectory(seed, n_periods=400, tau=3.0, k=8, d=2, period=0.8, dt=0.01):
    """One trajectory of ``n_periods`` periods: the von Mises weights of period p follow a stationary
    AR(1) process with stationary law N(mu, Sigma) and correlation time ``tau`` periods, linearly
    interpolated within each period (a continuous trajectory that never repeats exactly), plus 1e-3
    white noise.  Returns the trajectory, the basis and the period weights."""
    rng = np.random.default_rng(seed)
    basis = VonMisesBasis(k)
    dim = k * d
    mu = rng.normal(size=dim)
    a = rng.normal(size=(dim, dim))
    chol = np.linalg.cholesky(0.02 * (a @ a.T / dim + 0.5 * np.eye(dim)))
    rho = np.exp(-1.0 / tau)
    w = [mu + chol @ rng.standard_normal(dim)]
    for _ in range(n_periods):
        w.append(mu + rho * (w[-1] - mu) + np.sqrt(1 - rho ** 2) * (chol @ rng.standard_normal(dim)))
    w = np.array(w)
    cycles = np.arange(int(round(n_periods * period / dt))) * dt / period
    p0 = np.floor(cycles).astype(int)
    frac = (cycles - p0)[:, None]
    wt = (1 - frac) * w[p0] + frac * w[p0 + 1]
    phi = basis(np.mod(cycles, 1.0))
    y = np.stack([np.einsum("tk,tk->t", phi, wt[:, j * k:(j + 1) * k]) for j in range(d)], -1)
    return y + 1e-3 * rng.standard_normal(y.shape), basis, w


def test_fit_periodic_recovers_the_period_and_the_weight_distribution():
    """Alg. 2 on one 400-period trajectory (seed 0), against the sample statistics of the 401 period
    weights that made it: the FFT-plus-fit period within 1e-4 of 0.8 s (measured 1.5e-5 relative); the
    mean within 0.2 of the weights' standard deviation at every phase (measured 0.13; 0.06 with the
    period given); the standard deviation within [0.85, 1.05] of theirs (measured 0.90-0.99 with the
    estimated observation noise, 7.8e-5, which counts the interpolation within a period as noise;
    0.91-1.00 with the true 1e-6; the
    interpolation within a period lowers the true spread to 0.93 of it at mid-period, since adjacent
    periods' weights correlate by exp(-1/3)).  EM's log-likelihood never decreases, the same seed
    gives the same ProMP, and the ProMP repeats with period 1 in z."""
    y, basis, w = _rhythmic_trajectory(0)
    p = ProMP.fit_periodic(y, 0.01, n_basis=8, seed=1)
    assert abs(p.fit_info["period"] / 0.8 - 1) < 1e-4 and p.duration == p.fit_info["period"]
    assert p.basis == basis and p.n_dof == 2
    z = np.linspace(0, 1, 40, endpoint=False)
    psi = np.kron(np.eye(2), basis(z))
    sd = np.sqrt(np.einsum("ij,jk,ik->i", psi, np.cov(w.T), psi))
    assert np.max(np.abs(psi @ p.weight_mean - psi @ w.mean(0)) / sd) < 0.2
    ratio = np.sqrt(np.einsum("ij,jk,ik->i", psi, p.weight_cov, psi)) / sd
    assert ratio.min() > 0.85 and ratio.max() < 1.05, (ratio.min(), ratio.max())
    ll = np.array(p.fit_info["log_likelihoods"])
    assert np.all(np.diff(ll) >= -1e-8 * np.abs(ll[:-1]))
    assert p.fit_info["converged"] and p.fit_info["iterations"] < 200
    with pytest.warns(UserWarning, match="EM stopped at max_iter=2 with the log-likelihood still gaining"):
        capped = ProMP.fit_periodic(y, 0.01, n_basis=8, seed=1, period=0.8, max_iter=2)
    assert not capped.fit_info["converged"] and capped.fit_info["iterations"] == 2
    known = ProMP.fit_periodic(y, 0.01, n_basis=8, seed=1, period=0.8)
    assert np.max(np.abs(psi @ known.weight_mean - psi @ w.mean(0)) / sd) < 0.1
    again = ProMP.fit_periodic(y, 0.01, n_basis=8, seed=1)
    np.testing.assert_array_equal(again.weight_cov, p.weight_cov)
    m0, c0 = p.state_distribution([0.3])
    m1, c1 = p.state_distribution([1.3])
    np.testing.assert_allclose(m1, m0, atol=1e-12)
    np.testing.assert_allclose(c1, c0, atol=1e-12)


@pytest.mark.filterwarnings("ignore:EM stopped at max_iter")   # (capped for time: the shape converges first)
@pytest.mark.parametrize("fast_amplitude", [0.5, 1.0, 1.2])
def test_fit_periodic_finds_the_base_frequency_when_a_harmonic_has_the_larger_peak(fast_amplitude):
    """A figure eight (DoF 0 at 1 Hz, DoF 1 at 2 Hz): with the faster DoF the larger, the spectrum peaks
    at 2 Hz, which is not Alg. 2's base frequency.  At 0.5 s DoF 0 is not periodic (its mean would
    collapse to 0 and its shape become 'variability'); the fit finds 1 s and DoF 0's sine."""
    rng = np.random.default_rng(0)
    dt, t = 0.01, np.arange(1000) * 0.01
    y = np.stack([np.sin(2 * np.pi * t), fast_amplitude * np.sin(4 * np.pi * t)], 1) + 0.01 * rng.normal(size=(1000, 2))
    p = ProMP.fit_periodic(y, dt, n_basis=12, seed=0, max_iter=50)
    assert p.fit_info["period"] == pytest.approx(1.0, abs=1e-4)
    z = np.linspace(0, 1, 8, endpoint=False)
    m, c = p.state_distribution(z)
    np.testing.assert_allclose(m[:, 0], np.sin(2 * np.pi * z), atol=0.02)
    np.testing.assert_allclose(m[:, 1], fast_amplitude * np.sin(4 * np.pi * z), atol=0.02)
    assert np.sqrt(c[:, 0, 0]).max() < 0.02
    # max_harmonic=1 keeps the peak, as the docstring's rule says (the period halves)
    if fast_amplitude > 1:
        assert ProMP.fit_periodic(y, dt, n_basis=12, seed=0, max_iter=5,
                                  max_harmonic=1).fit_info["period"] == pytest.approx(0.5, abs=1e-4)


@pytest.mark.filterwarnings("ignore:EM stopped at max_iter")   # (capped at 60 iterations for time)
def test_fit_periodic_noisy_estimates_the_observation_noise():
    """A sine and a cosine of period 1.3 s over 10 s, the sine with white noise of std 0.05 (seed 0),
    60 EM iterations.  With the default (the noise variance estimated from per-period fits: measured
    1.19e-3; pooled over the noisy and the noise-free DoF the truth is 1.25e-3) the mean is within
    0.05 of the sine and the std below 0.05 at every phase (measured 0.007 and 0.016); a fixed
    obs_noise=1e-6 lets EM fit the noise (the mean off by 1.19 and the std 4.0 after 60 iterations,
    by 57 and 338 after 200 on 20 s)."""
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 0.01)
    y = np.stack([np.sin(2 * np.pi * t / 1.3) + 0.05 * rng.standard_normal(t.size), np.cos(2 * np.pi * t / 1.3)], 1)
    z = np.linspace(0, 1, 9)
    p = ProMP.fit_periodic(y, 0.01, n_basis=10, seed=0, period=1.3, max_iter=60)
    m, c = p.state_distribution(z)
    assert np.max(np.abs(m[:, 0] - np.sin(2 * np.pi * z))) < 0.05
    assert np.max(np.sqrt(c[:, 0, 0])) < 0.05
    assert 0.8e-3 < p.fit_info["obs_noise"] < 1.6e-3
    bad = ProMP.fit_periodic(y, 0.01, n_basis=10, seed=0, period=1.3, max_iter=60, obs_noise=1e-6)
    m, _ = bad.state_distribution(z)
    assert np.max(np.abs(m[:, 0] - np.sin(2 * np.pi * z))) > 1.0
    with pytest.raises(ValueError, match="obs_noise must be a positive variance or None"):
        ProMP.fit_periodic(y, 0.01, n_basis=10, period=1.3, obs_noise=-1.0)


@pytest.mark.filterwarnings("ignore:EM stopped at max_iter")   # (only the noise estimate before EM matters)
def test_fit_periodic_noise_estimate_divides_by_the_residual_degrees_of_freedom():
    """Alg. 2's observation noise (``fit_info["obs_noise"]``) is the pooled residual variance of per-period
    fits over their residual degrees of freedom, samples minus basis functions per period (130 - 10 here).
    A sine of period 1.3 s over 120 s with white noise of std 0.05 (seed 0): the estimate is within 5% of
    0.05^2 (92 periods x 120 dof: standard error 1.35%, so a 3.7-SE band; measured 0.9997 for seed 0,
    1.000-1.014 for seeds 0-3).  Dividing by the sample count instead would give 120/130 = 0.923."""
    rng = np.random.default_rng(0)
    t = np.arange(0, 120, 0.01)
    y = np.sin(2 * np.pi * t / 1.3) + 0.05 * rng.standard_normal(t.size)
    p = ProMP.fit_periodic(y, 0.01, n_basis=10, seed=0, period=1.3, max_iter=1)
    assert abs(p.fit_info["obs_noise"] / 0.05 ** 2 - 1) < 0.05, p.fit_info["obs_noise"]


@pytest.mark.parametrize("kwargs, match", [
    ({"period": 2.0}, r"covers 1.00 periods .* at least two"),
    ({"segment_length": (0.5, 1.2)}, "segment_length"),
    ({"n_segments": 1}, "n_segments"),
    ({"dt": 0.0}, "dt must be"),
    ({"max_iter": 0}, "max_iter must be a positive integer, got 0"),
    ({"max_iter": 2.5}, "max_iter must be a positive integer"),
    ({"tol": -1.0}, "tol must be a number >= 0"),
    ({"tol": "x"}, "tol must be a number >= 0"),
    ({"ridge": -1e-4}, "ridge must be a number >= 0, got -0.0001"),   # (was "singular; increase ridge")
    ({"ridge": float("nan")}, "ridge must be a number >= 0, got nan"),
    ({"dt": "0.01"}, "dt must be a positive number"),     # (was numpy's "ufunc 'isfinite' not supported")
    ({"seed": 1.5}, "seed must be a non-negative integer or None, got 1.5"),   # (was SeedSequence's TypeError)
])
def test_fit_periodic_rejects_bad_input(kwargs, match):
    t = np.arange(200) * 0.01
    y = np.sin(2 * np.pi * t / 0.5)[:, None]
    args = {"dt": 0.01, **kwargs}
    with pytest.raises(ValueError, match=match):
        ProMP.fit_periodic(y, **args)
    with pytest.raises(ValueError, match="NaN or inf"):
        ProMP.fit_periodic(np.full((50, 1), np.nan), 0.01)


def test_fit_periodic_wants_one_trajectory_not_a_demonstration_set():
    import promp_gym
    demos = promp_gym.collect_demonstrations("promp_gym/ViaPoint-v0", n=2, seed=0)
    with pytest.raises(TypeError, match=r"one \(T, n_dof\) array .* DemonstrationSet; pass e.g. demos.positions\(\)\[0\]"):
        ProMP.fit_periodic(demos, 0.01)
    with pytest.raises(TypeError, match="array of numbers"):
        ProMP.fit_periodic([{"q": 1}] * 10, 0.01)


def test_fit_settings_that_would_be_ignored_are_refused():
    """``jerk_weight`` with ridge regression and ``width_factor`` beside ``width`` gave fits identical to
    the defaults (difference 0.0), silently."""
    rng = np.random.default_rng(0)
    demos = [np.cumsum(rng.normal(size=(40, 2)), axis=0) * 0.01 for _ in range(5)]
    with pytest.raises(ValueError, match=r"jerk_weight=0.01 weighs the jerk penalty of regularization='jerk'"):
        ProMP.fit(demos, n_basis=8, dt=0.02, jerk_weight=1e-2)
    jerk = ProMP.fit(demos, n_basis=8, dt=0.02, regularization="jerk", jerk_weight=1e-2)
    assert not np.allclose(jerk.weight_mean, ProMP.fit(demos, n_basis=8, dt=0.02).weight_mean)
    with pytest.raises(ValueError, match=r"width=0.05 and width_factor=3.0: the basis takes one of the two"):
        ProMP.fit(demos, n_basis=8, dt=0.02, width=0.05, width_factor=3.0)
    wide = ProMP.fit(demos, n_basis=8, dt=0.02, width_factor=3.0)
    assert wide.basis.width == GaussianBasis(8, width_factor=3.0).width


def test_numbers_given_as_text_or_bools_are_refused():
    """``product`` activations ``["1", "0.5"]``, a context ``"0.3"`` or ``True``, a basis derivative
    ``True`` (order 1) or ``2.0`` (a bare list-index TypeError) were cast or failed unnamed."""
    p = make_promp(seed=1)
    with pytest.raises(ValueError, match="activations must be numbers in"):
        ProMP.product([p, p], ["1", "0.5"])
    np.testing.assert_allclose(ProMP.product([p, p], [1, 1]).weight_mean, p.weight_mean, atol=1e-9)
    cp = ContextualProMP(p.basis, p.n_dof, np.zeros((p.dim, 1)), p.weight_mean, p.weight_cov, 1.0)
    for context in ("0.3", True):
        with pytest.raises(ValueError, match="context must be 1 real numbers"):
            cp.promp(context)
    for derivative in (True, 2.0):
        with pytest.raises(ValueError, match="derivative must be 0, 1, 2 or 3"):
            GaussianBasis(8)(np.array([0.5]), derivative)


def test_fit_periodic_takes_the_em_prior():
    """``prior_scale`` (the variance EM adds at every M-step) was fixed at 1e-9, out of the caller's
    reach: a clean sine of amplitude 1e-6 came out with a std of 16 amplitudes.  It is a parameter now:
    at amplitude 1 the default leaves a std below 1e-4, a prior of 1e-3 one near its root, 0.03."""
    tt = np.arange(2000) * 0.01
    z = np.linspace(0.0, 1.0, 20)

    def peak_std(amplitude, **kw):
        q = ProMP.fit_periodic(amplitude * np.sin(2 * np.pi * tt / 1.3), dt=0.01, seed=0, **kw)
        return float(np.sqrt(q.state_distribution(z)[1][:, 0, 0]).max()) / amplitude

    assert peak_std(1.0) < 1e-4
    assert 0.01 < peak_std(1.0, prior_scale=1e-3) < 0.1
    assert peak_std(1e-6) > 10 > 1 > peak_std(1e-6, prior_scale=1e-21)
    with pytest.raises(ValueError, match="prior_scale must be a number >= 0"):
        ProMP.fit_periodic(np.sin(2 * np.pi * tt / 1.3), dt=0.01, prior_scale=-1.0)
