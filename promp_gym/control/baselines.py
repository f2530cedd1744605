"""The comparison controllers of Table 2.2 (thesis Sec. 2.4.1, Fig. 2.2 and 2.5).

Each controller has the interface of :class:`~promp_gym.control.model_based.ModelBasedController`:
``act(y, t, rng=None, deterministic=False)`` takes a state ``y = [q, qdot]`` of shape
``(2 d,)`` or a batch ``(B, 2 d)`` and the step index ``t`` (an int or ``(B,)``) and
returns ``(d,)`` or ``(B, d)`` commanded accelerations.  Steps past the horizon reuse
the last step (the DMP's canonical system runs on instead, so it settles at its goal); a negative step is refused with a ``ValueError`` (as by the model-free
controller), not read as step 0.  All three are written for a plant integrated with explicit Euler steps,
``q' = q + dt qdot``, ``qdot' = qdot + dt u`` (the via-point task): where a controller
needs the velocity or acceleration of a reference it takes forward differences, which
is what that plant measures (see ``LinearDynamics`` ``velocity="forward"``).

:class:`DMPController`
    Discrete dynamic movement primitive (Ijspeert, Nakanishi & Schaal 2003, "Learning
    attractor landscapes for learning motor primitives", NIPS 15), in the form of
    Ijspeert et al. (2013): canonical system ``tau xdot = -alpha_x x``, transformation
    system ``tau^2 qddot = alpha_z (beta_z (g - q) - tau qdot) + f(x)`` with the forcing
    term ``f(x) = sum_i psi_i(x) w_i x / sum_i psi_i(x)``.  The forcing weights are fitted
    by regression to one trajectory (the demonstrations' mean).  Run with the measured
    state in place of the DMP's own ``(q, qdot)``, the DMP is a feedback controller with
    the constant stiffness ``K = alpha_z beta_z / tau^2`` and damping ``D = alpha_z / tau``
    -- the thesis' "DMPs use constant feedback gains to follow a single trajectory".
    ``K`` and the damping ratio are the free parameters; the thesis "empirically
    optimized the gains ... using search".  :meth:`DMPController.combine` averages DMPs
    in weight space, the combination of Fig. 2.5(b).

:class:`InverseCovarianceController`
    The heuristic of Calinon et al. (2010b, "Learning-based control strategy for safe
    human-robot interaction exploiting task and robot redundancies", IROS): track the
    mean of a trajectory distribution with a stiffness inversely proportional to its
    position covariance, ``K_t = scale * (Sigma_qq,t + reg I)^-1`` (eigenvalues capped at
    ``max_stiffness``), damping ``D_t = 2 zeta K_t^(1/2)``, plus the mean's acceleration
    as feed-forward.  ``scale`` (and ``zeta``) are searched on the true cost (Fig. 2.2(c)).

:class:`ModelFreeGaussianController`
    The "Model-Free Gaus. Ctl" row of Table 2.2 (Sec. 2.4.1): one joint Gaussian per
    time step over ``[y_t, u_t]`` estimated from demonstrated states *and actions*;
    the action is drawn from the conditional ``p(u_t | y_t)``, a linear-Gaussian
    policy ``u = K_t y + k_t + eps``, ``eps ~ N(0, Sigma_u|y,t)``.  The regularisation of
    the state covariance it inverts is its free parameter.
"""
from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from ..core.learning import symmetrize
from .model_based import batch_states as _batch, state_regularization
from ..core.checks import count as _positive_int, flag, generator, positive as _positive

__all__ = ["DMPController", "InverseCovarianceController", "ModelFreeGaussianController"]


# ----------------------------------------------------------------- helpers

def _finite_array(name, value, ndim):
    a = np.asarray(value, dtype=float)
    if a.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-dimensional array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf values")
    return a


def _euler_stable_limit(zeta: float) -> float:
    """Largest ``sqrt(k) dt`` for which ``q'' = -k q - 2 zeta sqrt(k) q'`` integrated by explicit Euler
    (``q' = q + dt v``, ``v' = v + dt u``) is stable (see :class:`InverseCovarianceController`)."""
    if zeta <= 1.0:
        return 2.0 * zeta
    return 2.0 / (zeta + np.sqrt(zeta ** 2 - 1.0))


def _forward_derivatives(positions, velocities, dt):
    """Velocities (given or forward differences) and forward-difference accelerations, ``(T+1, d)`` each."""
    if velocities is None:
        v = np.empty_like(positions)
        v[:-1] = np.diff(positions, axis=0) / dt
        v[-1] = v[-2]
    else:
        v = velocities
    a = np.zeros_like(v)
    a[:-1] = np.diff(v, axis=0) / dt
    a[-1] = a[-2]
    return v, a


# --------------------------------------------------------------------- DMP
class DMPController:
    """A discrete DMP (Ijspeert et al. 2003) fitted to one trajectory, run as a feedback controller.

    ``u = K (g - q) - D qdot + f(x_t) / tau^2`` with ``K = alpha_z beta_z / tau^2``,
    ``D = alpha_z / tau = 2 zeta sqrt(K)``, the goal ``g`` the trajectory's last position
    and ``x_t = exp(-alpha_x t dt / tau)``.  The forcing weights are the ridge regression
    of the forcing term that makes the trajectory a solution of the transformation system,
    ``f_t = tau^2 qddot_t - alpha_z (beta_z (g - q_t) - tau qdot_t)``, on the features
    ``x psi_i(x) / sum_j psi_j(x)``; so without noise the controller retraces the
    trajectory up to the regression error, and with noise it pulls back to it with the
    constant gains ``K, D``.  The amplitude scaling ``(g - q_0)`` of the forcing term,
    which only matters for changing the goal, is left out (it degenerates when the goal
    equals the start).  Past the horizon the canonical system keeps decaying, ``f -> 0``, and
    the DMP settles at its goal, the attractor property of Ijspeert's DMP (steps past the
    horizon used to reuse the last step's forcing, which held the arm off the goal).

    :param positions: ``(T + 1, d)`` reference positions at the steps ``0..T`` (e.g. the
        demonstrations' mean); a ``(T + 1,)`` array is one DoF.
    :param dt: control step in seconds; the duration is ``tau = T dt``.
    :param stiffness: ``K`` in 1/s^2 (``alpha_z beta_z / tau^2``), the same for every DoF.
    :param damping_ratio: ``zeta`` with ``D = 2 zeta sqrt(K)`` (1 = critical damping,
        Ijspeert's ``beta_z = alpha_z / 4``).
    :param velocities: ``(T + 1, d)`` reference velocities; default forward differences of
        ``positions`` (what an explicit Euler plant measures).
    :param n_basis: number of forcing-term basis functions per DoF.
    :param alpha_x: decay of the canonical system; ``x(tau) = exp(-alpha_x)``.
    :param width_factor: basis width in units of the spacing of neighbouring centres.
    :param ridge: ridge factor of the forcing-term regression (relative to the mean
        diagonal of the normal equations).
    """

    def __init__(self, positions, dt: float, stiffness: float = 400.0, damping_ratio: float = 1.0,
                 velocities=None, n_basis: int = 40, alpha_x: float = 3.0, width_factor: float = 1.5,
                 ridge: float = 1e-8):
        pos = np.asarray(positions, dtype=float)
        if pos.ndim == 1:
            pos = pos[:, None]
        if pos.ndim != 2 or pos.shape[0] < 3 or pos.shape[1] < 1:
            raise ValueError(f"positions must be a (T + 1, n_dof) array with T >= 2, got shape {np.shape(positions)}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions contains NaN or inf values")
        self.dt = _positive("dt", dt)
        self.stiffness = _positive("stiffness", stiffness)
        self.damping_ratio = _positive("damping_ratio", damping_ratio)
        self.n_basis = _positive_int("n_basis", n_basis, 2)
        self.alpha_x = _positive("alpha_x", alpha_x)
        self.width_factor = _positive("width_factor", width_factor)
        self.ridge = _positive("ridge", ridge, allow_zero=True)
        if velocities is not None:
            velocities = np.asarray(velocities, dtype=float)
            if velocities.ndim == 1:
                velocities = velocities[:, None]
            if velocities.shape != pos.shape:
                raise ValueError(f"velocities must have the shape of positions {pos.shape}, got {velocities.shape}")
            if not np.all(np.isfinite(velocities)):
                raise ValueError("velocities contains NaN or inf values")
        self.horizon = pos.shape[0] - 1
        self.n_dof = pos.shape[1]
        self.tau = self.horizon * self.dt
        self.damping = 2.0 * self.damping_ratio * np.sqrt(self.stiffness)
        self.alpha_z = self.damping * self.tau
        self.beta_z = self.stiffness * self.tau ** 2 / self.alpha_z
        self.start = pos[0].copy()
        self.goal = pos[-1].copy()
        vel, acc = _forward_derivatives(pos, velocities, self.dt)
        # centres equally spaced in time, mapped through the canonical system
        times = np.linspace(0.0, 1.0, self.n_basis)
        self.centers = np.exp(-self.alpha_x * times)
        spacing = np.abs(np.gradient(self.centers))
        self.widths = 1.0 / (2.0 * (self.width_factor * spacing) ** 2)
        feats = self.features(np.arange(self.horizon))                      # (T, K)
        target = (self.tau ** 2 * acc[:-1]
                  - self.alpha_z * (self.beta_z * (self.goal - pos[:-1]) - self.tau * vel[:-1]))  # (T, d)
        gram = feats.T @ feats
        lam = self.ridge * np.trace(gram) / self.n_basis
        self.weights = np.linalg.solve(gram + lam * np.eye(self.n_basis), feats.T @ target).T   # (d, K)
        self.reference = np.concatenate([pos, vel], axis=1)

    def phase(self, t) -> np.ndarray:
        """Canonical state ``x_t = exp(-alpha_x t dt / tau)`` at steps ``t``."""
        return np.exp(-self.alpha_x * np.asarray(t, dtype=float) * self.dt / self.tau)

    def features(self, t) -> np.ndarray:
        """Forcing-term features ``x psi_i(x) / sum_j psi_j(x)`` at steps ``t``: ``(len(t), K)``."""
        x = self.phase(np.atleast_1d(t))[:, None]
        e = -self.widths * (x - self.centers) ** 2
        psi = np.exp(e - e.max(axis=1, keepdims=True))
        return x * psi / psi.sum(axis=1, keepdims=True)

    def forcing(self, t) -> np.ndarray:
        """Forcing term ``f(x_t)``: ``(len(t), d)``."""
        return self.features(t) @ self.weights.T

    def act(self, y, t, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Commanded acceleration for state(s) ``y`` at step(s) ``t`` (deterministic; ``rng`` is unused)."""
        d = self.n_dof
        # the canonical system runs on past the horizon (x -> 0, so f -> 0 and the DMP settles at its goal)
        yb, tb, single = _batch(y, t, 2 * d, self.horizon, clip=False)
        q, qd = yb[:, :d], yb[:, d:]
        u = self.stiffness * (self.goal - q) - self.damping * qd + self.forcing(tb) / self.tau ** 2
        return u[0] if single else u

    @staticmethod
    def combine(dmps: Sequence["DMPController"], weights=None) -> "DMPController":
        """Linear combination of DMPs in weight space (Fig. 2.5(b)).

        The forcing weights, goals and starts are averaged with ``weights`` (default equal,
        normalised to sum to 1).  Because the forcing term is linear in the trajectory,
        this is the DMP of the averaged trajectory: the combination interpolates the
        primitives' mean trajectories.

        :param dmps: DMPs with the same step, horizon, DoFs, gains and basis.
        """
        dmps = list(dmps)
        if not dmps or not all(isinstance(p, DMPController) for p in dmps):
            raise ValueError("dmps must be a non-empty sequence of DMPController")
        w = np.full(len(dmps), 1.0 / len(dmps)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(dmps),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"weights must be {len(dmps)} non-negative numbers with a positive sum, got {weights!r}")
        w = w / w.sum()
        ref = dmps[0]
        keys = ("dt", "horizon", "n_dof", "stiffness", "damping_ratio", "n_basis", "alpha_x", "width_factor")
        for i, p in enumerate(dmps[1:], 1):
            if any(not np.isclose(getattr(p, k), getattr(ref, k)) for k in keys):
                raise ValueError(f"dmps[{i}] differs from dmps[0] in one of {keys}")
        out = object.__new__(DMPController)
        out.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in ref.__dict__.items()})
        out.weights = sum(wi * p.weights for wi, p in zip(w, dmps))
        out.goal = sum(wi * p.goal for wi, p in zip(w, dmps))
        out.start = sum(wi * p.start for wi, p in zip(w, dmps))
        out.reference = sum(wi * p.reference for wi, p in zip(w, dmps))
        return out


# ----------------------------------------------------- inverse covariance
class InverseCovarianceController:
    """Track a distribution's mean with stiffness inversely proportional to its variance (Calinon et al. 2010b).

    ``u_t = a_t + K_t (mu_q,t - q) + D_t (mu_qdot,t - qdot)`` with
    ``K_t = scale * (Sigma_qq,t + position_regularization I)^-1`` (eigenvalues capped at
    ``max_stiffness``), ``D_t = 2 zeta K_t^(1/2)`` and ``a_t`` the forward-difference
    acceleration of the mean (``feedforward=True``).  The position covariance of a
    trajectory distribution is small where the demonstrations agree (the via-points and
    the fixed start), so the controller is stiff there and compliant elsewhere; unlike
    the model-based controller it does not use the plant's noise or the correlation
    between time steps, so the variance it produces is not the demonstrated one
    (Fig. 2.2(c)).

    :param distribution: a ProMP (or anything with ``state_distribution(z, speed, dt,
        velocity)`` and ``duration``, e.g. a product or a blend of ProMPs).
    :param dt: control step in seconds.
    :param scale: stiffness factor in m^2/s^2 (stiffness = scale / variance); searched.
    :param damping_ratio: ``zeta``.
    :param horizon: number of steps; default ``round(duration / dt)``.
    :param position_regularization: variance added before inverting (the start state is
        fixed, so its variance is 0).
    :param max_stiffness: cap on the eigenvalues of ``K_t``; default ``1 / dt^2``.  The explicit-Euler
        closed loop of one stiffness ``k`` with damping ``2 zeta sqrt(k)`` is stable exactly when
        ``x = sqrt(k) dt`` satisfies ``x < 2 zeta`` and, for ``zeta > 1``, ``x < 2 / (zeta +
        sqrt(zeta^2 - 1))`` (the Jury conditions of ``lambda^2 - (2 - D dt) lambda + 1 - D dt + k
        dt^2``).  The default ``x = 1`` is inside for ``0.5 < zeta < 1.25`` only (marginal at 0.5:
        an error neither grows nor decays); with another ``zeta`` a step where the cap binds
        grows the error, so the constructor warns and :attr:`stable` is False.  Table 2.2's search
        (``scripts/bench_via_point.py``) keeps the default and judges such grid points by their cost
        like the others (its chosen ``zeta``, 0.64, is stable).
    :param feedforward: add the mean's acceleration (default True; without it the
        controller lags behind the mean, the "latency" the thesis sees in Fig. 2.2(c)).
    :param velocity: how the plant's velocity relates to its positions (``"forward"``
        for explicit Euler, see ``LinearDynamics``).
    """

    def __init__(self, distribution, dt: float, scale: float = 1.0, damping_ratio: float = 1.0,
                 horizon: int | None = None, position_regularization: float = 1e-5,
                 max_stiffness: float | None = None, feedforward: bool = True, velocity: str = "forward"):
        if not hasattr(distribution, "state_distribution") or not hasattr(distribution, "duration"):
            raise ValueError("distribution must be a ProMP or a combined/blended distribution "
                             f"(with state_distribution and duration), got {type(distribution).__name__}")
        self.dt = _positive("dt", dt)
        if horizon is None:
            horizon = int(round(distribution.duration / self.dt))
        self.horizon = _positive_int("horizon", horizon)
        z = np.minimum(np.arange(self.horizon + 1) * self.dt / distribution.duration, 1.0)
        mean, cov = distribution.state_distribution(z, 1.0, self.dt, velocity)
        self._init(mean, cov, scale, damping_ratio, position_regularization, max_stiffness, feedforward)

    @classmethod
    def from_moments(cls, mean, cov, dt: float, **kwargs) -> "InverseCovarianceController":
        """From per-step moments: ``mean (T + 1, 2 d)`` and ``cov (T + 1, 2 d, 2 d)`` of ``[q, qdot]``."""
        mean = _finite_array("mean", mean, 2)
        cov = _finite_array("cov", cov, 3)
        if mean.shape[0] < 2 or mean.shape[1] % 2 or cov.shape != mean.shape + mean.shape[1:]:
            raise ValueError(f"mean must be (T + 1, 2 d) and cov (T + 1, 2 d, 2 d), got {mean.shape} and {cov.shape}")
        out = object.__new__(cls)
        out.dt = _positive("dt", dt)
        out.horizon = mean.shape[0] - 1
        allowed = {"scale", "damping_ratio", "position_regularization", "max_stiffness", "feedforward"}
        bad = set(kwargs) - allowed
        if bad:
            raise ValueError(f"unknown arguments {sorted(bad)}; expected some of {sorted(allowed)}")
        args = {"scale": 1.0, "damping_ratio": 1.0, "position_regularization": 1e-5, "max_stiffness": None,
                "feedforward": True, **kwargs}
        out._init(mean, cov, args["scale"], args["damping_ratio"], args["position_regularization"],
                  args["max_stiffness"], args["feedforward"])
        return out

    def _init(self, mean, cov, scale, damping_ratio, reg, max_stiffness, feedforward):
        self.scale = _positive("scale", scale)
        self.damping_ratio = _positive("damping_ratio", damping_ratio, allow_zero=True)
        self.position_regularization = _positive("position_regularization", reg, allow_zero=True)
        self.max_stiffness = (1.0 / self.dt ** 2 if max_stiffness is None
                              else _positive("max_stiffness", max_stiffness))
        self.feedforward = flag("feedforward", feedforward)   # (bool("no") was True)
        d = mean.shape[1] // 2
        self.n_dof = d
        self.mean = mean
        cq = symmetrize(cov[:, :d, :d]) + self.position_regularization * np.eye(d)
        vals, vecs = np.linalg.eigh(cq)
        if np.any(vals <= 0):
            raise ValueError("the position covariance plus position_regularization is singular at step "
                             f"{int(np.argmax(vals.min(axis=1) <= 0))}; increase position_regularization")
        kv = np.minimum(self.scale / vals, self.max_stiffness)
        #: every step's stiffness/damping pair is inside the explicit-Euler stable region (max_stiffness)
        self.stable = bool(np.all(np.sqrt(kv.max(axis=1)) * self.dt < _euler_stable_limit(self.damping_ratio)))
        if not self.stable:
            warnings.warn(f"InverseCovarianceController: with damping_ratio={self.damping_ratio:g} the largest "
                          f"stiffness {float(kv.max()):.4g} (max_stiffness {self.max_stiffness:.4g}) is unstable "
                          f"under explicit Euler at dt={self.dt:g}: stable stiffnesses are below "
                          f"{(_euler_stable_limit(self.damping_ratio) / self.dt) ** 2:.4g} (see max_stiffness)",
                          UserWarning, stacklevel=3)
        swap = np.swapaxes(vecs, -1, -2)
        self.stiffness = (vecs * kv[:, None, :]) @ swap                         # (T+1, d, d)
        self.damping = (vecs * (2.0 * self.damping_ratio * np.sqrt(kv))[:, None, :]) @ swap
        acc = np.zeros((mean.shape[0], d))
        acc[:-1] = np.diff(mean[:, d:], axis=0) / self.dt
        self.acceleration = acc if self.feedforward else np.zeros_like(acc)

    def act(self, y, t, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Commanded acceleration for state(s) ``y`` at step(s) ``t`` (deterministic; ``rng`` is unused)."""
        d = self.n_dof
        yb, tb, single = _batch(y, t, 2 * d, self.horizon)
        err = self.mean[tb] - yb
        u = (self.acceleration[tb] + np.einsum("bij,bj->bi", self.stiffness[tb], err[:, :d])
             + np.einsum("bij,bj->bi", self.damping[tb], err[:, d:]))
        return u[0] if single else u


# ------------------------------------------------------ model-free Gaussian
class ModelFreeGaussianController:
    """A Gaussian over ``[y_t, u_t]`` per step, conditioned on the state (Table 2.2, "Model-Free Gaus. Ctl").

    With the per-step sample mean ``(m_y, m_u)`` and covariance blocks ``S_yy, S_yu, S_uu``
    of the demonstrations, the action is ``u ~ N(k_t + K_t y, Sigma_u|y,t)`` with
    ``K_t = S_uy (S_yy + Lambda)^-1``, ``k_t = m_u - K_t m_y`` and
    ``Sigma_u|y,t = S_uu - K_t S_yu`` (projected onto the PSD cone).

    :param states: ``(N, T + 1, 2 d)`` or ``(N, T, 2 d)`` demonstrated states (the first
        ``T`` steps are used).
    :param actions: ``(N, T, d)`` demonstrated (commanded) actions.
    :param regularization: ``Lambda`` added to ``S_yy``: a scalar, a ``(position,
        velocity)`` pair of variances or a ``(2 d, 2 d)`` matrix.  With a fixed start the
        state covariance of the first steps is singular, so it must be > 0 there.
    :param seed: seed of the controller's generator, used by :meth:`act` when no ``rng`` is passed.
    """

    def __init__(self, states, actions, regularization=1e-6, seed: int | None = None):
        s = _finite_array("states", states, 3)
        a = _finite_array("actions", actions, 3)
        if a.shape[0] != s.shape[0]:
            raise ValueError(f"states and actions must hold the same demonstrations: {s.shape[0]} vs {a.shape[0]}")
        if a.shape[0] < 2:
            raise ValueError(f"states/actions must hold at least 2 demonstrations, got {a.shape[0]}")
        n, horizon, d = a.shape
        if s.shape[1] not in (horizon, horizon + 1) or s.shape[2] != 2 * d:
            raise ValueError(f"states must have shape (N, T + 1, 2 d) = ({n}, {horizon + 1}, {2 * d}) for "
                             f"actions of shape {a.shape}, got {s.shape}")
        self.n_dof, self.horizon = d, horizon
        self.regularization = state_regularization(regularization, 2 * d)
        y = s[:, :horizon]
        m_y, m_u = y.mean(axis=0), a.mean(axis=0)                               # (T, 2d), (T, d)
        dy, du = y - m_y, a - m_u
        syy = np.einsum("nti,ntj->tij", dy, dy) / (n - 1)
        suy = np.einsum("nti,ntj->tij", du, dy) / (n - 1)
        suu = np.einsum("nti,ntj->tij", du, du) / (n - 1)
        self.rng = generator(seed, "seed")
        reg = symmetrize(syy) + self.regularization
        # K = S_uy reg^-1  <=>  reg K^T = S_yu
        try:
            gain = np.swapaxes(np.linalg.solve(reg, np.swapaxes(suy, -1, -2)), -1, -2)   # (T, d, 2d)
        except np.linalg.LinAlgError:
            first = int(np.argmin(np.linalg.eigvalsh(reg)[:, 0]))
            raise ValueError(f"the demonstrations' state covariance S_yy + regularization is singular (e.g. at "
                             f"step {first}: a fixed start has zero variance): increase regularization") from None
        self.gains = gain
        self.offsets = m_u - np.einsum("tij,tj->ti", gain, m_y)
        cond = symmetrize(suu - gain @ np.swapaxes(suy, -1, -2))
        vals, vecs = np.linalg.eigh(cond)
        vals = np.maximum(vals, 0.0)
        self.noise_cov = (vecs * vals[..., None, :]) @ np.swapaxes(vecs, -1, -2)
        self._noise_chol = vecs * np.sqrt(vals)[..., None, :]

    @classmethod
    def from_demonstrations(cls, demos, regularization=1e-6, seed: int | None = None) -> "ModelFreeGaussianController":
        """From a :class:`~promp_gym.demonstrations.DemonstrationSet` (episodes of equal length)."""
        if not (hasattr(demos, "states") and hasattr(demos, "actions")):
            raise ValueError("demos must be a DemonstrationSet (with states() and actions()), "
                             f"got {type(demos).__name__}")
        states, actions = demos.states(), demos.actions()
        lengths = {len(x) for x in actions}
        if len(lengths) != 1:
            raise ValueError(f"demos must all have the same number of steps, got lengths {sorted(lengths)}")
        return cls(np.stack(states), np.stack(actions), regularization, seed)

    def act(self, y, t, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Conditional mean action plus (unless ``deterministic``) a draw of the conditional noise."""
        d = self.n_dof
        yb, tb, single = _batch(y, t, 2 * d, self.horizon)
        u = np.einsum("bij,bj->bi", self.gains[tb], yb) + self.offsets[tb]
        if not flag("deterministic", deterministic):
            rng = self.rng if rng is None else rng
            u = u + np.einsum("bij,bj->bi", self._noise_chol[tb], rng.standard_normal(u.shape))
        return u[0] if single else u
