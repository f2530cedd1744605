"""Model-based stochastic feedback controller (thesis Sec. 2.4.4, Eq. 2.27-2.45).

The controller ``u = K_t y_t + k_t + eps_u``, ``eps_u ~ N(0, Sigma_u / dt)`` (Eq. 2.28)
is chosen so that the closed loop ``y_{t+1} = F_t y_t + f_t + B_d (eps_u + eps_sys)``
(Eq. 2.29-2.30) reproduces the trajectory distribution: its mean, its covariance and,
where the plant allows, the correlation of consecutive steps.

Two discretisations are implemented (``discretization=...``):

``"continuous"`` -- the thesis literally.  Gains from the continuous Riccati
  equation ``K = B^+ (dPsi Sigma_w Psi^T - A Sigma_t - 0.5 Sigma_s) Sigma_t^-1``
  (Eq. 2.38), feed-forward ``k = B^+ (dmu - (A + B K) mu - c)`` (Eq. 2.40), with the
  analytic velocity basis; it matches the covariance only to first order in dt (on
  ViaPoint-v0, dt = 0.01, 1000 rollouts: the mean off by up to 0.69 standard deviations and the
  position spread 0.84-1.12 of the ProMP's, against 0.05 and 0.93-1.02 with ``"exact"``;
  ``tests/control/test_model_based.py``).

``"exact"`` (default) -- the same moment matching done for the discrete step
  the plant actually takes.  The distribution's velocity rows are built as the
  plant measures velocity (forward differences for an explicit Euler plant), and the
  gains satisfy the covariance constraint of Eq. 2.32 exactly,
  ``F Sigma_t F^T + B_d Sigma_u B_d^T / dt = Sigma_{t+1}``.  In whitened coordinates
  ``G = F L`` (``L L^T = Sigma_t``) the unactuated rows of ``G`` are fixed by the
  plant, the actuated rows ``g`` must satisfy one linear constraint (the covariance
  between unactuated and actuated next-state components) and one quadratic one
  (the actuated block).  The solution is ``g = g_par + Y^T N^T`` with ``g_par`` fixed by
  the linear constraint, ``N`` the null space of the unactuated rows and
  ``Y^T Y = W`` given; of the family ``Y = Q W^(1/2)`` (``Q`` orthogonal) we take the
  one closest to the regression gain ``F_0 = C^T Sigma_t^-1`` (orthogonal Procrustes),
  which also matches the cross-covariance ``C_t`` whenever the plant's noise allows it.
  The feed-forward matches the next mean exactly, ``k = B_d^+ (mu_{t+1} - F mu_t - c_d)``.
  Redundant actuators (``B`` of column rank ``r < m``, e.g. two motors on one joint): the
  construction runs on the ``r`` independent directions ``B_d V_r`` (``V_r`` the leading right
  singular vectors of ``B_d``) and the gain is mapped back as ``K = V_r K_r``: the minimum-norm
  control, the choice the thesis's pseudo-inverse ``B^+`` makes (Eq. 2.38, 2.40, 2.44).

Control noise (both discretisations, Eq. 2.41-2.45).  The noise the distribution
requires is read from the cross-covariance of consecutive steps,
``Sigma_s dt = Sigma_{t+1} - C_t^T Sigma_t^-1 C_t`` (Eq. 2.43) and
``Sigma_u = B^+ Sigma_s B^+T`` (Eq. 2.44).  ``Sigma_t^-1`` there is the regularised inverse
``(Sigma_t + regularization)^-1`` the gains use (Regularisation, below): near ``t = 0`` the literal
inverse of an almost singular ``Sigma_t`` loses its precision, and with the regularised one the
noise estimate and the gains read the same regression.  It makes the required noise larger than
the literal equation's, most where ``Sigma_t`` is smallest; with the exact gains (which match
``Sigma_{t+1}`` for whatever noise they are given) the reproduced distribution barely changes.
``regularization=0`` computes Eq. 2.43 as written.  The plant already has noise ``Sigma'_u``; the
controller injects ``Sigma_u - Sigma'_u`` (Eq. 2.45), and the gains are computed for the
total noise ``Sigma'_u + injected``.  Where that difference is not positive definite the
thesis sets the control noise to zero (below Eq. 2.45); ``control_noise`` chooses:
``"positive_part"`` (default) injects its positive part (negative eigenvalues set to zero),
which is the thesis' rule for one actuator and, with several, keeps the noise the
distribution needs along the directions where the plant's own noise falls short;
``"thesis"`` injects nothing at such a step.  Where the required noise is smaller than the
plant's -- every step for a smooth basis on the via-point task -- both are the thesis'
rule "use the control noise of the system to calculate the feedback gain matrix"
(below Eq. 2.44).  ``deterministic=True`` switches the injected noise off.

Regularisation.  From a fixed start the state covariance is almost singular near
``t = 0``; unregularised, Eq. 2.38 gives position gains of about ``-1e5`` followed by
positive feedback.  ``Sigma_t + regularization`` is what the gains invert (default
``diag(1e-5 I, 1e-3 I)`` for positions and velocities); it is a parameter.  It also sets a floor
on what the controller reproduces: the gains treat a variance below the regularisation as if it
were about the regularisation, so a primitive conditioned more tightly than that passes its
via-point with about the regularisation's spread (a 1-DoF ProMP conditioned to a 1e-6 variance,
standard deviation 0.001, reproduced 0.0032 with the default ``1e-5``: ``sqrt(1e-5)``; with
``regularization=0``, 0.00099; ``tests/control/test_model_based.py``).  Condition more tightly
than ``1e-5`` only with a smaller regularisation.

Actuation.  The gains and the feed-forward act through ``B^+`` (Eq. 2.38, 2.40, 2.44), so an
underactuated plant (``B`` of rank below the DoF count, e.g. one motor driving two joints)
reproduces only the part of the distribution its actuators reach: the rest is dropped without
an error (``unmatched`` does not flag it).  The distribution should be one the plant can follow.
A per-step blend (Eq. 2.26) is not one, exactly: its velocities are not the differences of its
positions.  Usually the controller then reproduces it approximately (ViaPoint-v0's blend test:
within two standard deviations on 83-89 % of the steps), but with a small regularisation the gains
can make the loop diverge; :attr:`ModelBasedController.divergent` and a ``RuntimeWarning`` say so
(``_check_divergence``).

What the gains map (``covariance_target``, ``"exact"`` only).  ``"regularized"`` (default, as
above): ``F (Sigma_t + R) F^T + noise = Sigma_{t+1}``.  The closed loop, though, carries
``Sigma_t``, so each step loses ``F R F^T`` and the loss accumulates: on the hockey arm
(``scripts/bench_hockey.py``) the executed joint spread before the impact is 0.6-0.9 of the
ProMP's.  ``"closed_loop"`` asks instead for ``F (Sigma_t + R) F^T + noise = Sigma_{t+1} + F R F^T``,
i.e. ``F Sigma_t F^T + noise = Sigma_{t+1}``: a fixed point in ``F``, approached by
``closed_loop_iterations`` (default 3) iterations started from the regularised gains.  The
regularisation still conditions the inversion (so the gains stay bounded in the directions
the ProMP does not span); only the variance it would swallow is handed back.  The thesis
does not regularise (its Eq. 2.38 inverts ``Sigma_t``); this restores its covariance
constraint (Eq. 2.32) for the covariance the loop really has.  Limits, measured on the hockey
sets (``scripts/bench_hockey.py`` docstring): 3 iterations are not converged (the loop keeps
0.8-1.0 of the ProMP's spread there, against 0.6-0.9 regularised); more iterations come closer
but grow the gains (4x at 30), and the enlarged target usually cannot be met exactly in the
rows the plant fixes, so ``unmatched`` is set on most steps and the positive part of the
remainder is used.  :meth:`ModelBasedController.closed_loop_covariance` shows what a setting
reproduces.

Time-invariant plants get all gains for the horizon in one vectorised pass
(:attr:`gains`).  A plant with ``dynamics.linearize`` is linearised at the measured
state every step and the same formulas are evaluated online.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..core.checks import count, flag, generator, positive
from ..core.dynamics import LinearDynamics
from ..core.learning import symmetrize

__all__ = ["ModelBasedController", "compute_gains", "state_regularization", "batch_states", "COVARIANCE_TARGETS"]

#: what the exact gains map to ``Sigma_{t+1}`` (see :class:`ModelBasedController`).
COVARIANCE_TARGETS = ("regularized", "closed_loop")
#: what is injected where Eq. 2.45's difference is not positive definite (module docstring).
CONTROL_NOISE_RULES = ("positive_part", "thesis")


def _t(a):
    return np.swapaxes(a, -1, -2)


def batch_states(y, t, n_state: int, horizon: int, clip: bool = True, what: str = "[q, qdot]"):
    """The checked input of every controller's ``act``: ``(B, n)`` states, ``(B,)`` step indices
    (clipped to the last step ``horizon - 1`` unless ``clip`` is false) and whether ``y`` was a single
    state.  ``ValueError`` for a state of the wrong shape or with NaN/inf entries, and for a step
    that is negative, fractional, not a number or not one per state."""
    try:
        y = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"y must be a numeric array of shape ({n_state},) or (B, {n_state})") from None
    if y.ndim not in (1, 2) or y.shape[-1] != n_state:
        raise ValueError(f"y must have shape ({n_state},) or (B, {n_state}) = {what}, got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("y contains NaN or inf values")
    single = y.ndim == 1
    yb = np.atleast_2d(y)
    ta = np.asarray(t)
    if ta.dtype.kind not in "iu":
        if ta.dtype.kind != "f" or not np.all(np.isfinite(ta)) or np.any(ta != np.round(ta)):
            raise ValueError(f"t must be an integer step index (or one per state), got {t!r}")
        ta = ta.astype(int)
    if np.any(ta < 0):
        raise ValueError(f"t must be >= 0, got {ta.tolist()!r}")
    try:
        tb = np.broadcast_to(np.minimum(ta, horizon - 1) if clip else ta, (yb.shape[0],))
    except ValueError:
        raise ValueError(f"t must be an int or have one entry per state ({yb.shape[0]}), got shape {ta.shape}") from None
    return yb, tb, single


def _psd_part(a):
    """Positive part of symmetric matrices (negative eigenvalues set to 0) and its square root."""
    vals, vecs = np.linalg.eigh(symmetrize(a))
    vals = np.maximum(vals, 0.0)
    return (vecs * vals[..., None, :]) @ _t(vecs), (vecs * np.sqrt(vals)[..., None, :]) @ _t(vecs)


def state_regularization(reg, n: int, n_sensor: int = 0, name: str = "regularization") -> np.ndarray:
    """The ``(n, n)`` matrix added to a state covariance before it is inverted.

    The state is ``[q, qdot]`` (``n = 2 d``) or, for the model-free controller,
    ``[q, qdot, s]`` with ``n_sensor`` sensor channels (``n = 2 d + n_sensor``).

    :param reg: a scalar; a ``(position, velocity)`` pair of variances (sensors take the
        velocity's); a ``(position, velocity, sensor)`` triple, whose sensor entry a state without
        sensors does not use (the model-free controller's default is a triple, with or without
        sensor channels); or an ``(n, n)`` PSD matrix.
    :param name: the argument's name in the error messages.
    """
    try:
        r = np.asarray(reg, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {reg!r}") from None
    d = (n - n_sensor) // 2
    if r.ndim == 0:
        out = np.eye(n) * r
    elif r.shape in ((2,), (3,)):
        sens = r[2] if r.shape == (3,) else r[1]
        out = np.diag(np.r_[np.full(d, r[0]), np.full(d, r[1]), np.full(n_sensor, sens)])
    elif r.shape == (n, n):
        # not symmetrised silently: the controller would run on a matrix the caller did not give
        if not np.allclose(r, r.T, rtol=1e-10, atol=1e-15 * max(1.0, float(np.abs(r).max()))):
            raise ValueError(f"{name} must be symmetric (an ({n}, {n}) PSD matrix), got one whose largest "
                             f"asymmetry is {float(np.abs(r - r.T).max()):g}")
        out = r
    else:
        raise ValueError(f"{name} must be a scalar, a (position, velocity[, sensor]) tuple of "
                         f"variances or an ({n}, {n}) matrix, got shape {r.shape}")
    if not np.all(np.isfinite(out)) or np.any(np.linalg.eigvalsh(symmetrize(out)) < 0):
        raise ValueError(f"{name} must be finite and positive semi-definite, got {reg!r}")
    return symmetrize(out)


def _check_covariance_target(covariance_target, discretization, closed_loop_iterations) -> None:
    if covariance_target not in COVARIANCE_TARGETS:
        raise ValueError(f"covariance_target must be one of {COVARIANCE_TARGETS}, got {covariance_target!r}")
    if covariance_target != "regularized" and discretization != "exact":
        raise ValueError(f"covariance_target={covariance_target!r} needs discretization='exact', got "
                         f"{discretization!r}")
    if isinstance(closed_loop_iterations, bool) or not isinstance(closed_loop_iterations, (int, np.integer)) \
            or closed_loop_iterations < 1:
        raise ValueError(f"closed_loop_iterations must be a positive integer, got {closed_loop_iterations!r}")


def _exact_gain(ad, bd, chol, g0_full, target, m):
    """Gain ``K`` with ``F (L L^T) F^T + noise = target`` (``F = ad + bd K``) closest to the regression
    (the ``"exact"`` discretisation of the module docstring); also the per-step ``unmatched`` flags."""
    n = chol.shape[-1]
    u_full, _, _ = np.linalg.svd(bd)
    ub, un = u_full[..., :, :m], u_full[..., :, m:]
    adl = ad @ chol
    g0 = _t(ub) @ g0_full                                    # (.., m, n)
    vmat = _t(ub) @ target @ ub
    if n - m > 0:
        a = _t(un) @ adl                                     # fixed rows (.., n-m, n)
        p = _t(un) @ target @ ub                             # (.., n-m, m)
        aat = a @ _t(a)
        gpar = _t(_t(a) @ np.linalg.solve(aat, p))           # (.., m, n)
        _, _, vh = np.linalg.svd(a)
        null = _t(vh[..., n - m:, :])                        # (.., n, m)
    else:
        gpar = np.zeros_like(g0)
        null = np.broadcast_to(np.eye(n), g0.shape[:-2] + (n, n))
    wmat = symmetrize(vmat - gpar @ _t(gpar))
    wvals = np.linalg.eigvalsh(wmat)
    unmatched = wvals.min(axis=-1) < -1e-12 * np.maximum(1.0, np.abs(wvals).max(axis=-1))
    _, whalf = _psd_part(wmat)
    y0 = _t(null) @ _t(g0)                                   # regression's free part (.., m, m)
    us, _, vts = np.linalg.svd(y0 @ whalf)
    q = us @ vts                                             # orthogonal Procrustes
    ymat = q @ whalf
    g = gpar + _t(ymat) @ _t(null)                           # actuated whitened rows
    z = g - _t(ub) @ adl                                     # = (U_B^T B_d) K L
    kl = _t(np.linalg.solve(_t(chol), _t(z)))                # z L^-1
    gain = np.linalg.solve(_t(ub) @ bd, kl)
    return gain, unmatched


def _independent_inputs(bd):
    """``(B_d V_r, V_r)`` with ``V_r`` the ``r`` leading right singular vectors of ``B_d`` when its column
    rank ``r`` is below its ``m`` columns (redundant actuators), else ``(B_d, None)``; the rank must be
    the same at every step."""
    m = bd.shape[-1]
    _, s, vt = np.linalg.svd(bd)
    tol = s[..., :1] * max(bd.shape[-2:]) * np.finfo(float).eps
    ranks = np.atleast_1d((s > tol).sum(axis=-1))
    if np.all(ranks == m):
        return bd, None
    r = int(ranks.flat[0])
    if r == 0 or np.any(ranks != r):
        raise ValueError(f"the plant's B_d must have the same non-zero column rank at every step (got ranks "
                         f"{sorted(set(ranks.tolist()))} of {m}): the exact gains need its actuated directions")
    v = _t(vt[..., :r, :])                                   # (.., m, r)
    return bd @ v, v


def compute_gains(ad, bd, cd, mean_t, cov_t, mean_n, cov_n, cross, system_noise, dt,
                  regularization, discretization="exact", dmean=None, dcov_half=None,
                  a_cont=None, b_cont=None, c_cont=None, covariance_target="regularized",
                  closed_loop_iterations=3, control_noise="positive_part"):
    """Gains ``K``, feed-forward ``k`` and injected noise ``Sigma_u`` for a batch of steps.

    All arrays carry a leading batch (time) axis, or broadcast against it.

    :param ad, bd, cd: discrete plant ``(I + A dt, B dt, c dt)``: ``(..., n, n)``, ``(..., n, m)``, ``(..., n)``.
    :param mean_t, cov_t: moments of ``y_t``; ``mean_n, cov_n``: of ``y_{t+1}``.
    :param cross: ``C_t = Cov(y_t, y_{t+1})``, ``(..., n, n)``.
    :param system_noise: the plant's noise intensity ``Sigma'_u``, ``(m, m)``.
    :param regularization: ``(n, n)`` added to ``Sigma_t`` before it is inverted.
    :param discretization: ``"exact"`` or ``"continuous"`` (module docstring).
    :param dmean, dcov_half: for ``"continuous"``: ``dmu_t = dPsi mu_w`` and ``dPsi Sigma_w Psi^T``.
    :param a_cont, b_cont, c_cont: continuous-time plant for ``"continuous"``.
    :param covariance_target: ``"regularized"`` or ``"closed_loop"`` (``"exact"`` only; see
        :class:`ModelBasedController`); ``closed_loop_iterations`` fixed-point steps for the latter.
    :param control_noise: ``"positive_part"`` or ``"thesis"`` (Eq. 2.45; module docstring).
    :return: dict with ``K (..., m, n)``, ``k (..., m)``, ``noise (..., m, m)`` (injected
        intensity), ``required_noise`` (Eq. 2.43-2.44 with the regularised inverse of ``Sigma_t``;
        module docstring), ``unmatched`` (per step: the plant's
        noise exceeds what the distribution allows, so the covariance cannot be matched).
    """
    _check_covariance_target(covariance_target, discretization, closed_loop_iterations)
    if control_noise not in CONTROL_NOISE_RULES:
        raise ValueError(f"control_noise must be one of {CONTROL_NOISE_RULES}, got {control_noise!r}")
    n = cov_t.shape[-1]
    m = bd.shape[-1]
    cov_r = symmetrize(cov_t) + regularization
    try:
        chol = np.linalg.cholesky(cov_r)
    except np.linalg.LinAlgError:
        vals = np.linalg.eigvalsh(cov_r).min(axis=-1)
        bad = np.flatnonzero(np.atleast_1d(vals <= 0))
        raise ValueError(f"the state covariance Sigma_t + regularization is not positive definite at "
                         f"{bad.size} step(s) (first: {int(bad[0]) if bad.size else 0}, smallest eigenvalue "
                         f"{float(np.min(vals)):.3g}): a fixed start or an exact conditioning has zero variance "
                         "there; increase regularization") from None
    # regression F0 = C^T Sigma^-1 and its whitened form G0 = F0 L = C^T L^-T
    x = np.linalg.solve(chol, cross)            # L^-1 C
    g0_full = _t(x)                              # G0
    req_state = symmetrize(cov_n - g0_full @ _t(g0_full))   # Sigma_s dt   (Eq. 2.43)
    bd_pinv = np.linalg.pinv(bd)
    required = symmetrize(dt * bd_pinv @ req_state @ _t(bd_pinv))   # Sigma_u (Eq. 2.44)
    injected, _ = _psd_part(required - system_noise)                # Eq. 2.45 and the rule below 2.44
    if control_noise == "thesis":
        # below Eq. 2.45: "if the resulting controller noise is not positive definite ... we set the
        # control noise to zero" (semi-definite counts as definite: a zero difference injects zero anyway)
        diff = np.linalg.eigvalsh(symmetrize(required - system_noise))
        indefinite = diff.min(axis=-1) < -1e-12 * np.maximum(1.0, np.abs(diff).max(axis=-1))
        injected = np.where(indefinite[..., None, None], 0.0, injected)
    total = system_noise + injected

    if discretization == "continuous":
        b_pinv = np.linalg.pinv(b_cont)
        sigma_s = b_cont @ total @ _t(b_cont)
        mmat = dcov_half - a_cont @ cov_r - 0.5 * sigma_s               # Eq. 2.37
        gain = b_pinv @ _t(np.linalg.solve(cov_r, _t(mmat)))            # Eq. 2.38 (Sigma symmetric)
        ff = np.einsum("...ij,...j->...i", b_pinv,
                       dmean - np.einsum("...ij,...j->...i", a_cont + b_cont @ gain, mean_t) - c_cont)  # Eq. 2.40
        return {"K": gain, "k": ff, "noise": injected, "required_noise": required,
                "unmatched": np.zeros(gain.shape[:-2], dtype=bool)}
    if discretization != "exact":
        raise ValueError(f"discretization must be 'exact' or 'continuous', got {discretization!r}")

    base_target = symmetrize(cov_n - bd @ total @ _t(bd) / dt)   # F Sigma_t F^T must equal this
    b_ind, v_ind = _independent_inputs(bd)    # (redundant actuators: module docstring)

    def exact_gain(target):
        if v_ind is None:
            return _exact_gain(ad, bd, chol, g0_full, target, m)
        reduced, unmatched_r = _exact_gain(ad, b_ind, chol, g0_full, target, v_ind.shape[-1])
        return v_ind @ reduced, unmatched_r

    gain, unmatched = exact_gain(base_target)
    if covariance_target == "closed_loop":
        # the closed loop carries Sigma_t, not Sigma_t + R: ask F (Sigma_t + R) F^T for
        # Sigma_{t+1} - noise + F R F^T, a fixed point in F solved by iteration
        for _ in range(int(closed_loop_iterations)):
            f = ad + bd @ gain
            gain, unmatched = exact_gain(symmetrize(base_target + f @ regularization @ _t(f)))
    f = ad + bd @ gain
    ff = np.einsum("...ij,...j->...i", bd_pinv,
                   mean_n - np.einsum("...ij,...j->...i", f, mean_t) - cd)
    return {"K": gain, "k": ff, "noise": injected, "required_noise": required, "unmatched": unmatched}


class ModelBasedController:
    """Stochastic feedback controller reproducing a trajectory distribution (Sec. 2.4.4).

    :param distribution: a :class:`~promp_gym.core.promp.ProMP` or a blended/combined
        distribution (anything with ``joint_moments(z, z_next, speed, dt, velocity)``).
    :param dynamics: the plant, :class:`~promp_gym.core.dynamics.LinearDynamics`.
    :param horizon: number of control steps; default ``round(duration / (speed * dt))``.  A shorter
        one runs only the start of the movement (phase ``horizon speed dt / duration`` at the end), a
        longer one holds the end state (phase 1) past the movement; :class:`~promp_gym.ProMPPolicy`
        sets it to its env's episode and says when the movement and the episode differ.
    :param speed: temporal modulation factor (Eq. 2.5): ``z_t = speed * t * dt / duration``.
    :param regularization: added to ``Sigma_t`` before inverting: a scalar, a pair
        ``(position, velocity)`` of variances, or an ``(n, n)`` matrix (:func:`state_regularization`,
        which also takes a triple whose sensor entry this state does not use).  Default ``(1e-5, 1e-3)``.
    :param discretization: ``"exact"`` (default) or ``"continuous"`` (thesis Eq. 2.38/2.40
        literally; needs a ProMP).
    :param seed: seed of the controller's own generator, used by :meth:`act` when no
        ``rng`` is passed.
    :param covariance_target: ``"regularized"`` (default) or ``"closed_loop"`` (module docstring:
        what the gains map to ``Sigma_{t+1}``); ``closed_loop_iterations`` its fixed-point steps.
    :param control_noise: ``"positive_part"`` (default) or ``"thesis"``: the injected noise where
        Eq. 2.45's difference is not positive definite (module docstring).
    """

    def __init__(self, distribution, dynamics: LinearDynamics, horizon: int | None = None,
                 speed: float = 1.0, regularization=(1e-5, 1e-3), discretization: str = "exact",
                 seed: int | None = None, covariance_target: str = "regularized", closed_loop_iterations: int = 3,
                 control_noise: str = "positive_part"):
        if not isinstance(dynamics, LinearDynamics):
            raise TypeError(f"dynamics must be a LinearDynamics, got {type(dynamics).__name__}")
        if not hasattr(distribution, "joint_moments"):
            raise TypeError("distribution must be a ProMP or a blended distribution "
                            f"(with joint_moments), got {type(distribution).__name__}")
        if discretization not in ("exact", "continuous"):
            raise ValueError(f"discretization must be 'exact' or 'continuous', got {discretization!r}")
        _check_covariance_target(covariance_target, discretization, closed_loop_iterations)
        if control_noise not in CONTROL_NOISE_RULES:
            raise ValueError(f"control_noise must be one of {CONTROL_NOISE_RULES}, got {control_noise!r}")
        self.control_noise = control_noise
        if discretization == "continuous" and not hasattr(distribution, "basis_matrix"):
            raise ValueError("discretization='continuous' needs a ProMP (it uses the analytic basis derivatives)")
        n = dynamics.n_state
        if 2 * distribution.n_dof != n:
            raise ValueError(f"the distribution has {distribution.n_dof} DoFs (state size "
                             f"{2 * distribution.n_dof}) but the dynamics' state has size {n}")
        speed = positive("speed", speed)
        self.distribution, self.dynamics = distribution, dynamics
        self.rng = generator(seed, "seed")
        self.speed, self.discretization = float(speed), discretization
        self.covariance_target, self.closed_loop_iterations = covariance_target, int(closed_loop_iterations)
        self.dt = dynamics.dt
        self.duration = distribution.duration
        if horizon is None:
            horizon = int(round(self.duration / (self.speed * self.dt)))
            if horizon < 1:
                raise ValueError(f"the movement ({self.duration:g} s at speed {self.speed:g}) is shorter than half "
                                 f"a control step of {self.dt:g} s: use a smaller dt or pass horizon")
        self.horizon = count("horizon", horizon)   # (an int: 50.0 is refused, as the policy's checks expect)
        self.regularization = state_regularization(regularization, n)
        self._moments = self._precompute_moments()
        self.gains = None
        if dynamics.is_time_invariant:
            ad, bd, cd = dynamics.discrete()
            self.gains = self._gains(ad, bd, cd, slice(None))
        self._noise_chol = None
        #: whether the closed loop on the controller's own model leaves the distribution by orders of
        #: magnitude (checked for distributions the plant cannot follow exactly; see :meth:`_check_divergence`)
        self.divergent = False
        if self.gains is not None:
            self._noise_chol = self._chol(self.gains["noise"])
            self._k_gain = np.ascontiguousarray(self.gains["K"])
            self._k_ff = np.ascontiguousarray(self.gains["k"])
            self._has_noise = np.any(self._noise_chol != 0, axis=(1, 2))
            self._inv_sqrt_dt = 1.0 / np.sqrt(self.dt)
            self._check_divergence(ad, bd)

    def _check_divergence(self, ad, bd) -> None:
        """Warn when the gains make the closed loop diverge from a distribution the plant cannot follow.

        A ProMP's consecutive states are consistent with the plant: the part of ``y_{t+1} - A_d y_t``
        outside ``B_d``'s range (what no control changes) has zero variance, to round-off.  A
        per-step blend (Eq. 2.26) is not: its velocities are not the differences of its positions.
        The gains that try to match it anyway can grow without bound; with a small regularisation on
        a noise-free plant (a probe: a 2-DoF double integrator, a primitive blended into its own
        via-point conditioning, ``regularization=(1e-9, 1e-8)``) they reached 1e5 and the closed
        loop's covariance grew to 1e160 times the distribution's, with nothing flagged.  For such
        distributions (that residual above 1e-9 of the fixed directions' variance at some step) the
        closed-loop covariance (:meth:`closed_loop_covariance`) is computed once; a variance more
        than 1e3 times the distribution's (plus the regularisation), or not finite, sets
        :attr:`divergent` and warns.  ProMPs, their conditionings and products skip the check.
        """
        mo = self._moments
        u, sv, _ = np.linalg.svd(bd)
        rank = int(np.sum(sv > sv[0] * 1e-12)) if sv.size and sv[0] > 0 else 0
        fixed = u[:, rank:]
        if fixed.shape[1] == 0:
            return
        resid = mo["cov_n"] - _t(mo["cross"]) @ ad.T - ad @ mo["cross"] + ad @ mo["cov_t"] @ ad.T
        num = np.einsum("ji,tjk,kl->til", fixed, resid, fixed).trace(axis1=1, axis2=2)
        den = np.einsum("ji,tjk,kl->til", fixed, mo["cov_n"], fixed).trace(axis1=1, axis2=2)
        if not np.any(num > 1e-9 * np.maximum(den, np.finfo(float).tiny)):
            return
        with np.errstate(over="ignore", invalid="ignore"):
            p = self.closed_loop_covariance()
            got = np.einsum("tii->ti", p)
            want = np.concatenate([np.einsum("tii->ti", mo["cov_t"]), np.einsum("tii->ti", mo["cov_n"][-1:])])
            bad = ~np.isfinite(got) | (got > 1e3 * (want + np.diag(self.regularization)))
        steps = np.flatnonzero(bad.any(axis=1))
        if steps.size:
            self.divergent = True
            warnings.warn(f"the closed loop diverges from the distribution from step {int(steps[0])} on (its state "
                          f"variance exceeds the distribution's by more than 1e3 at {steps.size} of "
                          f"{self.horizon + 1} steps): the distribution's consecutive states are not ones the plant "
                          "can follow (a per-step blend, Eq. 2.26) and the gains that try grow without bound; use a "
                          "larger regularization or a distribution the plant can follow "
                          "(see closed_loop_covariance())", RuntimeWarning, stacklevel=3)

    def phases(self):
        """Phases ``z_t`` of the steps ``t = 0..horizon`` (clipped to the basis' domain)."""
        z = self.speed * self.dt * np.arange(self.horizon + 1) / self.duration
        if not getattr(self.distribution.basis, "periodic", False):
            z = np.minimum(z, 1.0)
        return z

    def _precompute_moments(self):
        z = self.phases()
        zt, zn = z[:-1], z[1:]
        n = self.dynamics.n_state
        if self.discretization == "exact":
            mean, cov = self.distribution.joint_moments(zt, zn, self.speed, self.dt, self.dynamics.velocity)
            out = {"mean_t": mean[:, :n], "mean_n": mean[:, n:], "cov_t": cov[:, :n, :n],
                   "cov_n": cov[:, n:, n:], "cross": cov[:, :n, n:]}
        else:
            p = self.distribution
            mean, cov = p.joint_moments(zt, zn, self.speed, None, "analytic")
            psi = p.basis_matrix(zt, self.speed)
            dpsi = p.basis_derivative_matrix(zt, self.speed)
            out = {"mean_t": mean[:, :n], "mean_n": mean[:, n:], "cov_t": cov[:, :n, :n],
                   "cov_n": cov[:, n:, n:], "cross": cov[:, :n, n:],
                   "dmean": dpsi @ p.weight_mean, "dcov_half": dpsi @ p.weight_cov @ _t(psi)}
        return out

    def _gains(self, ad, bd, cd, idx):
        mo = {k: v[idx] for k, v in self._moments.items()}
        extra = {}
        if self.discretization == "continuous":
            dt = self.dt
            extra = dict(dmean=mo["dmean"], dcov_half=mo["dcov_half"], a_cont=(ad - np.eye(ad.shape[-1])) / dt,
                         b_cont=bd / dt, c_cont=cd / dt)
        return compute_gains(ad, bd, cd, mo["mean_t"], mo["cov_t"], mo["mean_n"], mo["cov_n"], mo["cross"],
                             self.dynamics.system_noise, self.dt, self.regularization, self.discretization,
                             covariance_target=self.covariance_target,
                             closed_loop_iterations=self.closed_loop_iterations, control_noise=self.control_noise,
                             **extra)

    @staticmethod
    def _chol(noise):
        vals, vecs = np.linalg.eigh(noise)
        return vecs * np.sqrt(np.maximum(vals, 0.0))[..., None, :]

    def start_distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean ``(n,)`` and covariance ``(n, n)`` of the state at step 0 under the distribution."""
        return self._moments["mean_t"][0].copy(), self._moments["cov_t"][0].copy()

    def closed_loop_covariance(self, start_cov=None) -> np.ndarray:
        """State covariances ``(horizon + 1, n, n)`` of the closed loop on the controller's own model.

        ``P_{t+1} = F_t P_t F_t^T + B_d (Sigma'_u + Sigma_inj) B_d^T / dt`` (Eq. 2.29-2.30 with
        ``F_t = A_d + B_d K_t``) from ``P_0 = start_cov`` (default: the distribution's start
        covariance).  Comparing it with the distribution's ``Sigma_t`` shows what the gains
        reproduce, without sampling.  Time-invariant plants only (precomputed gains).
        """
        if self.gains is None:
            raise ValueError("closed_loop_covariance needs a time-invariant plant (precomputed gains)")
        ad, bd, _ = self.dynamics.discrete()
        n = self.dynamics.n_state
        p = self.start_distribution()[1] if start_cov is None else np.asarray(start_cov, dtype=float)
        if p.shape != (n, n):
            raise ValueError(f"start_cov must be ({n}, {n}), got shape {p.shape}")
        noise = bd @ (self.dynamics.system_noise + self.gains["noise"]) @ _t(bd) / self.dt
        out = np.empty((self.horizon + 1, n, n))
        out[0] = p
        for t in range(self.horizon):
            f = ad + bd @ self.gains["K"][t]
            out[t + 1] = symmetrize(f @ out[t] @ f.T + noise[t])
        return out

    def act(self, y, t: int, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Action for state ``y`` (``(n,)`` or batch ``(B, n)``) at step ``t`` (int or ``(B,)``).

        Steps past the horizon reuse the last step's gains.  A state of the wrong shape or with
        NaN/inf entries, and a negative or fractional step, raise ``ValueError``
        (:func:`batch_states`).
        """
        if deterministic is not False and deterministic is not True:
            deterministic = flag("deterministic", deterministic)
        y = np.asarray(y, dtype=float)
        rng = self.rng if rng is None else rng
        if (self.gains is not None and y.shape == (self.dynamics.n_state,) and isinstance(t, (int, np.integer))
                and not isinstance(t, bool) and t >= 0 and np.isfinite(y).all()):
            # single valid state, precomputed gains: the per-step path of an environment loop
            ti = min(int(t), self.horizon - 1)
            u = self._k_gain[ti] @ y
            u += self._k_ff[ti]
            if not deterministic and self._has_noise[ti]:
                u += (self._noise_chol[ti] @ rng.standard_normal(u.shape[0])) * self._inv_sqrt_dt
            return u
        yb, tb, single = batch_states(y, t, self.dynamics.n_state, self.horizon)
        if self.gains is not None:
            gk, kk, ch = self.gains["K"][tb], self.gains["k"][tb], self._noise_chol[tb]
        else:
            parts = [self._gains(*self.dynamics.discrete(yi, ti * self.dt), np.array([ti])) for yi, ti in zip(yb, tb)]
            gk = np.concatenate([p["K"] for p in parts])
            kk = np.concatenate([p["k"] for p in parts])
            ch = self._chol(np.concatenate([p["noise"] for p in parts]))
        u = np.einsum("bij,bj->bi", gk, yb) + kk
        if not deterministic and np.any(ch):
            eps = rng.standard_normal(u.shape)
            u = u + np.einsum("bij,bj->bi", ch, eps) / np.sqrt(self.dt)   # eps_u ~ N(0, Sigma_u / dt), Eq. 2.28
        return u[0] if single else u
