"""Model-free ProMPs: one distribution over states, sensor readings and actions (thesis Sec. 3.3).

:class:`ModelFreeProMP` is a ProMP over the extended state ``y_t = [q_t, qdot_t, s_t, u_t]``
(Eq. 3.1-3.14): ``d`` joint positions and their velocities, ``n_s`` sensor channels
(forces, torques; optional) and ``m`` controls, each channel family with its own
normalised Gaussian basis (``Phi`` positions, ``Z`` sensors, ``Psi`` controls, Eq. 3.13),
all driven by the same phase ``z``.  The weights are stacked
``w = [w_q (d K_q), w_s (n_s K_s), w_u (m K_u)]`` (Eq. 3.14), channel by channel.

:class:`ModelFreeController` turns it into a feedback controller without a model of
the plant (Eq. 3.18-3.25): at step ``t`` the joint Gaussian of the observable state
``ytilde_t = [q, qdot, s]`` and the action is conditioned on the measured state,
``u ~ N(K_t ytilde_t + k_t, Sigma_u)``, and a PD "correction" controller towards the
distribution's mean takes over when the state is unlikely under the distribution.

Decisions the thesis leaves open, with their reasons:

* **Learning** (Eq. 3.10-3.11).  Each demonstration is regressed channel by channel
  (positions on ``Phi``, sensor values on ``Z``, the *commanded* actions on ``Psi``;
  ridge factor ``ridge``) and the per-demonstration regressions are stacked into one
  weight vector; the weight distribution is the mean and the MAP covariance of
  :func:`~promp_gym.core.learning.weight_distribution` (the thesis' ML estimate plus
  ``prior_scale * I``, which keeps ``Sigma_w`` positive definite with fewer
  demonstrations than weights).  Velocities are not regressed: the velocity rows are
  determined by the position weights.  Record the commanded action, not the action
  the plant executed (command plus plant noise): conditioning then returns the
  demonstrator's own action noise and a linear-Gaussian demonstrator is reproduced
  exactly (``tests/control/test_model_free.py``); the executed action would add the
  plant noise a second time.
* **Velocity rows** (``velocity``).  The thesis uses the analytic derivative of the
  position basis.  A plant that integrates with explicit Euler steps,
  ``q' = q + dt qdot``, measures as velocity the forward difference of its positions,
  so ``velocity="forward"`` (default) builds the rows as ``(phi(z + zdot dt) - phi(z)) / dt``
  with the step ``dt``; ``"backward"`` suits semi-implicit Euler plants (MuJoCo),
  ``"analytic"`` is the thesis literally.  The forward rows are consistent with such a
  plant by construction (issue 4 reports a mean offset of about 0.3 standard deviations
  left by the analytic rows on an Euler plant); on the double integrator of the tests
  the two differ little (largest position offset 0.32 vs 0.27 sigma with 30
  demonstrations, 0.19 vs 0.20 with 300).
* **Conditioning** (Eq. 3.15-3.17).  ``Psi_t`` there stands for the position rows (in
  Ch. 3 ``Psi`` is the control basis); :meth:`ModelFreeProMP.condition` conditions on
  any subset of desired positions, velocities and sensor values at one phase, and the
  control weights move with them through their correlation.
* **Sensor feedback** (``sensor_feedback``).  Eq. 3.19-3.22 condition the action on the whole
  observable state ``y~`` (Eq. 3.12), sensor readings included (default).  In demonstrations the measured force
  is mostly a *consequence* of the commanded torques (statics), so its regression on them is
  not a control law; ``sensor_feedback=False`` conditions the action on ``[q, qdot]`` only
  (the sensor columns of ``K`` are zero), while the mixture's likelihood still uses the
  sensors (the correction's is that of ``[q, qdot]`` in either case, Eq. 3.25).  On box
  pushing the two differed by less than the noise of the pilot
  (``scripts/bench_box_pushing.py``), so the tasks keep the default.
* **Control noise** (Eq. 3.21).  The printed ``+`` is a sign typo (it doubles the
  variance); the conditional covariance is ``Psi Sigma_w Psi^T - K_t Phi Sigma_w Psi^T``.
  The noise is a per-step draw (the demonstrations' commanded actions are per-step
  values), not an intensity divided by ``dt`` as in the model-based controller.
* **Regularisation** (``regularization``).  From a fixed start the state covariance is
  nearly singular in the first steps; ``Sigma_yy + Lambda`` is what the gains invert
  (default ``Lambda = diag(1e-6, 1e-4, 1e-6)`` for positions, velocities, sensors), and
  the same ``Lambda`` widens the distributions the likelihoods are evaluated under.  The
  gains are *not* clipped or otherwise stabilised: recreating the demonstrated spread
  from a fixed start can need very large or even positive position feedback at early
  steps (on the tests' double integrator the position gain reaches -1500 at the start;
  with 300 demonstrations and 40 functions it turns positive at two steps), and taming
  the gains collapses the spread (issue 4, "Facts found").
* **Residual noise** ``Sigma_y`` (Eq. 3.7).  :meth:`ModelFreeProMP.fit` estimates it per
  channel as the mean squared residual of the regressions (for velocities: measured
  minus the velocity rows).  A smooth basis does not represent the step-to-step plant
  noise, so rollouts are wider than ``Phi Sigma_w Phi^T`` (and, with few basis functions,
  they can come out somewhat wider than the demonstrations too; more functions close the
  gap); the likelihoods (correction, mixture) add ``Sigma_y`` so that this expected part of
  the deviation does not count as
  "outside the distribution".  The gains do not use it (Eq. 3.22).
* **Correction** (Eq. 3.23-3.25).  ``u = sigma u_ProMP + (1 - sigma) u^C`` with
  ``sigma = 1 / (1 + exp(-l / beta - alpha))`` and ``l`` the log-likelihood of
  ``[q, qdot]`` under the state marginal of the *demonstrated* distribution
  (``reference="demonstrated"``, default: the ProMP before any conditioning, widened by
  ``Lambda + Sigma_y``).  The correction guards the region where the demonstrations make
  the learned linear controller valid; a conditioned ProMP is far narrower than the
  plant noise allows near its via-point, and measuring "outside" against it would hand
  the movement to the PD controller exactly where the conditioned gains are needed
  (with ``reference="current"`` the correction is active at 5% of the steps of the
  conditioning test instead of 1%, the rollouts' spread at the via-point grows from
  0.027 to 0.045 and q = 0.5 is missed by 0.022 instead of 0.011).  The PD term pulls towards the mean of the current (conditioned)
  distribution.  By default (``likelihood="relative"``) ``l`` is
  taken relative to the likelihood of the mean, ``l = -0.5 m^2`` with ``m`` the
  Mahalanobis distance, so that one ``(alpha, beta)`` means the same at every step
  (the absolute log-likelihood of the thesis, ``likelihood="absolute"``, drifts with
  ``log det Sigma_t``).  The defaults ``alpha = 8, beta = 1`` switch (``sigma = 0.5``) at
  ``m = sqrt(2 alpha beta) = 4``; ``sigma`` is 0.97 at ``m = 3`` and 0.01 at ``m = 5``.
  ``u^C = K_P (mu_q - q) + K_D (mu_qdot - qdot) + u_ff`` with ``u_ff`` the mean action
  (Eq. 3.24).  The noise of ``u_ProMP`` is drawn before blending.  Default gains
  ``K_P = 400, K_D = 40`` (critically damped at 20 rad/s for a unit mass): with them a
  rollout pushed 8 sigma off at t = 0.3 s is back in the band (92% of the steps after
  0.5 s inside +-2 sigma, 28% without the correction); in unperturbed rollouts the
  correction dominates at 0.2-0.3% of the steps.  The switch is a fixed Mahalanobis distance,
  so it bites deeper into the distribution the more joints there are: a Gaussian ``[q, qdot]``
  lies beyond ``m = 4`` with probability 0.03% for one joint and 4.2% for four.  On the quad-link
  task (four joints) this default contracts the reproduced joint spread to 55-71% of the
  demonstrated one while it holds the via-points; raising ``alpha`` gives back the spread and
  loses success (``scripts/diagnose_quad_link_spread.py``; numbers in the README).
"""
from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import linalg
from scipy.special import expit

from ..core.basis import Basis, GaussianBasis, basis_from_config
from ..core.learning import check_spd, fit_weights, symmetrize, weight_distribution
from ..core.checks import count as _count, flag, generator, is_number, positive as _positive
from .model_based import batch_states as _batch, state_regularization

__all__ = ["ModelFreeProMP", "ModelFreeController", "observation_regularization"]

_VELOCITY_MODES = ("analytic", "forward", "backward")
_FORMAT = "model_free_promp"


def _t(a):
    return np.swapaxes(a, -1, -2)


def _psd_root(cov):
    """Symmetric PSD part of ``cov`` (negative eigenvalues set to 0) and a square root ``R R^T = cov``."""
    vals, vecs = np.linalg.eigh(symmetrize(cov))
    vals = np.maximum(vals, 0.0)
    return (vecs * vals[..., None, :]) @ _t(vecs), vecs * np.sqrt(vals)[..., None, :]


def observation_regularization(reg, n_dof: int, n_sensor: int, name: str = "regularization") -> np.ndarray:
    """The ``(n, n)`` matrix ``Lambda`` added to the covariance of ``ytilde = [q, qdot, s]``
    (``n = 2 n_dof + n_sensor``); see :func:`~promp_gym.control.model_based.state_regularization`."""
    return state_regularization(reg, 2 * n_dof + n_sensor, n_sensor, name)


def _as_basis(spec, name, width_factor):
    if isinstance(spec, Basis):
        return spec
    if isinstance(spec, bool) or not isinstance(spec, (int, np.integer)):
        raise ValueError(f"{name} must be a number of basis functions (int >= 2) or a Basis, got {spec!r}")
    return GaussianBasis(int(spec), width_factor=width_factor)


def _demo_arrays(name, value, n_demos=None, width=None):
    """List of finite ``(T_i, width)`` float arrays from a list or an ``(N, T, width)`` array."""
    if isinstance(value, np.ndarray) and value.ndim == 3:
        value = list(value)
    if not isinstance(value, (list, tuple)):
        raise TypeError(f"{name} must be a list of (T_i, n) arrays or an (N, T, n) array, "
                        f"got {type(value).__name__}")
    if n_demos is not None and len(value) != n_demos:
        raise ValueError(f"{name} must hold one array per demonstration ({n_demos}), got {len(value)}")
    out = []
    for i, a in enumerate(value):
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            raise ValueError(f"{name}[{i}] must be a (T, n) array, got shape {a.shape}")
        if width is not None and a.shape[1] != width:
            raise ValueError(f"{name}[{i}] must have {width} columns, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}[{i}] contains NaN or inf values")
        out.append(a)
    if not out:
        raise ValueError(f"{name} is empty: give at least two demonstrations")
    return out


class ModelFreeProMP:
    """A ProMP over ``[q, qdot, s, u]`` with separate position, sensor and control bases (Eq. 3.1-3.14).

    :param n_dof: number of joints ``d`` (positions; velocities follow).
    :param n_control: number of controls ``m``.
    :param weight_mean: ``mu_w``, ``(D,)`` with ``D = d K_q + n_s K_s + m K_u``.
    :param weight_cov: ``Sigma_w``, ``(D, D)`` symmetric positive semi-definite.
    :param position_basis: basis ``phi`` of the positions (its derivative gives the velocities).
    :param control_basis: basis ``psi`` of the controls.
    :param sensor_basis: basis ``zeta`` of the sensor channels (needed when ``n_sensor > 0``).
    :param n_sensor: number of sensor channels ``n_s`` (0: no sensors).
    :param duration: nominal duration ``T`` of the movement in seconds (phase ``z = t / T``).
    :param dt: the step of the finite-difference velocity rows and the default control step.
    :param velocity: ``"forward"`` (explicit Euler plant, default), ``"backward"`` or ``"analytic"``.
    :param observation_noise: ``(2 d + n_s + m,)`` residual variances of the channels ``[q, qdot, s, u]``
        about their basis fits (what :meth:`fit` estimates; default zeros), added to the likelihoods of
        the correction switch (:class:`ModelFreeController`'s ``observation_noise=True``).
    """

    def __init__(self, n_dof: int, n_control: int, weight_mean, weight_cov, position_basis: Basis,
                 control_basis: Basis, sensor_basis: Basis | None = None, n_sensor: int = 0,
                 duration: float = 1.0, dt: float | None = 0.01, velocity: str = "forward",
                 observation_noise=None):
        self.n_dof = _count("n_dof", n_dof, 1)
        self.n_control = _count("n_control", n_control, 1)
        self.n_sensor = _count("n_sensor", n_sensor, 0)
        for name, b in (("position_basis", position_basis), ("control_basis", control_basis)):
            if not isinstance(b, Basis):
                raise TypeError(f"{name} must be a promp_gym Basis, got {type(b).__name__}")
        if self.n_sensor > 0 and not isinstance(sensor_basis, Basis):
            raise TypeError(f"sensor_basis must be a promp_gym Basis when n_sensor > 0, got "
                            f"{type(sensor_basis).__name__}")
        if self.n_sensor == 0:
            sensor_basis = None
        if any(getattr(b, "periodic", False) for b in (position_basis, control_basis, sensor_basis) if b):
            raise ValueError("model-free ProMPs are strokes: the bases must be GaussianBasis (not periodic)")
        if velocity not in _VELOCITY_MODES:
            raise ValueError(f"velocity must be one of {_VELOCITY_MODES}, got {velocity!r}")
        self.duration = _positive("duration", duration)
        if dt is not None:
            dt = _positive("dt", dt)
        elif velocity != "analytic":
            raise ValueError(f"dt must be given (the step of the velocity rows) for velocity={velocity!r}")
        self.dt, self.velocity = dt, velocity
        self.position_basis, self.control_basis, self.sensor_basis = position_basis, control_basis, sensor_basis
        dq = self.n_dof * position_basis.n_basis
        ds = self.n_sensor * (sensor_basis.n_basis if sensor_basis else 0)
        du = self.n_control * control_basis.n_basis
        self.weight_slices = {"q": slice(0, dq), "s": slice(dq, dq + ds), "u": slice(dq + ds, dq + ds + du)}
        dim = dq + ds + du
        mean = np.asarray(weight_mean, dtype=float)
        cov = np.asarray(weight_cov, dtype=float)
        if mean.shape != (dim,):   # a 2-D array is refused, not flattened in an order it may not have
            raise ValueError(f"weight_mean must have shape ({dim},) = {self.n_dof} DoFs x {position_basis.n_basis} "
                             f"+ {self.n_sensor} sensors x {sensor_basis.n_basis if sensor_basis else 0} + "
                             f"{self.n_control} controls x {control_basis.n_basis}, got {np.shape(weight_mean)}")
        if cov.shape != (dim, dim):
            raise ValueError(f"weight_cov must have shape ({dim}, {dim}), got {cov.shape}")
        if not np.all(np.isfinite(mean)) or not np.all(np.isfinite(cov)):
            raise ValueError("weight_mean and weight_cov must be finite")
        self.weight_mean = mean
        self.weight_cov = symmetrize(cov)
        nc = self.n_channels
        obs = np.zeros(nc) if observation_noise is None else np.asarray(observation_noise, dtype=float)
        if obs.shape != (nc,) or not np.all(np.isfinite(obs)) or np.any(obs < 0):
            raise ValueError(f"observation_noise must be {nc} non-negative variances (one per channel of "
                             f"[q, qdot, s, u]), got {observation_noise!r}")
        self.observation_noise = obs
        self._demonstrated = None

    @property
    def demonstrated(self) -> "ModelFreeProMP":
        """The distribution learned from the demonstrations, before any :meth:`condition` (else ``self``)."""
        return self if self._demonstrated is None else self._demonstrated

    # ------------------------------------------------------------ dimensions
    @property
    def dim(self) -> int:
        """Number of weights ``D``."""
        return self.weight_mean.shape[0]

    @property
    def n_state(self) -> int:
        """Size of the observable state ``ytilde = [q, qdot, s]``: ``2 d + n_s``."""
        return 2 * self.n_dof + self.n_sensor

    @property
    def n_channels(self) -> int:
        """Size of the extended state ``[q, qdot, s, u]``: ``2 d + n_s + m``."""
        return self.n_state + self.n_control

    def channel_slices(self) -> dict:
        """Row slices of ``q``, ``qd``, ``s`` and ``u`` in the extended state."""
        d, n = self.n_dof, self.n_state
        return {"q": slice(0, d), "qd": slice(d, 2 * d), "s": slice(2 * d, n), "u": slice(n, n + self.n_control)}

    # ----------------------------------------------------------------- basis
    def _phase_speed(self, speed):
        return _positive("speed", speed) / self.duration

    def basis_matrix(self, z, speed: float = 1.0, dt: float | None = None, check: bool = True) -> np.ndarray:
        """``Phi~_t`` of Eq. 3.13 at the phases ``z``: ``(T, 2 d + n_s + m, D)``.

        Rows: positions, velocities, sensors, controls; columns: the stacked weights (Eq. 3.14).

        :param z: phases in ``[0, 1]``, shape ``(T,)``.
        :param speed: temporal modulation (phase velocity ``speed / duration``).
        :param dt: step of the finite-difference velocity rows (default the ProMP's ``dt``).
        :param check: raise ``ValueError`` for phases outside ``[0, 1]``.
        """
        z = np.atleast_1d(np.asarray(z, dtype=float))
        if z.ndim != 1:
            raise ValueError(f"z must be a scalar or a 1-D array of phases, got shape {z.shape}")
        if check:
            self.position_basis.check_phase(z)
        zd = self._phase_speed(speed)
        dt = self.dt if dt is None else _positive("dt", dt)
        pb, d, n = self.position_basis, self.n_dof, self.n_state
        phi = pb(z, 0, check=False)
        if self.velocity == "analytic":
            vel = pb(z, 1, check=False) * zd
        elif self.velocity == "forward":
            vel = (pb(z + zd * dt, 0, check=False) - phi) / dt
        else:
            vel = (phi - pb(z - zd * dt, 0, check=False)) / dt
        out = np.zeros((len(z), self.n_channels, self.dim))
        kq = pb.n_basis
        for j in range(d):
            out[:, j, j * kq:(j + 1) * kq] = phi
            out[:, d + j, j * kq:(j + 1) * kq] = vel
        if self.n_sensor:
            zeta = self.sensor_basis(z, 0, check=False)
            ks, off = self.sensor_basis.n_basis, self.weight_slices["s"].start
            for j in range(self.n_sensor):
                out[:, 2 * d + j, off + j * ks: off + (j + 1) * ks] = zeta
        psi = self.control_basis(z, 0, check=False)
        ku, off = self.control_basis.n_basis, self.weight_slices["u"].start
        for j in range(self.n_control):
            out[:, n + j, off + j * ku: off + (j + 1) * ku] = psi
        return out

    def state_distribution(self, z, speed: float = 1.0, dt: float | None = None, check: bool = True):
        """Mean ``(T, 2 d + n_s + m)`` and covariance ``(T, n, n)`` of ``[q, qdot, s, u]`` at phases ``z``.

        ``Phi~ mu_w`` and ``Phi~ Sigma_w Phi~^T`` (Eq. 3.8 without the observation noise).
        """
        rows = self.basis_matrix(z, speed, dt, check)
        return rows @ self.weight_mean, symmetrize(rows @ self.weight_cov @ _t(rows))

    def steps(self, dt: float | None = None) -> np.ndarray:
        """Phases of the control steps ``t = 0..H`` with ``H = round(duration / dt)``."""
        dt = self.dt if dt is None else _positive("dt", dt)
        if dt is None:
            raise ValueError("dt must be given: this ProMP has no step of its own")
        h = max(1, int(round(self.duration / dt)))
        return np.arange(h + 1) / h

    # --------------------------------------------------------------- sampling
    def sample_weights(self, n: int, rng=None) -> np.ndarray:
        """``n`` weight vectors ``(n, D)`` from ``N(mu_w, Sigma_w)``."""
        n = _count("n", n, 1)
        rng = np.random.default_rng(rng)
        _, root = _psd_root(self.weight_cov)
        return self.weight_mean + rng.standard_normal((n, self.dim)) @ root.T

    def sample(self, n: int, z=None, rng=None, speed: float = 1.0) -> np.ndarray:
        """``n`` sampled trajectories of ``[q, qdot, s, u]`` at phases ``z`` (default :meth:`steps`): ``(n, T, n_ch)``."""
        z = self.steps() if z is None else z
        rows = self.basis_matrix(z, speed)
        return np.einsum("tij,nj->nti", rows, self.sample_weights(n, rng))

    # ------------------------------------------------------------ conditioning
    def condition(self, z: float, q=None, qd=None, s=None, cov=1e-6, dofs=None, sensors=None,
                  speed: float = 1.0, dt: float | None = None) -> "ModelFreeProMP":
        """Condition on desired positions, velocities and/or sensor values at phase ``z`` (Eq. 3.15-3.17).

        ``mu_w' = mu_w + L (y* - H mu_w)``, ``Sigma_w' = Sigma_w - L H Sigma_w``,
        ``L = Sigma_w H^T (Sigma* + H Sigma_w H^T)^-1``, with ``H`` the selected rows of
        ``Phi~_t`` (the thesis' ``Psi_t`` of Eq. 3.15-3.17 is the position rows).  The
        control weights change with the others through their correlation, so the
        controller steers to the new state (or force).

        :param z: phase of the desired observation (scalar in ``[0, 1]``).
        :param q: desired positions of the joints ``dofs`` (or None).
        :param qd: desired velocities of the joints ``dofs`` (or None).
        :param s: desired sensor values of the channels ``sensors`` (or None).
        :param cov: accuracy ``Sigma*``: a variance, a vector of variances or an SPD
            matrix over the observed entries in the order ``q, qd, s``.
        :param dofs: joint indices for ``q`` / ``qd`` (default all).
        :param sensors: sensor indices for ``s`` (default all).
        :return: a new :class:`ModelFreeProMP`.
        """
        try:
            z = float(np.asarray(z, dtype=float).reshape(()))
        except (TypeError, ValueError):
            raise ValueError(f"z must be a single phase in [0, 1], got {z!r}") from None
        if q is None and qd is None and s is None:
            raise ValueError("condition needs q, qd and/or s: got none of them")
        if sensors is not None and s is None:   # (it was ignored, unchecked)
            raise ValueError("sensors selects the channels of s, but s is None: give s or leave sensors out")

        def _indices(name, idx, size):
            if idx is None:
                return np.arange(size)
            a = np.atleast_1d(np.asarray(idx))
            if a.dtype.kind not in "iu" or a.size == 0 or a.min() < 0 or a.max() >= size:
                raise ValueError(f"{name} must be integer indices in [0, {size}), got {np.asarray(idx).tolist()}")
            return a

        dofs = _indices("dofs", dofs, self.n_dof)
        rows, target = [], []
        for name, val, base, idx in (("q", q, 0, dofs), ("qd", qd, self.n_dof, dofs),
                                     ("s", s, 2 * self.n_dof, None)):
            if val is None:
                continue
            if name == "s":
                if self.n_sensor == 0:
                    raise ValueError("s given but this ProMP has no sensor channels (n_sensor = 0)")
                idx = _indices("sensors", sensors, self.n_sensor)
            v = np.asarray(val, dtype=float).reshape(-1)
            if v.shape != (len(idx),):
                raise ValueError(f"{name} must have one value per conditioned {'sensor' if name == 's' else 'DoF'} "
                                 f"({len(idx)}), got shape {np.shape(val)}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite, got {v.tolist()}")
            rows.append(base + idx)
            target.append(v)
        rows, target = np.concatenate(rows), np.concatenate(target)
        m = len(rows)
        c = np.asarray(cov, dtype=float)
        if c.ndim == 0:
            if not np.isfinite(c) or c <= 0:
                raise ValueError(f"cov must be a positive variance, got {float(c)!r}")
            c = np.eye(m) * c
        elif c.ndim == 1:
            if c.shape != (m,) or not np.all(np.isfinite(c)) or np.any(c <= 0):
                raise ValueError(f"cov as variances must be {m} positive numbers, got {c.tolist()}")
            c = np.diag(c)
        else:
            if c.shape != (m, m):
                raise ValueError(f"cov must be ({m}, {m}) for {m} conditioned entries, got {c.shape}")
            c = check_spd(c, "cov")
        h = self.basis_matrix(np.array([z]), speed, dt)[0][rows]           # (m, D)
        hs = h @ self.weight_cov                                           # H Sigma_w
        innov = symmetrize(hs @ h.T + c)
        try:
            cf = linalg.cho_factor(innov, lower=True)
        except linalg.LinAlgError:
            raise ValueError("condition: Sigma* + H Sigma_w H^T is not positive definite; give a positive cov") from None
        gain_t = linalg.cho_solve(cf, hs)                                  # S^-1 H Sigma_w = L^T
        mean = self.weight_mean + gain_t.T @ (target - h @ self.weight_mean)
        new_cov = symmetrize(self.weight_cov - hs.T @ gain_t)
        out = self._replace(mean, new_cov)
        out._demonstrated = self.demonstrated
        return out

    def _replace(self, mean, cov) -> "ModelFreeProMP":
        return ModelFreeProMP(self.n_dof, self.n_control, mean, cov, self.position_basis, self.control_basis,
                              self.sensor_basis, self.n_sensor, self.duration, self.dt, self.velocity,
                              self.observation_noise)

    # ---------------------------------------------------------------- learning
    @classmethod
    def fit(cls, states, actions=None, sensors=None, dt: float | None = None, n_basis=20,
            control_basis=None, sensor_basis=None, width_factor: float = 1.0, ridge: float = 1e-12,
            prior_scale: float = 1e-6, prior_dof: float = 0.0, velocity: str = "forward") -> "ModelFreeProMP":
        """Learn the state-action(-sensor) distribution from demonstrations (Eq. 3.10-3.11).

        Demonstration ``i`` has ``T_i + 1`` states sampled every ``dt`` seconds; its sample
        ``j`` sits at the phase ``j / T_i``, for states, sensor values and actions alike
        (the action of step ``j`` is the one commanded in state ``j``).

        :param states: ``(N, T + 1, 2 d)`` array or list of ``(T_i + 1, 2 d)`` arrays of
            ``[q, qdot]`` (only ``q`` is regressed), or a
            :class:`~promp_gym.demonstrations.DemonstrationSet` (then ``actions`` and
            ``dt`` come from it, ``sensors`` may be a callable of an episode's observations).
        :param actions: ``(N, T, m)`` or list of ``(T_i, m)`` *commanded* actions
            (``T_i + 1`` rows are accepted too).
        :param sensors: ``(N, T + 1, n_s)`` or list of ``(T_i + 1, n_s)`` sensor readings
            (``T_i`` rows accepted), or None.
        :param dt: sample period in seconds.
        :param n_basis: number of position basis functions (or a :class:`Basis`).
        :param control_basis: number of control basis functions or a Basis (default as ``n_basis``).
        :param sensor_basis: number of sensor basis functions or a Basis (default as ``n_basis``).
        :param width_factor: width of the Gaussian bases built from counts
            (:class:`~promp_gym.core.basis.GaussianBasis`).
        :param ridge: ridge factor ``lambda`` of Eq. 3.10.
        :param prior_scale, prior_dof: MAP prior of the covariance (:func:`weight_distribution`).
        :param velocity: how the velocity rows are built (module docstring).
        """
        if hasattr(states, "states") and hasattr(states, "actions") and callable(states.states):
            demos = states
            if actions is not None:
                raise ValueError("actions must be None when states is a DemonstrationSet (it has its own)")
            if callable(sensors):
                sensors = [sensors(ep["observations"]) for ep in demos.episodes]
            states, actions = demos.states(), demos.actions()
            if dt is not None and not (is_number(dt) and np.isclose(float(dt), float(demos.dt), rtol=1e-9, atol=0.0)):
                # (a dt of 0.02 for a set recorded at 0.01 s fitted a 4-s primitive to 2-s episodes)
                raise ValueError(f"dt={dt!r}: the demonstrations were recorded every {demos.dt:g} s (their own dt); "
                                 "leave dt out")
            dt = demos.dt
        if actions is None:
            raise ValueError("actions must be given: the commanded actions of every demonstration")
        if dt is None:
            raise ValueError("dt must be given: the sample period of the demonstrations in seconds")
        dt = _positive("dt", dt)
        if velocity not in _VELOCITY_MODES:
            raise ValueError(f"velocity must be one of {_VELOCITY_MODES}, got {velocity!r}")
        _positive("ridge", ridge, allow_zero=True)
        xs = _demo_arrays("states", states)
        if len(xs) < 2:
            raise ValueError(f"states must hold at least 2 demonstrations to estimate a covariance, got {len(xs)}")
        width = xs[0].shape[1]
        if width % 2 or width == 0:
            raise ValueError(f"states must have 2 d columns [q, qdot], got {width}")
        for i, x in enumerate(xs):
            if x.shape[1] != width:
                raise ValueError(f"states[{i}] has {x.shape[1]} columns, states[0] has {width}")
            if x.shape[0] < 3:
                raise ValueError(f"states[{i}] must have at least 3 samples, got {x.shape[0]}")
        d = width // 2
        us = _demo_arrays("actions", actions, len(xs))
        m = us[0].shape[1]
        ss = None if sensors is None else _demo_arrays("sensors", sensors, len(xs))
        n_s = 0 if ss is None else ss[0].shape[1]
        pb = _as_basis(n_basis, "n_basis", width_factor)
        ub = _as_basis(pb.n_basis if control_basis is None else control_basis, "control_basis", width_factor)
        sb = None
        if ss is not None:
            sb = _as_basis(pb.n_basis if sensor_basis is None else sensor_basis, "sensor_basis", width_factor)
        weights, durations = [], []
        for i, x in enumerate(xs):
            n_steps = x.shape[0] - 1
            parts = [fit_weights(pb(np.arange(n_steps + 1) / n_steps), x[:, :d], ridge).reshape(-1)]
            for name, arr, basis, cols in (("sensors", ss, sb, n_s), ("actions", us, ub, m)):
                if arr is None:
                    continue
                a = arr[i]
                if a.shape[1] != cols:
                    raise ValueError(f"{name}[{i}] has {a.shape[1]} columns, {name}[0] has {cols}")
                if a.shape[0] not in (n_steps, n_steps + 1):
                    raise ValueError(f"{name}[{i}] must have {n_steps} or {n_steps + 1} rows for "
                                     f"{n_steps + 1} states, got {a.shape[0]}")
                parts.append(fit_weights(basis(np.arange(a.shape[0]) / n_steps), a, ridge).reshape(-1))
            # stacking order of Eq. 3.14: positions, sensors, controls
            weights.append(np.concatenate(parts))
            durations.append(n_steps * dt)
        w = np.array(weights)
        mean, cov = weight_distribution(w, prior_scale=prior_scale, prior_dof=prior_dof)
        out = cls(d, m, mean, cov, pb, ub, sb, n_s, float(np.mean(durations)), dt, velocity)
        out.demo_weights = w
        # Sigma_y of Eq. 3.7: the per-channel variance of what the regression does not explain
        sq, cnt = np.zeros(out.n_channels), np.zeros(out.n_channels)
        sl = out.channel_slices()
        for i, x in enumerate(xs):
            n_steps = x.shape[0] - 1
            rows = out.basis_matrix(np.arange(n_steps + 1) / n_steps, speed=out.duration / durations[i])
            fitted = rows @ w[i]
            for key, arr in (("q", x[:, :d]), ("qd", x[:, d:]), ("s", None if ss is None else ss[i]), ("u", us[i])):
                if arr is None:
                    continue
                r = arr - fitted[:len(arr), sl[key]]
                sq[sl[key]] += (r ** 2).sum(axis=0)
                cnt[sl[key]] += len(arr)
        out.observation_noise = sq / np.maximum(cnt, 1)
        return out

    # ----------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        """Settings (JSON-serialisable) and arrays (weights, ``Sigma_y``; for a conditioned ProMP also the
        demonstrated weights, which the correction's likelihood uses); :meth:`from_dict` inverts it."""
        return {"format": _FORMAT, "n_dof": self.n_dof, "n_control": self.n_control, "n_sensor": self.n_sensor,
                "position_basis": self.position_basis.config(), "control_basis": self.control_basis.config(),
                "sensor_basis": None if self.sensor_basis is None else self.sensor_basis.config(),
                "duration": self.duration, "dt": self.dt, "velocity": self.velocity,
                "weight_mean": self.weight_mean.copy(), "weight_cov": self.weight_cov.copy(),
                "observation_noise": self.observation_noise.copy(),
                **({} if self._demonstrated is None else {
                    "demonstrated_weight_mean": self._demonstrated.weight_mean.copy(),
                    "demonstrated_weight_cov": self._demonstrated.weight_cov.copy()})}

    @classmethod
    def from_dict(cls, d: dict) -> "ModelFreeProMP":
        """Rebuild from :meth:`to_dict`; ``ValueError`` names what is missing or malformed."""
        if not isinstance(d, dict):
            raise ValueError(f"d must be a dict from ModelFreeProMP.to_dict, got {type(d).__name__}")
        if d.get("format", _FORMAT) != _FORMAT:
            raise ValueError(f"d is not a model-free ProMP (format {d.get('format')!r}, expected {_FORMAT!r})")
        # every entry to_dict writes: a missing one is refused, not replaced by the constructor's default (a
        # file without its velocity mode loaded as 'forward', one without its duration as a 1-s movement)
        need = ("n_dof", "n_control", "n_sensor", "position_basis", "control_basis", "sensor_basis", "duration",
                "dt", "velocity", "weight_mean", "weight_cov", "observation_noise")
        missing = [k for k in need if k not in d]
        if missing:
            raise ValueError(f"d is missing the entries {missing}")
        sb = d["sensor_basis"]
        # the values go to the constructor as they are: its checks refuse 1.5 DoFs or a duration of True
        out = cls(d["n_dof"], d["n_control"], d["weight_mean"], d["weight_cov"],
                  basis_from_config(d["position_basis"]), basis_from_config(d["control_basis"]),
                  None if sb is None else basis_from_config(sb), d["n_sensor"], d["duration"], d["dt"],
                  d["velocity"], d["observation_noise"])
        if "demonstrated_weight_mean" in d:
            out._demonstrated = out._replace(d["demonstrated_weight_mean"], d["demonstrated_weight_cov"])
        return out

    def __repr__(self) -> str:
        return (f"ModelFreeProMP(n_dof={self.n_dof}, n_sensor={self.n_sensor}, n_control={self.n_control}, "
                f"K=({self.position_basis.n_basis}, {self.sensor_basis.n_basis if self.sensor_basis else 0}, "
                f"{self.control_basis.n_basis}), duration={self.duration:g})")


# ------------------------------------------------------------------ controller
def _gain_matrix(name, value, m, d):
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite scalar, ({d},) vector or ({m}, {d}) matrix, got {value!r}") from None
    if a.ndim == 0 or a.shape == (d,):
        if m != d:
            raise ValueError(f"{name} as a scalar or vector needs as many controls as DoFs ({m} vs {d}); "
                             f"give an ({m}, {d}) matrix")
        if np.any(a < 0):
            # a negative diagonal gain pushes away from the mean (a full matrix may couple with any sign)
            raise ValueError(f"{name} must be >= 0 as a scalar or per-DoF vector, got {value!r}")
        a = np.diag(np.broadcast_to(a, (d,)).astype(float))
    if a.shape != (m, d) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar, ({d},) vector or ({m}, {d}) matrix, got {value!r}")
    return a


def controller_tables(promp: ModelFreeProMP, z, speed: float, dt: float, regularization: np.ndarray,
                      likelihood_noise: np.ndarray | None = None, reference: ModelFreeProMP | None = None,
                      sensor_feedback: bool = True) -> dict:
    """Everything the model-free controller needs at the phases ``z``, in one vectorised pass.

    :param regularization: ``Lambda`` (``(n, n)``) added to ``Sigma_yy`` before it is inverted.
    :param likelihood_noise: ``Sigma_y`` (``(n, n)``) added on top for the likelihoods, or None.
    :param reference: the distribution the likelihoods are evaluated under (default ``promp``).
    :param sensor_feedback: condition the action on ``[q, qdot, s]`` (Eq. 3.18, default) or on
        ``[q, qdot]`` only (the sensor columns of ``K`` are zero; the mixture's likelihood
        tables, ``lik_mean`` and ``state_whiten``, still cover ``s``).
    :return: dict of per-phase arrays: ``K (T, m, n)``, ``k (T, m)``, ``noise (T, m, m)``
        (``Sigma_u``, Eq. 3.21 with the sign corrected), ``noise_root`` (``R R^T = Sigma_u``),
        ``mean_y (T, n)``, ``mean_u (T, m)`` (the feed-forward of Eq. 3.24); for the
        likelihoods ``lik_mean (T, n)``, ``state_whiten (T, n, n)`` (``L^-1`` with
        ``L L^T = Sigma_yy + Lambda + Sigma_y`` of the reference), ``state_logdet (T,)`` and
        the same two for ``[q, qdot]`` alone (``pv_whiten``, ``pv_logdet``).
    """
    mean, cov = promp.state_distribution(z, speed, dt, check=False)
    n, d2 = promp.n_state, 2 * promp.n_dof
    my, mu = mean[:, :n], mean[:, n:]
    syy = symmetrize(cov[:, :n, :n]) + regularization
    syu = cov[:, :n, n:]
    suu = cov[:, n:, n:]
    try:
        chol = np.linalg.cholesky(syy)
    except np.linalg.LinAlgError:
        raise ValueError("the state covariance Sigma_yy + regularization is not positive definite at some "
                         "step; increase `regularization`") from None
    eye = np.broadcast_to(np.eye(n), chol.shape)
    whiten = np.linalg.solve(chol, eye)                               # L^-1
    if sensor_feedback or n == d2:
        x = whiten @ syu                                              # L^-1 Sigma_yu
        gain = _t(_t(whiten) @ x)                                     # K = Sigma_uy (Sigma_yy + Lambda)^-1  (Eq. 3.22)
    else:
        # condition on [q, qdot] only: the leading block of the Cholesky factor is that block's factor
        wpv = np.linalg.solve(chol[:, :d2, :d2], np.broadcast_to(np.eye(d2), (len(chol), d2, d2)))
        x = wpv @ syu[:, :d2]
        gain = np.zeros((len(chol), promp.n_control, n))
        gain[:, :, :d2] = _t(_t(wpv) @ x)
    ff = mu - np.einsum("tij,tj->ti", gain, my)                       # k_t
    noise, root = _psd_root(suu - _t(x) @ x)                          # Sigma_u = Suu - K Syu  (Eq. 3.21, sign fixed)
    out = {"K": gain, "k": ff, "noise": noise, "noise_root": root, "mean_y": my, "mean_u": mu}
    if reference is None or reference is promp:
        lik_mean, slik = my, syy
    else:
        rmean, rcov = reference.state_distribution(z, speed, dt, check=False)
        lik_mean, slik = rmean[:, :n], symmetrize(rcov[:, :n, :n]) + regularization
    if likelihood_noise is not None:
        slik = slik + likelihood_noise
    chol_l = chol if slik is syy else np.linalg.cholesky(slik)
    pv = np.linalg.cholesky(slik[:, :d2, :d2])
    out.update({
        "lik_mean": lik_mean,
        "state_whiten": whiten if chol_l is chol else np.linalg.solve(chol_l, eye),
        "state_logdet": 2 * np.log(np.diagonal(chol_l, axis1=1, axis2=2)).sum(-1),
        "pv_whiten": np.linalg.solve(pv, np.broadcast_to(np.eye(d2), pv.shape)),
        "pv_logdet": 2 * np.log(np.diagonal(pv, axis1=1, axis2=2)).sum(-1)})
    return out


def _likelihood_noise(value, promp):
    """``Sigma_y`` of the observable state used in the likelihoods: True -> the ProMP's estimate."""
    n = promp.n_state
    if value is True:
        return np.diag(promp.observation_noise[:n])
    if value is False or value is None:
        return None
    return observation_regularization(value, promp.n_dof, promp.n_sensor, "observation_noise")


class ModelFreeController:
    """Stochastic feedback controller of a model-free ProMP (Eq. 3.18-3.25).

    At step ``t`` (phase ``z_t = clip((speed t dt + time_offset) / duration, 0, 1)``) the
    action is drawn from ``p(u_t | ytilde_t) = N(K_t ytilde_t + k_t, Sigma_u,t)`` with

    * ``K_t = Psi Sigma_w Phi^T (Phi Sigma_w Phi^T + Lambda)^-1`` (Eq. 3.22),
    * ``k_t = Psi mu_w - K_t Phi mu_w`` (the rewritten Eq. 3.20),
    * ``Sigma_u,t = Psi Sigma_w Psi^T - K_t Phi Sigma_w Psi^T`` (Eq. 3.21, sign corrected),

    ``Phi`` here being the rows of the observable state ``[q, qdot, s]`` and ``Psi`` the
    control rows; all are precomputed for every step at construction.  The correction
    controller of Eq. 3.23-3.25 is blended in by ``1 - sigma`` (module docstring).

    :param promp: the :class:`ModelFreeProMP`.
    :param dt: control step in seconds (default the ProMP's ``dt``).
    :param horizon: number of steps (default ``round(duration / (speed dt))``); later steps reuse the last.
    :param speed: temporal modulation factor (Eq. 2.5) of the state rows only.  The control rows are
        the demonstrated controls at their phase: a model-free ProMP has no model that says how the
        controls change with the tempo (for an acceleration-controlled plant they would scale by
        ``speed^2``; gravity or friction torques do not), and the thesis does not modulate model-free
        primitives in time.  The state feedback (Eq. 3.22) pulls towards the re-timed states, but the
        feed-forward keeps the demonstrated tempo: on the tests' double integrator (500 rollouts)
        the mean leaves the ProMP's by up to 1.9 and 2.0 standard deviations at ``speed`` 0.5 and 2
        (0.2 at 1).  A ``speed`` other than 1 therefore warns; demonstrate at the tempo you need.
    :param time_offset: ``b`` of Eq. 3.26 in seconds: step ``t`` uses the phase of time ``t dt + b``.
    :param regularization: ``Lambda`` added to the covariance of ``[q, qdot, s]`` before it is
        inverted: a scalar, ``(position, velocity[, sensor])`` variances or a matrix.
    :param correction: blend in the correction controller (Eq. 3.23-3.25).
    :param kp, kd: gains ``K_P``, ``K_D`` of Eq. 3.23: scalars, ``(d,)`` or ``(m, d)``.  The
        defaults (400, 40) make a critically damped unit-mass joint with ``omega = 20 rad/s``.
    :param alpha, beta: parameters of the sigmoid of Eq. 3.25 (default: switching at a
        Mahalanobis distance of 4, see the module docstring).
    :param likelihood: ``"relative"`` (default, log-likelihood relative to the mean's) or
        ``"absolute"`` (the thesis' ``log p(q, qdot)``).
    :param observation_noise: ``Sigma_y`` added for the likelihoods: True (default) the ProMP's
        residual estimate, False none, or variances / a matrix as for ``regularization``.
    :param reference: distribution of the correction's likelihood: ``"demonstrated"`` (default,
        the ProMP before conditioning) or ``"current"``.
    :param sensor_feedback: condition the action on the sensor readings too (Eq. 3.18, default)
        or on ``[q, qdot]`` only (module docstring, "Sensor feedback").
    :param seed: seed of the controller's generator, used when :meth:`act` gets no ``rng``.

    Statistics: after each :meth:`act`, :attr:`last_correction_weight` holds ``1 - sigma``
    per state; :attr:`correction_steps` counts the (state, step) pairs where it exceeded
    0.5 and :attr:`total_steps` all pairs, :attr:`correction_fraction` is their ratio
    (:meth:`reset_statistics` clears them).
    """

    def __init__(self, promp: ModelFreeProMP, dt: float | None = None, horizon: int | None = None,
                 speed: float = 1.0, time_offset: float = 0.0, regularization=(1e-6, 1e-4, 1e-6),
                 correction: bool = True, kp=400.0, kd=40.0, alpha: float = 8.0, beta: float = 1.0,
                 likelihood: str = "relative", observation_noise=True, reference: str = "demonstrated",
                 sensor_feedback: bool = True, seed: int | None = None):
        if not isinstance(promp, ModelFreeProMP):
            raise TypeError(f"promp must be a ModelFreeProMP, got {type(promp).__name__}")
        self.promp = promp
        if dt is None:
            if promp.dt is None:
                raise ValueError("dt must be given: the ProMP has no step of its own")
            dt = promp.dt
        self.dt = _positive("dt", dt)
        self.speed = _positive("speed", speed)
        if self.speed != 1.0:
            warnings.warn(f"ModelFreeController(speed={self.speed:g}) re-times the states but not the "
                          "controls, which keep the demonstrated tempo (see the speed parameter); the "
                          "reproduction will not follow the re-timed distribution", UserWarning, stacklevel=2)
        if not is_number(time_offset):   # not float(): "0.05" or True (1 s) were taken
            raise ValueError(f"time_offset must be a finite number of seconds, got {time_offset!r}")
        self.time_offset = float(time_offset)
        if horizon is None:
            horizon = max(1, int(round(promp.duration / (self.speed * self.dt))))
        self.horizon = _count("horizon", horizon, 1)
        if likelihood not in ("relative", "absolute"):
            raise ValueError(f"likelihood must be 'relative' or 'absolute', got {likelihood!r}")
        self.likelihood = likelihood
        self.correction = flag("correction", correction)
        if not is_number(alpha):
            raise ValueError(f"alpha must be a finite number, got {alpha!r}")
        self.alpha = float(alpha)
        self.beta = _positive("beta", beta)
        d, m = promp.n_dof, promp.n_control
        # the PD gains are only needed (and checked) when the correction is on
        self.kp = _gain_matrix("kp", kp, m, d) if self.correction else None
        self.kd = _gain_matrix("kd", kd, m, d) if self.correction else None
        self.regularization = observation_regularization(regularization, d, promp.n_sensor)
        self.likelihood_noise = _likelihood_noise(observation_noise, promp)
        self.rng = generator(seed, "seed")
        if reference not in ("demonstrated", "current"):
            raise ValueError(f"reference must be 'demonstrated' or 'current', got {reference!r}")
        self.reference = reference
        ref = promp.demonstrated if reference == "demonstrated" else promp
        self.sensor_feedback = flag("sensor_feedback", sensor_feedback)
        self.tables = controller_tables(promp, self.phases(), self.speed, self.dt, self.regularization,
                                        self.likelihood_noise, ref, self.sensor_feedback)
        self.gains = {"K": self.tables["K"], "k": self.tables["k"], "noise": self.tables["noise"]}
        self.last_correction_weight = None
        self.reset_statistics()

    def phases(self) -> np.ndarray:
        """Phases of the steps ``t = 0..horizon - 1``."""
        t = self.speed * self.dt * np.arange(self.horizon) + self.time_offset
        return np.clip(t / self.promp.duration, 0.0, 1.0)

    def reset_statistics(self) -> None:
        """Clear :attr:`correction_steps` and :attr:`total_steps`."""
        self.correction_steps = 0
        self.total_steps = 0

    @property
    def correction_fraction(self) -> float:
        """Fraction of the (state, step) pairs since the last reset at which the correction dominated."""
        return self.correction_steps / self.total_steps if self.total_steps else 0.0

    def correction_weight(self, y, t) -> np.ndarray:
        """``1 - sigma(q, qdot)`` of Eq. 3.25 for states ``y`` at steps ``t``: ``(B,)`` (or a float)."""
        yb, tb, single = _batch(y, t, self.promp.n_state, self.horizon, what="[q, qdot, s]")
        w = _correction_weight(self.tables, yb, tb, 2 * self.promp.n_dof, self.alpha, self.beta, self.likelihood)
        return float(w[0]) if single else w

    def act(self, y, t, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Action for the observable state ``y = [q, qdot, s]`` (``(n,)`` or ``(B, n)``) at step ``t``.

        :param t: step index, an int or one per state.  Steps past the horizon reuse the last.
        :param rng: generator of the control noise (default the controller's own).
        :param deterministic: return the conditional mean (no ``Sigma_u`` noise).
        :return: ``(m,)`` or ``(B, m)`` actions.
        """
        yb, tb, single = _batch(y, t, self.promp.n_state, self.horizon, what="[q, qdot, s]")
        u, w = _act(self.tables, yb, tb, self.rng if rng is None else rng, flag("deterministic", deterministic),
                    self.promp.n_dof, self.kp, self.kd, self.alpha, self.beta, self.likelihood, self.correction)
        self._record(w)
        return u[0] if single else u

    def _record(self, w):
        self.last_correction_weight = w
        self.correction_steps += int(np.count_nonzero(w > 0.5))
        self.total_steps += w.shape[0]


def _log_likelihood(whiten, logdet, diff, relative):
    x = np.einsum("...ij,...j->...i", whiten, diff)
    ll = -0.5 * np.einsum("...i,...i->...", x, x)
    if not relative:
        ll = ll - 0.5 * (logdet + diff.shape[-1] * math.log(2 * math.pi))
    return ll


def _correction_weight(tables, yb, tb, d2, alpha, beta, likelihood):
    diff = yb[:, :d2] - tables["lik_mean"][tb, :d2]
    ll = _log_likelihood(tables["pv_whiten"][tb], tables["pv_logdet"][tb], diff, likelihood == "relative")
    return 1.0 - expit(ll / beta + alpha)                             # 1 - sigma(q, qdot), Eq. 3.25


def _act(tables, yb, tb, rng, deterministic, d, kp, kd, alpha, beta, likelihood, correction):
    """Actions ``(B, m)`` and correction weights ``(B,)`` from per-row tables (``tables[key][tb]``)."""
    u = np.einsum("bij,bj->bi", tables["K"][tb], yb) + tables["k"][tb]       # mu_u = K y + k  (Eq. 3.20)
    if not deterministic:
        eps = rng.standard_normal(u.shape)
        u = u + np.einsum("bij,bj->bi", tables["noise_root"][tb], eps)       # u ~ N(mu_u, Sigma_u)
    if not correction:
        return u, np.zeros(yb.shape[0])
    w = _correction_weight(tables, yb, tb, 2 * d, alpha, beta, likelihood)
    if np.any(w > 0):
        mean_y = tables["mean_y"][tb]
        uc = ((mean_y[:, :d] - yb[:, :d]) @ kp.T + (mean_y[:, d:2 * d] - yb[:, d:2 * d]) @ kd.T
              + tables["mean_u"][tb])                                          # Eq. 3.23-3.24
        u = u + w[:, None] * (uc - u)
    return u, w
