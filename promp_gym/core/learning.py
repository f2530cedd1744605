"""Learning weight distributions from demonstrations (thesis Sec. 2.4.2, Alg. 1 and 2).

* :func:`fit_weights` -- per-demonstration regularised least squares, ridge
  (Eq. 2.11) or jerk-regularised (Eq. 2.12, read as ``(Psi^T Psi + lambda Gamma^T Gamma)``;
  the printed "Psi Psi" is a typo for ``Psi^T Psi``).
* :func:`weight_distribution` -- sample mean and covariance (Eq. 2.13), the
  inverse-Wishart MAP estimate (Eq. 2.14) and the ``alpha I`` prior for a single
  demonstration (footnote 2), followed by Higham's nearest SPD matrix.
* :func:`em_weight_distribution` -- EM for partial or periodic segments (Alg. 2,
  Eq. 2.15-2.19).
* :func:`nearest_spd` -- Higham (1988) projection onto the symmetric positive
  definite cone.

numpy/scipy only.
"""
from __future__ import annotations

import numpy as np
from scipy import linalg

from .checks import is_number

__all__ = ["nearest_spd", "fit_weights", "weight_distribution", "em_weight_distribution",
           "check_spd", "symmetrize"]


def symmetrize(a: np.ndarray) -> np.ndarray:
    """``(A + A^T) / 2`` over the last two axes."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def nearest_spd(a, min_eig: float | None = None) -> np.ndarray:
    """Nearest symmetric positive definite matrix in the Frobenius norm (Higham 1988).

    The nearest symmetric positive *semi*-definite matrix to ``A`` is obtained from
    the eigen-decomposition of its symmetric part with negative eigenvalues set to
    zero.  To return a matrix that is strictly positive definite (so that Cholesky
    succeeds), eigenvalues are clipped at ``min_eig`` instead of 0; the default is
    ``1e-12 * max(1, largest |eigenvalue|)``, so variances far below that (a ProMP
    conditioned to 1e-14) are raised to it; :meth:`ProMP.sample_weights` therefore factors the
    covariance itself and uses this projection only where it is not positive definite.

    :param a: square matrix, or a stack of them ``(..., n, n)``.
    """
    a = np.asarray(a, dtype=float)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"a must be a square matrix (..., n, n), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("a must be finite to project it onto the SPD cone")
    b = symmetrize(a)
    vals, vecs = np.linalg.eigh(b)
    if min_eig is None:
        scale = np.maximum(1.0, np.abs(vals).max(axis=-1, keepdims=True))
        floor = 1e-12 * scale
    elif not is_number(min_eig) or min_eig <= 0:
        raise ValueError(f"min_eig must be a positive number (the result is positive definite), got {min_eig!r}")
    else:
        floor = float(min_eig)
    vals = np.maximum(vals, floor)
    out = (vecs * vals[..., None, :]) @ np.swapaxes(vecs, -1, -2)
    return symmetrize(out)


def check_spd(a, name: str) -> np.ndarray:
    """Return ``a`` as a float matrix, raising ``ValueError`` naming ``name`` unless SPD."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    if not np.allclose(a, a.T, rtol=1e-8, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise ValueError(f"{name} must be symmetric positive definite, got a non-symmetric matrix")
    try:
        np.linalg.cholesky(symmetrize(a))
    except np.linalg.LinAlgError:
        vals = np.linalg.eigvalsh(symmetrize(a))
        raise ValueError(
            f"{name} must be symmetric positive definite, got smallest eigenvalue {vals[0]:.3g}"
        ) from None
    return symmetrize(a)


def check_psd(a: np.ndarray, name: str, rtol: float = 1e-9) -> None:
    """``ValueError`` naming ``name`` unless the square matrix ``a`` is symmetric and positive
    semi-definite to rounding (smallest eigenvalue ``>= -rtol * max(1, max |a|)``).  Singular
    matrices pass: a ProMP conditioned exactly on a via-point has one."""
    scale = max(1.0, float(np.abs(a).max()))
    if not np.allclose(a, a.T, rtol=1e-8, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric positive semi-definite, got a non-symmetric matrix "
                         f"(largest asymmetry {float(np.abs(a - a.T).max()):.3g})")
    smallest = float(np.linalg.eigvalsh(symmetrize(a))[0])
    if smallest < -rtol * scale:
        raise ValueError(f"{name} must be symmetric positive semi-definite, got smallest eigenvalue {smallest:.3g}")


def fit_weights(phi: np.ndarray, y: np.ndarray, ridge: float = 1e-12,
                jerk: np.ndarray | None = None, jerk_weight: float = 0.0) -> np.ndarray:
    """Regularised least squares for one demonstration (Eq. 2.11 / 2.12).

    Solves ``(Phi^T Phi + ridge I + jerk_weight Gamma^T Gamma) W = Phi^T Y`` by a
    Cholesky solve (no explicit inverse).  The same single-DoF basis serves every DoF
    (the multi-DoF basis of Eq. 2.8 is block-diagonal), so all DoFs are solved at once.

    :param phi: ``(T, K)`` basis activations at the demonstration's phases.
    :param y: ``(T, d)`` positions.
    :param ridge: ``lambda`` of Eq. 2.11 (the thesis' default ``1e-12``).
    :param jerk: ``(T, K)`` third time-derivatives of the basis (``Gamma`` of Eq. 2.12).
    :param jerk_weight: weight of the squared-jerk penalty.
    :return: ``(d, K)`` weights.
    """
    if not is_number(jerk_weight) or jerk_weight < 0:
        raise ValueError(f"jerk_weight must be a number >= 0, got {jerk_weight!r}")
    if jerk is not None and jerk_weight == 0:
        raise ValueError("jerk is given but jerk_weight is 0, so the jerk penalty would be ignored: pass "
                         "jerk_weight > 0 or leave jerk out")
    g = phi.T @ phi + ridge * np.eye(phi.shape[1])
    if jerk is not None:
        g = g + jerk_weight * (jerk.T @ jerk)
    rhs = phi.T @ y
    try:
        w = linalg.solve(g, rhs, assume_a="pos")
    except (linalg.LinAlgError, ValueError):
        raise ValueError(
            "the regression matrix Phi^T Phi + ridge*I is singular; increase `ridge` "
            "or use fewer basis functions than samples") from None
    return w.T


def weight_distribution(weights: np.ndarray, prior_scale: float = 1e-6, prior_dof: float = 0.0,
                        alpha: float | None = None, n_fitted: int = 1):
    """Mean and MAP covariance of the weights (Eq. 2.13-2.14, footnote 2).

    ``Sigma_w = (N * Sigma_hat + prior_scale * I) / (N + prior_dof)`` (Eq. 2.14; the
    printed denominator ``N + lambda`` names the prior's strength, here ``prior_dof``),
    with ``Sigma_hat`` the unbiased sample covariance.  ``prior_scale`` is chosen small
    enough not to change the distribution and large enough that ``Sigma_w`` is positive
    definite with fewer demonstrations than weights.  It is absolute, in the weights' squared
    units: the default 1e-6 suits weights of order 0.1-1 (positions in m or rad); for data in
    much smaller units scale it down with them (weights of order 1e-3, spread 1e-3, came out with
    variances 1.06-1.56 times the sample's in a probe, and 1e-4 times smaller data far more).
    For one demonstration the sample covariance does not exist: ``alpha`` (``Sigma_w = alpha I``,
    footnote 2) is required.
    The result is projected with :func:`nearest_spd`.

    :param weights: ``(N, D)`` weight vectors (or regression residuals).
    :param n_fitted: parameters already fitted per weight dimension, which the unbiased
        sample covariance divides out (``N - n_fitted``): 1 for the mean; ``n_context + 1``
        for the residuals of the context map of Eq. 2.23.
    """
    w = np.asarray(weights, dtype=float)
    n = w.shape[0]
    mean = w.mean(axis=0)
    if alpha is not None and not (is_number(alpha) and alpha > 0):   # checked even where it is not needed
        raise ValueError(f"alpha must be a positive number, got {alpha!r}")
    for name, value in (("prior_scale", prior_scale), ("prior_dof", prior_dof)):   # (also where alpha is used)
        if not is_number(value) or value < 0:
            raise ValueError(f"{name} must be a number >= 0, got {value!r}")
    if n_fitted > 1 and n <= n_fitted and alpha is None:
        raise ValueError(f"{n} demonstrations cannot estimate a covariance after fitting {n_fitted} "
                         "parameters per weight: give more demonstrations or pass alpha")
    if n <= n_fitted:
        if alpha is None:
            raise ValueError(
                "a single demonstration has no sample covariance: pass alpha (> 0) for the "
                "prior covariance alpha*I (thesis footnote 2), or give at least two demonstrations")
        return mean, float(alpha) * np.eye(w.shape[1])
    d = w - mean
    sample = d.T @ d / (n - n_fitted)
    cov = (n * sample + prior_scale * np.eye(w.shape[1])) / (n + prior_dof)
    return mean, nearest_spd(cov)


def em_weight_distribution(phis, ys, mean0, cov0, obs_noise: float = 1e-6, max_iter: int = 200,
                           tol: float = 1e-6, prior_scale: float = 1e-9):
    """EM over partial segments (Alg. 2, Eq. 2.15-2.19).

    Each segment ``i`` observes ``y_i = Psi_i w_i + eps`` with ``eps ~ N(0, obs_noise I)``;
    the weights ``w_i ~ N(mu_w, Sigma_w)`` are latent.  The E-step is Eq. 2.16-2.17 (with
    the observation noise added to ``Psi_i Sigma_w Psi_i^T`` so that segments shorter
    than the number of weights stay well posed); the M-step is Eq. 2.19.  Iterates until
    the log-likelihood changes by less than ``tol`` relative to its magnitude
    (``|ll_k - ll_{k-1}| < tol * max(1, |ll_{k-1}|)``: a log-likelihood summed over thousands of
    samples is in the thousands, and an absolute test would depend on the amount of data), or
    ``max_iter`` iterations.

    :param phis: list of ``(T_i, D)`` observation matrices of the segments.
    :param ys: list of ``(T_i,)`` observations.
    :param mean0, cov0: the start ``(D,)`` and ``(D, D)`` (projected onto the SPD cone).
    :param obs_noise: variance of the observation noise (> 0).
    :return: ``(mean, cov, log_likelihoods)``.
    """
    mu = np.asarray(mean0, dtype=float).reshape(-1).copy()
    dim = mu.size
    cov0 = np.asarray(cov0, dtype=float)
    if dim == 0 or not np.all(np.isfinite(mu)):
        raise ValueError(f"mean0 must be a finite non-empty vector, got shape {np.shape(mean0)}")
    if cov0.shape != (dim, dim):
        raise ValueError(f"cov0 must have shape ({dim}, {dim}) to match mean0, got {cov0.shape}")
    cov = nearest_spd(cov0)
    if not is_number(obs_noise) or obs_noise <= 0:
        raise ValueError(f"obs_noise must be a positive variance, got {obs_noise!r}")
    for name, value in (("tol", tol), ("prior_scale", prior_scale)):   # tol = 0: all max_iter iterations
        if not is_number(value) or value < 0:
            raise ValueError(f"{name} must be a number >= 0, got {value!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    phis, ys = list(phis), list(ys)
    if not phis or len(phis) != len(ys):
        raise ValueError(f"phis and ys must be non-empty lists of the same length (one entry per segment), "
                         f"got {len(phis)} and {len(ys)}")
    phis = [np.asarray(p, dtype=float) for p in phis]
    ys = [np.asarray(y, dtype=float) for y in ys]
    for i, y in enumerate(ys):
        if y.ndim != 1:   # a (T, d) segment was flattened time-major against DoF-major rows: a wrong mean
            raise ValueError(f"segment {i}: ys[{i}] must be a 1-D vector of T_i observations (stacked in the "
                             f"order of phis[{i}]'s rows), got shape {y.shape}")
    for i, (p, y) in enumerate(zip(phis, ys)):
        if p.ndim != 2 or p.shape[1] != dim or p.shape[0] != y.size or y.size == 0:
            raise ValueError(f"segment {i}: phis[{i}] must have shape (T_i, {dim}) and ys[{i}] T_i > 0 entries, "
                             f"got {p.shape} and {y.size}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
            raise ValueError(f"segment {i}: phis[{i}] and ys[{i}] must be finite")
    history = []
    for _ in range(max_iter):
        means, covs, ll = [], [], 0.0
        for p, y in zip(phis, ys):
            s = p @ cov @ p.T + obs_noise * np.eye(p.shape[0])
            cf = linalg.cho_factor(s)
            r = y - p @ mu
            gain = linalg.cho_solve(cf, p @ cov).T  # Sigma Psi^T S^-1
            means.append(mu + gain @ r)
            covs.append(cov - gain @ p @ cov)
            ll += -0.5 * (r @ linalg.cho_solve(cf, r) + 2 * np.log(np.diag(cf[0])).sum()
                          + len(y) * np.log(2 * np.pi))
        history.append(ll)
        m = np.array(means)
        mu = m.mean(axis=0)
        d = m - mu
        cov = nearest_spd((d.T @ d + np.sum(covs, axis=0)) / len(m) + prior_scale * np.eye(dim))
        if len(history) > 1 and abs(history[-1] - history[-2]) < tol * max(1.0, abs(history[-2])):
            break
    return mu, cov, np.array(history)
