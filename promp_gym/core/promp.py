"""Probabilistic Movement Primitives (thesis Sec. 2.4.1-2.4.3).

A :class:`ProMP` is a Gaussian over the weights ``w ~ N(mu_w, Sigma_w)`` of a
linear basis-function model of ``d`` DoFs (Eq. 2.8-2.10): the state
``y_t = [q_t (d), qdot_t (d)] = Psi_t w``.  Weights are stacked DoF by DoF,
``w = [w_1 (K), ..., w_d (K)]``; ``Psi_t`` has the position rows of all DoFs first,
then their velocity rows (the state convention of DESIGN.md).

Velocity rows.  The thesis uses the analytic time derivative of the basis
(``velocity="analytic"``).  A simulator that integrates with an explicit Euler step
``q_{t+1} = q_t + dt * qdot_t`` reports as "velocity" the forward difference of the
positions, and a semi-implicit (symplectic) Euler step such as MuJoCo's reports the
backward difference; ``velocity="forward"`` / ``"backward"`` with the step ``dt``
build the velocity rows the same way, which removes an O(dt) mean offset of up to
half a standard deviation when the distribution is used for control (Sec. 2.4.4).

Operators: conditioning (Eq. 2.20-2.22), context (Eq. 2.23, :class:`ContextualProMP`),
co-activation (Eq. 2.24, :meth:`ProMP.product`), blending (Eq. 2.25-2.26, :func:`blend`).
"""
from __future__ import annotations

import math
import warnings
from typing import Callable, Sequence

import numpy as np
from scipy import linalg, optimize
from scipy.linalg import lapack

from .basis import Basis, GaussianBasis, VonMisesBasis, basis_from_config
from .checks import count, generator, is_number, positive, real_array
from .learning import (check_psd, check_spd, em_weight_distribution, fit_weights, nearest_spd, symmetrize,
                       weight_distribution)

__all__ = ["ProMP", "ContextualProMP", "BlendedDistribution", "blend"]

_VELOCITY_MODES = ("analytic", "forward", "backward")


def _width_factor(width, width_factor) -> float:
    """``width_factor`` of a fit (default 1); giving it beside ``width`` is an error, not ignored."""
    if width is not None and width_factor is not None:
        raise ValueError(f"width={width!r} and width_factor={width_factor!r}: the basis takes one of the two "
                         "(width_factor only sets the width when width is None)")
    return 1.0 if width_factor is None else width_factor


def _as_demo_list(demos, dt):
    """Return ``(list of (T_i, d) position arrays, dt)`` from any accepted demo format."""
    if hasattr(demos, "positions") and callable(demos.positions):
        pos = demos.positions()
        recorded = getattr(demos, "dt", None)
        if dt is not None and recorded is not None and is_number(dt) and not np.isclose(float(dt), float(recorded),
                                                                                          rtol=1e-9, atol=0.0):
            # a set's own step is the time between its samples: another dt stretched the movement (dt=0.02 on
            # ViaPoint-v0's 0.01-s demonstrations made a 2-s primitive, 0 % success on the 1-s task)
            raise ValueError(f"dt={dt!r}: the demonstrations were recorded every {recorded:g} s; leave dt out "
                             "(a faster or slower movement: the controller's speed)")
        dt = recorded if dt is None else dt
    else:
        pos = demos
    if isinstance(pos, np.ndarray) and pos.ndim == 3:
        pos = list(pos)
    if not isinstance(pos, (list, tuple)):
        raise TypeError(
            "demos must be a DemonstrationSet, a list of (T_i, n_dof) position arrays or a "
            f"(N, T, n_dof) array, got {type(demos).__name__}")
    out = []
    for i, y in enumerate(pos):
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2:
            raise ValueError(f"demos[{i}] must be a (T, n_dof) array, got shape {y.shape}")
        if y.shape[0] < 2:
            raise ValueError(f"demos[{i}] must have at least 2 samples, got {y.shape[0]}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"demos[{i}] contains NaN or inf values")
        out.append(y)
    if not out:
        raise ValueError("demos is empty: give at least one demonstration")
    dofs = {y.shape[1] for y in out}
    if len(dofs) > 1:
        first = out[0].shape[1]
        bad = next(i for i, y in enumerate(out) if y.shape[1] != first)
        raise ValueError(
            "demos must all have the same number of DoFs: demos[0] has "
            f"{first}, demos[{bad}] has {out[bad].shape[1]}")
    if dt is not None and (not np.isfinite(dt) or dt <= 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    return out, dt


class ProMP:
    """A multi-DoF ProMP: a Gaussian over basis weights (Eq. 2.8-2.10).

    :param basis: the single-DoF basis (shared by all DoFs).
    :param n_dof: number of DoFs ``d``.
    :param weight_mean: ``mu_w``, shape ``(d * K,)``.
    :param weight_cov: ``Sigma_w``, shape ``(d * K, d * K)``, symmetric positive definite.
    :param duration: nominal duration ``T`` in seconds; the phase speed is ``1 / T``.
    """

    def __init__(self, basis: Basis, n_dof: int, weight_mean, weight_cov, duration: float = 1.0):
        if not isinstance(basis, Basis):
            raise TypeError(f"basis must be a promp_gym Basis, got {type(basis).__name__}")
        if isinstance(n_dof, bool) or not isinstance(n_dof, (int, np.integer)) or n_dof < 1:
            raise ValueError(f"n_dof must be a positive integer, got {n_dof!r}")
        dim = int(n_dof) * basis.n_basis
        mean = np.asarray(weight_mean, dtype=float)
        cov = np.asarray(weight_cov, dtype=float)
        if mean.shape != (dim,):   # a (K, d) or (d, K) array is refused, not flattened in an order it may not have
            raise ValueError(f"weight_mean must have shape ({dim},) for {n_dof} DoFs x "
                             f"{basis.n_basis} basis functions, got {np.shape(weight_mean)}")
        if cov.shape != (dim, dim):
            raise ValueError(f"weight_cov must have shape ({dim}, {dim}), got {cov.shape}")
        if not np.all(np.isfinite(mean)) or not np.all(np.isfinite(cov)):
            raise ValueError("weight_mean and weight_cov must be finite")
        check_psd(cov, "weight_cov")
        if not is_number(duration) or duration <= 0:
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        self.basis = basis
        self.n_dof = int(n_dof)
        self.weight_mean = mean
        self.weight_cov = symmetrize(cov)
        self.duration = float(duration)

    # ------------------------------------------------------------------ basis
    @property
    def n_basis(self) -> int:
        return self.basis.n_basis

    @property
    def dim(self) -> int:
        """Number of weights ``d * K``."""
        return self.n_dof * self.basis.n_basis

    def _phase_speed(self, speed: float) -> float:
        if not is_number(speed) or speed <= 0:
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        return float(speed) / self.duration

    def _block(self, rows: np.ndarray) -> np.ndarray:
        """(T, K) single-DoF rows -> (T, d, d*K) block-diagonal rows (Eq. 2.8)."""
        t, k = rows.shape
        out = np.zeros((t, self.n_dof, self.dim))
        for j in range(self.n_dof):
            out[:, j, j * k:(j + 1) * k] = rows
        return out

    def _single_rows(self, z, speed, dt, velocity, check=True):
        """(T,K) position and velocity rows of one DoF."""
        if velocity not in _VELOCITY_MODES:
            raise ValueError(f"velocity must be one of {_VELOCITY_MODES}, got {velocity!r}")
        z = np.atleast_1d(self.basis.check_phase(z) if check else np.asarray(z, float))
        if z.ndim != 1:
            raise ValueError(f"z must be a scalar phase or a 1-D array of phases (T,), got shape {z.shape}")
        zd = self._phase_speed(speed)
        phi = self.basis(z, 0, check=False)
        if velocity == "analytic":
            vel = self.basis(z, 1, check=False) * zd
        else:
            if dt is None or not is_number(dt) or dt <= 0:
                raise ValueError(f"dt must be a positive step in seconds for velocity={velocity!r}, got {dt!r}")
            if velocity == "forward":
                vel = (self.basis(z + zd * dt, 0, check=False) - phi) / dt
            else:
                vel = (phi - self.basis(z - zd * dt, 0, check=False)) / dt
        return phi, vel

    def basis_matrix(self, z, speed: float = 1.0, dt: float | None = None,
                     velocity: str = "analytic") -> np.ndarray:
        """``Psi`` for the phases ``z``: ``(T, 2d, d*K)``, position rows then velocity rows.

        :param z: phases in ``[0, 1]`` (any real for a periodic basis), shape ``(T,)``.
        :param speed: temporal modulation; the phase velocity is ``speed / duration`` (Eq. 2.5).
        :param dt: step of the finite-difference velocity rows (``velocity != "analytic"``).
        :param velocity: ``"analytic"`` (thesis), ``"forward"`` or ``"backward"`` difference.
        """
        phi, vel = self._single_rows(z, speed, dt, velocity)
        return np.concatenate([self._block(phi), self._block(vel)], axis=1)

    def basis_derivative_matrix(self, z, speed: float = 1.0) -> np.ndarray:
        """Time derivative of the analytic ``Psi``: velocity rows then acceleration rows, ``(T, 2d, d*K)``."""
        z = np.atleast_1d(self.basis.check_phase(z))
        zd = self._phase_speed(speed)
        d = self.basis.all_derivatives(z, 2, check=False)
        return np.concatenate([self._block(d[1] * zd), self._block(d[2] * zd ** 2)], axis=1)

    def position_basis(self, z) -> np.ndarray:
        """Position rows only: ``(T, d, d*K)``."""
        z = np.atleast_1d(self.basis.check_phase(z))
        return self._block(self.basis(z, 0, check=False))

    # ---------------------------------------------------------- distributions
    def state_distribution(self, z, speed: float = 1.0, dt: float | None = None,
                           velocity: str = "analytic"):
        """Mean ``(T, 2d)`` and covariance ``(T, 2d, 2d)`` of ``y_t`` at the phases ``z`` (Eq. 2.10).

        The observation noise ``Sigma_y`` is not added (footnote 6): the distribution is
        that of the underlying smooth trajectories.
        """
        psi = self.basis_matrix(z, speed, dt, velocity)
        mean = psi @ self.weight_mean
        cov = symmetrize(psi @ self.weight_cov @ np.swapaxes(psi, -1, -2))
        return mean, cov

    def joint_moments(self, z, z_next, speed: float = 1.0, dt: float | None = None,
                      velocity: str = "analytic"):
        """Joint Gaussian of ``(y(z_t), y(z_next_t))`` for each pair (Eq. 2.41).

        ``z`` and ``z_next`` must lie in the basis's domain (for a stroke ``[0, 1]``, ``z_next`` up
        to 1e-6 past it, read at ``1 + 1e-6``); :meth:`ModelBasedController.phases` clips its
        phases to it, so the step after the last one is the end state.

        :return: mean ``(T, 4d)`` and covariance ``(T, 4d, 4d)``; the off-diagonal block
            is the cross-covariance ``C_t = Psi_t Sigma_w Psi_{t+1}^T``.
        """
        z = np.atleast_1d(np.asarray(z, dtype=float))
        z_next = np.atleast_1d(np.asarray(z_next, dtype=float))
        if z_next.shape != z.shape:
            raise ValueError(f"z_next must have the shape of z {z.shape}, got {z_next.shape}")
        if not np.all(np.isfinite(z_next)):
            raise ValueError("z_next must be finite")
        outside = (z_next < -1e-9) | (z_next > 1 + 1e-6)
        if not self.basis.periodic and np.any(outside):
            raise ValueError(f"z_next must lie in the stroke's domain [0, 1], got {z_next[outside][:3].tolist()}")
        a = self.basis_matrix(z, speed, dt, velocity)
        b = self._basis_matrix_unchecked(z_next, speed, dt, velocity)
        psi = np.concatenate([a, b], axis=1)
        return psi @ self.weight_mean, symmetrize(psi @ self.weight_cov @ np.swapaxes(psi, -1, -2))

    def _basis_matrix_unchecked(self, z, speed, dt, velocity):
        # the step after the last one may sit a hair past z = 1; the basis is defined there
        phi, vel = self._single_rows(np.minimum(z, 1.0 + 1e-6) if not self.basis.periodic else z,
                                     speed, dt, velocity, check=False)
        return np.concatenate([self._block(phi), self._block(vel)], axis=1)

    def sample_weights(self, n: int, rng=None) -> np.ndarray:
        """``n`` weight vectors ``(n, d*K)`` from ``N(mu_w, Sigma_w)``.

        ``Sigma_w`` is factored as it is (Cholesky); a singular one (conditioned exactly on a
        state) by its eigen-decomposition with negative round-off eigenvalues set to zero.  It is
        not lifted onto the SPD cone first: that floor (1e-12 of the largest eigenvalue,
        :func:`~promp_gym.core.learning.nearest_spd`) would widen a primitive conditioned more
        tightly than it (a 1e-14 via-point variance sampled at 8 times its standard deviation).

        :param rng: a ``numpy.random.Generator`` or a non-negative integer seed (None: fresh entropy).
        """
        n = count("n", n, minimum=0)
        rng = generator(rng)
        cov = symmetrize(self.weight_cov)
        try:
            factor = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            vals, vecs = np.linalg.eigh(cov)
            factor = vecs * np.sqrt(np.clip(vals, 0.0, None))
        return self.weight_mean + rng.standard_normal((n, self.dim)) @ factor.T

    def sample_trajectories(self, z, n: int, rng=None, speed: float = 1.0, dt=None,
                            velocity: str = "analytic") -> np.ndarray:
        """States of ``n`` sampled trajectories: ``(n, T, 2d)``."""
        psi = self.basis_matrix(z, speed, dt, velocity)
        w = self.sample_weights(n, rng)
        return np.einsum("tij,nj->nti", psi, w)

    # -------------------------------------------------------------- operators
    def condition(self, z: float, q=None, qd=None, cov=1e-6, dofs=None, speed: float = 1.0,
                  dt: float | None = None, velocity: str = "analytic") -> "ProMP":
        """Condition on a desired (partial) state at phase ``z`` (Eq. 2.20-2.22).

        :param z: the phase of the via-point (scalar).
        :param q: desired positions of the DoFs in ``dofs`` (or None).
        :param qd: desired velocities of the DoFs in ``dofs`` (or None).
        :param cov: accuracy ``Sigma_y^*`` of the desired observation: a variance (scalar),
            a vector of variances, or an SPD matrix over the observed entries (positions
            of ``dofs`` first, then velocities).  Default ``1e-6`` (1 mm for metres).
        :param dofs: indices of the conditioned DoFs (default: all).
        :return: a new ProMP with ``mu_w^new = mu_w + L (y* - H mu_w)`` and
            ``Sigma_w^new = Sigma_w - L H Sigma_w``, ``L = Sigma_w H^T (Sigma_y^* + H Sigma_w H^T)^-1``.
        """
        z_arr = real_array(z)
        if z_arr is None:   # True conditioned at phase 1, "0.5" at 0.5
            raise ValueError(f"z must be a phase (a real number), got {z!r}")
        if z_arr.size != 1:
            raise ValueError(f"z must be one phase (a scalar), got shape {z_arr.shape}; to pass through "
                             f"several via-points, chain the calls: p.condition(z1, ...).condition(z2, ...)")
        z = float(z_arr.reshape(()))
        if q is None and qd is None:
            raise ValueError("condition needs q and/or qd: got neither")
        if dofs is None:
            dofs, all_dofs = np.arange(self.n_dof), True
        else:
            dofs = np.atleast_1d(np.asarray(dofs))
            if dofs.dtype.kind not in "iu" or dofs.min() < 0 or dofs.max() >= self.n_dof:
                raise ValueError(f"dofs must be integer indices in [0, {self.n_dof}), got {dofs.tolist()}")
            if len(np.unique(dofs)) != len(dofs):
                raise ValueError(f"dofs must not repeat a DoF (one target per DoF), got {dofs.tolist()}")
            all_dofs = len(dofs) == self.n_dof and bool(np.all(dofs == np.arange(self.n_dof)))
        need_vel = qd is not None
        if need_vel:
            phi, vel = self._single_rows(np.array([z]), speed, dt, velocity)
            phi, vel = phi[0], vel[0]
        else:
            if velocity not in _VELOCITY_MODES:
                raise ValueError(f"velocity must be one of {_VELOCITY_MODES}, got {velocity!r}")
            self._phase_speed(speed)
            phi = self.basis.values_at(z)
        # The observation matrix H (Eq. 2.20) selects rows of the block-diagonal Psi_t
        # (Eq. 2.8): for positions the row phi_t in each conditioned DoF's block, for
        # velocities the velocity row.  It is applied blockwise instead of being built,
        # which keeps one conditioning of 7 DoFs x 15 functions well below 0.1 ms.
        k = self.basis.n_basis
        sw = self.weight_cov
        sw3 = sw.reshape(self.n_dof, k, self.dim)
        mu2 = self.weight_mean.reshape(self.n_dof, k)
        m_dof = len(dofs)
        blocks, target = [], []
        for name, val, row in (("q", q, phi), ("qd", qd, vel if need_vel else None)):
            if val is None:
                continue
            given, val = val, real_array(val)
            if val is None or val.ndim > 1:   # a (1, 1, 1) array or a bool is refused, not cast
                raise ValueError(f"{name} must be a real number or a vector of one value per conditioned DoF "
                                 f"({m_dof}), got {given!r}")
            val = val.reshape(-1)
            if val.shape != (m_dof,):
                raise ValueError(f"{name} must have one value per conditioned DoF ({m_dof}), "
                                 f"got shape {np.shape(val)}")
            if not math.isfinite(float(np.abs(val).sum())):
                raise ValueError(f"{name} must be finite, got {val.tolist()}")
            blocks.append(row)
            target.append(val - ((mu2 if all_dofs else mu2[dofs]) @ row))     # y* - H mu_w
        m = m_dof * len(blocks)
        c = real_array(cov)
        if c is None:       # cov=True was a variance of 1
            raise ValueError(f"cov must be a variance, variances or an SPD matrix of real numbers, got {cov!r}")
        if c.ndim == 0:
            if not np.isfinite(c) or c <= 0:
                raise ValueError(f"cov must be a positive variance (SPD), got {float(c)!r}")
        elif c.ndim == 1:
            if c.shape != (m,):
                raise ValueError(f"cov as variances must have shape ({m},), got {c.shape}")
            if not np.all(np.isfinite(c)) or np.any(c <= 0):
                raise ValueError(f"cov must be positive variances (SPD), got {c.tolist()}")
        else:
            if c.shape != (m, m):
                raise ValueError(f"cov must be ({m}, {m}) for {m} conditioned entries, got {c.shape}")
            c = check_spd(c, "cov")
        if len(blocks) == 1:
            hs = blocks[0] @ sw3 if all_dofs else (blocks[0] @ sw3)[dofs]      # H Sigma_w, (m, dK)
            hs3 = hs.reshape(m, self.n_dof, k)
            s = (hs3 if all_dofs else hs3[:, dofs, :]) @ blocks[0]             # H Sigma_w H^T
            resid = target[0]
        else:
            hs = np.concatenate([row @ sw3 if all_dofs else (row @ sw3)[dofs] for row in blocks])
            hs3 = hs.reshape(m, self.n_dof, k)
            if not all_dofs:
                hs3 = hs3[:, dofs, :]
            s = np.concatenate([hs3 @ row for row in blocks], axis=1)
            resid = np.concatenate(target)
        if c.ndim == 2:
            s = s + c                                                          # + Sigma_y*
        else:
            s.flat[::m + 1] += c
        chol, info = lapack.dpotrf(s, lower=1)                                 # S = R R^T
        if info == 0:
            rinv, info = lapack.dtrtri(chol, lower=1)
        if info != 0:
            raise ValueError("condition: Sigma_y* + H Sigma_w H^T is not positive definite; "
                             "give a positive cov")
        rinv = np.tril(rinv)
        v = rinv @ hs                                                          # R^-1 H Sigma_w
        mean = self.weight_mean + v.T @ (rinv @ resid)                         # Eq. 2.21: mu_w + L (y* - H mu_w)
        vtv = v.T @ v                                                          # L H Sigma_w (L: Eq. 2.22); symmetric
        new_cov = np.subtract(sw, vtv, out=vtv)                                # Eq. 2.21: Sigma_w - L H Sigma_w
        return ProMP._trusted(self.basis, self.n_dof, mean, new_cov, self.duration)

    @classmethod
    def _trusted(cls, basis, n_dof, mean, cov, duration) -> "ProMP":
        """Construct without re-validating arrays computed by the class itself."""
        out = cls.__new__(cls)
        out.basis, out.n_dof, out.weight_mean, out.weight_cov, out.duration = basis, n_dof, mean, cov, duration
        return out

    @staticmethod
    def product(promps: Sequence["ProMP"], activations=None) -> "ProMP":
        """Co-activation: the normalised product ``prod_i p_i(w)^alpha_i`` (Eq. 2.24).

        For Gaussians sharing one basis the product is Gaussian with precision
        ``sum_i alpha_i Sigma_i^-1`` and mean ``Sigma (sum_i alpha_i Sigma_i^-1 mu_i)``.
        Primitives with activation 0 drop out.  No precision is formed: the factors
        ``N(mu_i, Sigma_i / alpha_i)`` are multiplied pairwise, ``Sigma = A (A + B)^-1 B`` and
        ``mu = mu_A + A (A + B)^-1 (mu_B - mu_A)``, with one Cholesky solve of ``A + B`` each.  A
        tightly conditioned primitive (condition number 6e12) times itself came out shifted by
        0.43 standard deviations with explicit inverses, and exact this way.

        :param promps: ProMPs with the same basis, DoF count and duration.
        :param activations: ``alpha_i`` in ``[0, 1]``; default all 1.
        """
        promps = list(promps)
        if not promps or not all(isinstance(p, ProMP) for p in promps):
            raise TypeError("promps must be a non-empty sequence of ProMP")
        acts = np.ones(len(promps)) if activations is None else real_array(activations)
        if acts is None:   # strings and bools were cast ("0.5", True)
            raise ValueError(f"activations must be numbers in [0, 1], one per primitive (constant over the "
                             f"movement; time-varying activations are promp_gym.blend's), got {activations!r}")
        if acts.shape != (len(promps),):
            raise ValueError(f"activations must have one value per primitive ({len(promps)}), got {acts.shape}")
        if not np.all(np.isfinite(acts)) or np.any(acts < 0) or np.any(acts > 1) or not np.any(acts > 0):
            raise ValueError(f"activations must lie in [0, 1] with at least one > 0, got {acts.tolist()}")
        ref = promps[0]
        for i, p in enumerate(promps[1:], 1):
            if p.basis != ref.basis or p.n_dof != ref.n_dof or not np.isclose(p.duration, ref.duration):
                raise ValueError(f"primitive {i} has a different basis, DoF count or duration than primitive 0")
        mean = cov = None
        first = None
        for i, (p, a) in enumerate(zip(promps, acts)):
            if a == 0:
                continue
            try:
                linalg.cho_factor(p.weight_cov)
            except linalg.LinAlgError:
                raise ValueError(f"weight_cov of primitive {i} is not positive definite") from None
            with np.errstate(over="ignore"):
                scaled = p.weight_cov / a                 # N(mu, Sigma)^a is proportional to N(mu, Sigma / a)
            if not np.all(np.isfinite(scaled)):
                # a tiny activation (1e-310) overflowed Sigma / a, and scipy's Cholesky named no argument
                raise ValueError(f"activation {float(a):.3g} of primitive {i} is too small: weight_cov / activation "
                                 "overflows float64; use 0 to drop the primitive")
            if cov is None:
                mean, cov, first = p.weight_mean.copy(), scaled, i
                continue
            try:
                cf = linalg.cho_factor(symmetrize(cov + scaled))
            except linalg.LinAlgError:
                raise ValueError(f"the covariances of primitives {first}..{i} sum to a matrix that is not positive "
                                 "definite") from None
            mean = mean + cov @ linalg.cho_solve(cf, p.weight_mean - mean)
            cov = symmetrize(cov @ linalg.cho_solve(cf, scaled))
        return ProMP(ref.basis, ref.n_dof, mean, cov, ref.duration)

    # ---------------------------------------------------------------- learning
    @classmethod
    def fit(cls, demos, n_basis: int = 20, width: float | None = None, width_factor: float | None = None,
            basis: str = "gaussian", regularization: str = "ridge", ridge: float = 1e-12,
            jerk_weight: float | None = None, prior_scale: float = 1e-6, prior_dof: float = 0.0,
            alpha: float | None = None, dt: float | None = None) -> "ProMP":
        """Learn a ProMP from demonstrations (Alg. 1, Eq. 2.11-2.14).

        Each demonstration is aligned by its own phase ``z = t / t_end`` (Alg. 1) and
        regressed separately; the weight distribution is the MAP estimate of Eq. 2.14.

        :param demos: a :class:`~promp_gym.demonstrations.DemonstrationSet`, a list of
            ``(T_i, n_dof)`` position arrays sampled every ``dt`` seconds, or an
            ``(N, T, n_dof)`` array.
        :param n_basis: number of basis functions per DoF.
        :param width: basis width ``h`` (Eq. 2.6); default from ``width_factor``.
        :param width_factor: the width in units of the centre spacing when ``width`` is None
            (default 1; giving both is an error: one of them would be ignored).
        :param basis: ``"gaussian"`` (strokes) or ``"von_mises"`` (rhythmic).
        :param regularization: ``"ridge"`` (Eq. 2.11) or ``"jerk"`` (Eq. 2.12).
        :param ridge: ``lambda`` of Eq. 2.11, also added under the jerk penalty.
        :param jerk_weight: weight of ``Gamma^T Gamma`` in Eq. 2.12, with ``Gamma`` the
            third *time* derivative of the basis (units: position^2 per jerk^2; the thesis gives
            no value).  The default 1e-12 is a light touch: on ViaPoint-v0's demonstrations
            (20 bases) it lowers the fits' RMS jerk by about 1 % (1e-8: by two thirds, with a
            five times larger fit residual).  Table 2.2's pilot (``scripts/bench_via_point.py``)
            found the cost lowest at 1e-13 to 1e-12 and rising above, so the default stays small.
            Only with ``regularization="jerk"``: given with ``"ridge"`` it is an error (it was ignored).
        :param prior_scale, prior_dof: inverse-Wishart prior of Eq. 2.14 (``prior_scale`` is
            absolute, in the weights' squared units: scale it with data in small units,
            :func:`~promp_gym.core.learning.weight_distribution`).
        :param alpha: prior variance ``alpha I`` used when there is a single demonstration (with
            two or more it is not used: the sample covariance exists).
        :param dt: sample period of plain arrays in seconds; the duration of the ProMP is
            the mean demonstration duration, ``(samples - 1) dt`` (the phase of Alg. 1 runs from the
            first sample to the last), 1 s when ``dt`` is unknown: 101 samples at 0.01 s make 1 s,
            the states of a 100-step episode; 100 samples make 0.99 s.
        """
        ys, dt = _as_demo_list(demos, dt)
        if regularization not in ("ridge", "jerk"):
            raise ValueError(f"regularization must be 'ridge' or 'jerk', got {regularization!r}")
        if len(ys) < 2 and alpha is None:
            raise ValueError(
                f"fewer than two demonstrations ({len(ys)}) and no prior: pass alpha (> 0) for "
                "the prior covariance alpha*I (thesis footnote 2)")
        if not is_number(ridge) or ridge < 0:
            raise ValueError(f"ridge must be a number >= 0, got {ridge!r}")
        if jerk_weight is not None and regularization != "jerk":
            raise ValueError(f"jerk_weight={jerk_weight!r} weighs the jerk penalty of regularization='jerk'; with "
                             f"regularization={regularization!r} it would be ignored: pass regularization='jerk' "
                             "or leave jerk_weight out")
        jerk_weight = 1e-12 if jerk_weight is None else jerk_weight
        if not is_number(jerk_weight) or jerk_weight < 0:
            raise ValueError(f"jerk_weight must be a number >= 0, got {jerk_weight!r}")
        width_factor = _width_factor(width, width_factor)
        if dt is not None and (not is_number(dt) or dt <= 0):
            raise ValueError(f"dt must be a positive number of seconds or None, got {dt!r}")
        kinds = {"gaussian": GaussianBasis, "von_mises": VonMisesBasis}
        if basis not in kinds:
            raise ValueError(f"basis must be one of {sorted(kinds)}, got {basis!r}")
        b = kinds[basis](n_basis, width=width, width_factor=width_factor)
        durations = [(len(y) - 1) * dt if dt is not None else 1.0 for y in ys]
        shortest = min(len(y) for y in ys)
        if shortest < b.n_basis and regularization == "ridge":
            warnings.warn(f"a demonstration has {shortest} samples for {b.n_basis} basis functions: its ridge fit is "
                          f"underdetermined, so between the samples the weights are set by the ridge penalty alone; "
                          f"use fewer basis functions or regularization='jerk'", UserWarning, stacklevel=2)
        weights = []
        for y, dur in zip(ys, durations):
            z = np.linspace(0.0, 1.0, len(y))
            derivs = b.all_derivatives(z, 3)
            jerk = derivs[3] / dur ** 3 if regularization == "jerk" else None
            weights.append(fit_weights(derivs[0], y, ridge=ridge, jerk=jerk,
                                       jerk_weight=jerk_weight if regularization == "jerk" else 0.0
                                       ).reshape(-1))
        mean, cov = weight_distribution(np.array(weights), prior_scale=prior_scale,
                                        prior_dof=prior_dof, alpha=alpha)
        promp = cls(b, ys[0].shape[1], mean, cov, float(np.mean(durations)))
        promp.demo_weights = np.array(weights)
        return promp

    @classmethod
    def fit_periodic(cls, trajectory, dt: float, n_basis: int = 10, width: float | None = None,
                     width_factor: float | None = None, period: float | None = None, n_segments: int | None = None,
                     segment_length=(0.3, 0.7), ridge: float = 1e-2, obs_noise: float | None = None,
                     max_iter: int = 200, tol: float = 1e-6, seed=None, max_harmonic: int = 4,
                     prior_scale: float = 1e-9) -> "ProMP":
        """Learn a rhythmic ProMP from one trajectory of several periods (Alg. 2, Eq. 2.15-2.19).

        Alg. 2: the base frequency by FFT, the periodic phase ``z = mod(t f, 1)``, a random split
        into ``n_segments`` (possibly overlapping) segments shorter than a period, an initial guess
        by ridge regression (Alg. 1), then EM over the segments' latent weights
        (:func:`~promp_gym.core.learning.em_weight_distribution`).  The basis is the von Mises
        basis (Eq. 2.6 right) and the ProMP's duration is the period, so ``z`` in ``[0, 1)`` is one
        period and phases beyond 1 repeat it.

        Decisions the thesis leaves open, each a parameter:

        * the frequency: the peak of the Hann-windowed power spectrum summed over the DoFs (mean
          removed, the zero-frequency bin excluded), refined by a parabola through the log power of
          the peak bin and its neighbours; the peak need not be the base frequency (a figure
          eight whose faster DoF has the larger amplitude peaks at twice it), so of the peak
          frequency divided by ``m = 1 .. max_harmonic`` (default 4; keeping at least two
          periods) the base frequency is the highest whose periodic fit of the whole trajectory
          leaves a squared residual within twice the least of them, once some division leaves
          less than a quarter of the peak's own (the movement is then not periodic at the peak
          frequency); then, within one bin of that, the frequency whose
          periodic basis fits the whole trajectory with the least squared residual (bounded
          scalar search): an error of 5e-5 of the period drifts the phase by 2 % over 400 periods,
          which moved the learned mean by 0.45 of its standard deviation in the test; ``period``
          (s) skips the estimate.  Limits: a base frequency much weaker than a harmonic and not
          well above the noise is taken for noise (a probe: amplitude 0.06 beside a unit second
          harmonic, noise std 0.02, gave half the period), and one below the peak over
          ``max_harmonic`` is out of reach; check ``fit_info["period"]`` and pass ``period``;
        * the segments: ``n_segments`` (default: two per period in the trajectory, at least 10)
          of uniformly random length between ``segment_length`` = (0.3, 0.7) periods, starting
          uniformly at random, from ``default_rng(seed)``; a segment may straddle two periods, so
          the trajectory is taken to be continuous across them (independent weights per period
          that jump at the boundaries, the thesis's generative model read literally, widen
          ``Sigma_w`` there);
        * the initial guess: the mean is the ridge fit of the whole trajectory (well posed: it
          covers the period many times), the covariance Eq. 2.14 over ridge fits of the single
          segments with ``ridge`` = 1e-2 (a segment covers only part of the period, so a smaller
          penalty lets the weights of the basis functions it does not reach run off);
        * EM: observation noise ``obs_noise`` (variance per sample), at most ``max_iter``
          iterations, stopping when the log-likelihood gains less than ``tol`` (relative).  The
          default (None) estimates it from the data: the residual variance of separate ridge fits
          of every whole period (each period's own weights, so the variation between periods, which
          belongs to ``Sigma_w``, is not counted as noise), divided by the residual degrees of
          freedom, pooled over the DoFs, with a floor of 1e-10 times the trajectory's variance.  A
          fixed tiny value lets EM fit the noise: each segment covers part of the period, and the
          weights of the basis functions it barely reaches run off (sine and cosine, 20 s, period
          1.3 s, noise std 0.05: with ``obs_noise=1e-6`` the mean was off by up to 57 and the std
          reached 338; with the estimate the mean is right to 0.006 and the std 0.015,
          ``tests/core/test_promp.py -k periodic_noisy``); ``prior_scale`` (default 1e-9) is the
          variance EM adds to ``Sigma_w`` at every M-step (Eq. 2.19 with a weak prior, as Eq. 2.14):
          absolute, in the weights' squared units, so scale it with data in small units.  The
          projection onto SPD matrices also floors the eigenvalues at 1e-12 (absolute below unit
          scale, :func:`~promp_gym.core.learning.nearest_spd`), so for amplitudes far below 1e-3
          rescale the data instead (a clean sine of amplitude 1e-6: a std of 16 amplitudes under
          the default, 0.5 with ``prior_scale=1e-21``).

        :param trajectory: ``(T, n_dof)`` (or ``(T,)``) positions sampled every ``dt`` seconds,
            covering at least two periods.  A drift or trend is not removed: the model is
            periodic, so detrend first if the movement wanders.
        :return: the ProMP; ``fit_info`` holds the period, the frequency, the segments' starts
            and lengths (samples), EM's log-likelihoods and whether EM converged (``converged``;
            a ``UserWarning`` says when it stopped at ``max_iter`` instead).
        """
        if hasattr(trajectory, "positions") and callable(trajectory.positions):
            raise TypeError("trajectory must be one (T, n_dof) array of several periods, got a "
                            f"{type(trajectory).__name__}; pass e.g. demos.positions()[0]")
        try:
            y = np.asarray(trajectory, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"trajectory must be a (T, n_dof) array of numbers, got {type(trajectory).__name__}") from None
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[0] < 8:
            raise ValueError(f"trajectory must be a (T, n_dof) array with T >= 8, got shape {np.shape(trajectory)}")
        if not np.all(np.isfinite(y)):
            raise ValueError("trajectory contains NaN or inf values")
        dt = positive("dt", dt)
        max_iter = count("max_iter", max_iter)   # (0 would return the initial guess as the fit)
        max_harmonic = count("max_harmonic", max_harmonic)
        if not is_number(tol) or tol < 0:
            raise ValueError(f"tol must be a number >= 0, got {tol!r}")
        if not is_number(ridge) or ridge < 0:
            raise ValueError(f"ridge must be a number >= 0, got {ridge!r}")
        lo, hi = (float(v) for v in segment_length)
        if not 0 < lo <= hi < 1:
            raise ValueError(f"segment_length must be (lo, hi) fractions of a period with 0 < lo <= hi < 1, "
                             f"got {segment_length!r}")
        n_t, d = y.shape
        b = VonMisesBasis(n_basis, width=width, width_factor=_width_factor(width, width_factor))
        if period is None:
            centred = (y - y.mean(axis=0)) * np.hanning(n_t)[:, None]
            power = (np.abs(np.fft.rfft(centred, axis=0)) ** 2).sum(axis=1)
            if power.size < 3 or not np.any(power[1:] > 0):
                raise ValueError("trajectory has no periodic content to estimate the frequency from; pass period")
            k = int(np.argmax(power[1:])) + 1
            shift = 0.0
            if 1 < k < power.size - 1 and np.all(power[k - 1:k + 2] > 0):
                left, mid, right = np.log(power[k - 1:k + 2])
                den = left - 2 * mid + right
                shift = 0.5 * (left - right) / den if den < 0 else 0.0
            bin_width = 1.0 / (n_t * dt)
            coarse = (k + shift) * bin_width
            times = np.arange(n_t) * dt

            def residual(f):
                phi = b(np.mod(times * f, 1.0))
                return float(np.sum((y - phi @ fit_weights(phi, y, ridge=ridge).T) ** 2))

            # the peak may be a harmonic of the base frequency (docstring)
            divisors = [m for m in range(1, max_harmonic + 1) if n_t * dt * coarse / m >= 2] or [1]
            fits = np.array([residual(coarse / m) for m in divisors])
            if fits.min() < 0.25 * fits[0]:
                m = divisors[int(np.flatnonzero(fits <= 2 * fits.min())[0])]
                coarse, bin_width = coarse / m, bin_width / m
            # refine within one bin: the frequency whose periodic basis fits the whole trajectory best
            # (a phase drift of a small fraction of a period over many periods biases the shape)
            lo_f, hi_f = max(coarse - bin_width, 0.5 * coarse), coarse + bin_width
            frequency = float(optimize.minimize_scalar(residual, bounds=(lo_f, hi_f), method="bounded",
                                                       options={"xatol": 1e-9 * coarse}).x)
            period = 1.0 / frequency
        else:
            if isinstance(period, bool) or not np.isfinite(period) or period <= 0:
                raise ValueError(f"period must be a positive number of seconds, got {period!r}")
            period = float(period)
            frequency = 1.0 / period
        n_periods = n_t * dt / period
        if n_periods < 2:
            raise ValueError(f"the trajectory covers {n_periods:.2f} periods of {period:.4g} s; Alg. 2 needs at least two")
        per = period / dt                              # samples per period
        min_len, max_len = max(2, int(round(lo * per))), max(2, int(round(hi * per)))
        if n_segments is None:
            n_segments = max(10, int(round(2 * n_periods)))
        count("n_segments", n_segments, minimum=2)
        z = np.mod(np.arange(n_t) * dt / period, 1.0)
        phi_all = b(z)
        rng = generator(seed, "seed")
        lengths = rng.integers(min_len, max_len + 1, size=int(n_segments))
        starts = np.array([rng.integers(0, n_t - n + 1) for n in lengths])
        mean0 = fit_weights(phi_all, y, ridge=ridge).reshape(-1)
        if obs_noise is None:
            obs_noise = _periodic_noise_variance(phi_all, y, per, ridge)
        elif not is_number(obs_noise) or obs_noise <= 0:
            raise ValueError(f"obs_noise must be a positive variance or None (estimate it), got {obs_noise!r}")
        seg_w, phis, ys = [], [], []
        eye = np.eye(d)
        for s0, n in zip(starts, lengths):
            phi, seg = phi_all[s0:s0 + n], y[s0:s0 + n]
            seg_w.append(fit_weights(phi, seg, ridge=ridge).reshape(-1))
            phis.append(np.kron(eye, phi))             # block-diagonal Psi_i (Eq. 2.8), DoF-major weights
            ys.append(seg.T.reshape(-1))
        _, cov0 = weight_distribution(np.array(seg_w))
        mean, cov, ll = em_weight_distribution(phis, ys, mean0, cov0, obs_noise=obs_noise, max_iter=max_iter, tol=tol,
                                               prior_scale=prior_scale)
        converged = len(ll) > 1 and abs(ll[-1] - ll[-2]) < tol * max(1.0, abs(ll[-2]))   # (EM's own stopping rule)
        if not converged:
            warnings.warn(f"EM stopped at max_iter={max_iter} with the log-likelihood still gaining more than tol={tol} "
                          f"per iteration (last gain {ll[-1] - ll[-2] if len(ll) > 1 else float('nan'):.3g}); raise "
                          f"max_iter for the converged fit", UserWarning, stacklevel=2)
        promp = cls(b, d, mean, cov, period)
        promp.fit_info = {"period": period, "frequency": frequency, "n_periods": n_periods,
                          "obs_noise": float(obs_noise), "segment_starts": starts.tolist(),
                          "segment_lengths": lengths.tolist(), "log_likelihoods": ll.tolist(), "iterations": int(len(ll)),
                          "converged": bool(converged)}
        return promp

    # ---------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        """Arrays and settings that :meth:`from_dict` turns back into this ProMP."""
        return {"basis": self.basis.config(), "n_dof": self.n_dof, "duration": self.duration,
                "weight_mean": self.weight_mean, "weight_cov": self.weight_cov}

    @classmethod
    def from_dict(cls, d: dict) -> "ProMP":
        """The ProMP of :meth:`to_dict`'s dictionary (``basis``, ``n_dof``, ``weight_mean``,
        ``weight_cov``, ``duration``); a missing key raises ``ValueError`` naming it."""
        if not isinstance(d, dict):
            raise TypeError(f"d must be a dict as ProMP.to_dict() returns, got {type(d).__name__}")
        missing = [k for k in ("basis", "n_dof", "weight_mean", "weight_cov", "duration") if k not in d]
        if missing:
            raise ValueError(f"not a ProMP dictionary (ProMP.to_dict()): missing {', '.join(missing)}")
        # as they are: the constructor's checks refuse n_dof=1.9 or duration=True (int()/float() took them)
        return cls(basis_from_config(d["basis"]), d["n_dof"], d["weight_mean"], d["weight_cov"], d["duration"])

    def __repr__(self) -> str:
        return f"ProMP(n_dof={self.n_dof}, basis={self.basis!r}, duration={self.duration:g})"


def _periodic_noise_variance(phi_all: np.ndarray, y: np.ndarray, samples_per_period: float, ridge: float) -> float:
    """Observation-noise variance of a rhythmic trajectory (:meth:`ProMP.fit_periodic`): the pooled
    residual variance of ridge fits of each whole period on its own, over the residual degrees of
    freedom; at least 1e-10 times the trajectory's variance."""
    n_t, d = y.shape
    k = phi_all.shape[1]
    per = int(np.floor(samples_per_period))
    rss, dof = 0.0, 0
    for s0 in range(0, n_t - per + 1, per):
        phi, seg = phi_all[s0:s0 + per], y[s0:s0 + per]
        w = fit_weights(phi, seg, ridge=ridge)
        rss += float(np.sum((seg - phi @ w.T) ** 2))
        dof += d * max(per - k, 1)
    floor = 1e-10 * max(float(np.var(y)), 1e-300)
    return max(rss / max(dof, 1), floor)


class ContextualProMP:
    """Adaptation to task parameters ``s`` by a linear map to the mean weights (Eq. 2.23).

    ``w | s ~ N(O s + o, Sigma_w)``; ``{O, o}`` are learned by ridge regression of the
    demonstrations' weights on their contexts and ``Sigma_w`` is the MAP covariance of
    the residuals.

    The constructor keeps ``weight_cov`` as given (symmetrised; it must be positive semi-definite),
    as :class:`ProMP` does, so a saved and loaded primitive is the same bit for bit; :meth:`fit`
    projects its estimate onto the SPD cone (Higham).  Until this release the constructor projected
    every covariance it was given; the callers whose numbers are documented (the hockey refinement,
    ``promp_gym.experiments.hockey_rl`` and ``promp_gym.rl.refine``) project explicitly, since a
    round-off change there changes their outcome (README, robot hockey).
    """

    def __init__(self, basis: Basis, n_dof: int, gain, offset, weight_cov, duration: float):
        if not isinstance(basis, Basis):
            raise TypeError(f"basis must be a promp_gym Basis, got {type(basis).__name__}")
        if isinstance(n_dof, bool) or not isinstance(n_dof, (int, np.integer)) or n_dof < 1:
            raise ValueError(f"n_dof must be a positive integer, got {n_dof!r}")
        dim = int(n_dof) * basis.n_basis
        gain, offset, cov = (np.asarray(a, dtype=float) for a in (gain, offset, weight_cov))
        if gain.ndim != 2 or gain.shape[0] != dim or gain.shape[1] < 1:
            raise ValueError(f"gain must have shape ({dim}, n_context) for {n_dof} DoFs x {basis.n_basis} basis "
                             f"functions, got {gain.shape}")
        if offset.shape != (dim,):
            raise ValueError(f"offset must have shape ({dim},), got {offset.shape}")
        if cov.shape != (dim, dim):
            raise ValueError(f"weight_cov must have shape ({dim}, {dim}), got {cov.shape}")
        if not all(np.all(np.isfinite(a)) for a in (gain, offset, cov)):
            raise ValueError("gain, offset and weight_cov must be finite")
        check_psd(cov, "weight_cov")
        if not is_number(duration) or duration <= 0:
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        self.basis, self.n_dof, self.duration = basis, int(n_dof), float(duration)
        self.gain = gain        # O: (d*K, n_context)
        self.offset = offset    # o: (d*K,)
        # kept as given (symmetrised), as ProMP does: projecting it here rebuilt the matrix from its
        # eigen-decomposition at every construction, so a loaded policy's covariance moved by round-off
        # and its actions by up to 1e-8 from the saved one's
        self.weight_cov = symmetrize(cov)

    @property
    def n_context(self) -> int:
        return self.gain.shape[1]

    @classmethod
    def fit(cls, demos, contexts, context_ridge: float = 1e-6, **fit_kwargs) -> "ContextualProMP":
        """:param contexts: ``(N, n_context)`` task parameters of the demonstrations.
        :param context_ridge: ridge factor of the map from contexts to weights.
        :param fit_kwargs: passed to :meth:`ProMP.fit` (basis, regularisation, ...)."""
        if not is_number(context_ridge) or context_ridge < 0:
            raise ValueError(f"context_ridge must be a number >= 0, got {context_ridge!r}")
        base = ProMP.fit(demos, **fit_kwargs)
        w = base.demo_weights
        s = np.asarray(contexts, dtype=float)
        if s.ndim == 1:
            s = s[:, None]
        if s.ndim != 2:
            raise ValueError(f"contexts must be (N,) or (N, n_context), got shape {s.shape}")
        if s.shape[0] != w.shape[0]:
            raise ValueError(f"contexts must have one row per demonstration ({w.shape[0]}), got {s.shape[0]}")
        if not np.all(np.isfinite(s)):
            raise ValueError("contexts must be finite")
        x = np.hstack([s, np.ones((len(s), 1))])
        reg = context_ridge * np.eye(x.shape[1])
        reg[-1, -1] = 0.0
        try:
            if context_ridge == 0 and np.linalg.matrix_rank(x) < x.shape[1]:
                raise linalg.LinAlgError("rank-deficient contexts")   # (solve may only warn)
            coef = linalg.solve(x.T @ x + reg, x.T @ w, assume_a="sym")  # (n_ctx+1, D)
        except (linalg.LinAlgError, np.linalg.LinAlgError):
            raise ValueError(f"the contexts' Gram matrix [s, 1]^T [s, 1] + context_ridge I is singular: the contexts "
                             f"are collinear or constant (rank {np.linalg.matrix_rank(x)} of {x.shape[1]}); pass "
                             f"context_ridge > 0 or independent contexts") from None
        resid = w - x @ coef
        _, cov = weight_distribution(resid + 0.0, prior_scale=fit_kwargs.get("prior_scale", 1e-6),
                                     prior_dof=fit_kwargs.get("prior_dof", 0.0), alpha=fit_kwargs.get("alpha"),
                                     n_fitted=x.shape[1])  # unbiased: N - (n_context + 1) residual dof
        # projected once more, as the constructor did until it kept its input: a fit gives the numbers
        # it gave before (the hockey benchmarks' conditioned primitive)
        return cls(base.basis, base.n_dof, coef[:-1].T, coef[-1], nearest_spd(cov), base.duration)

    def promp(self, context) -> ProMP:
        """The ProMP for the task parameters ``context`` (shape ``(n_context,)``)."""
        s = real_array(context)
        if s is None:   # "0.3" and True were cast
            raise ValueError(f"context must be {self.n_context} real numbers, got {context!r}")
        s = np.atleast_1d(s)
        if s.shape != (self.n_context,):
            raise ValueError(f"context must have shape ({self.n_context},), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"context must be finite, got {s.tolist()}")
        return ProMP(self.basis, self.n_dof, self.gain @ s + self.offset, self.weight_cov, self.duration)


class BlendedDistribution:
    """Time-varying blend of ProMPs (Eq. 2.25-2.26), usable by the model-based controller.

    At every phase the state distributions of the primitives are multiplied with
    exponents ``alpha_t^[i]``: ``Sigma* = (sum_i (Sigma_i / alpha_i)^-1)^-1`` and
    ``mu* = Sigma* sum_i (Sigma_i / alpha_i)^-1 mu_i``.  The controller also needs the
    joint of consecutive states, which Eq. 2.25-2.26 leave open (:meth:`joint_moments`: its
    marginals are Eq. 2.26 at both phases).  Per-step covariances of a primitive that starts
    from a fixed state are singular, so ``jitter * I`` is added before inverting; primitives
    with activation 0 are skipped exactly.  The jitter is absolute (default 1e-9, a variance):
    where two or more primitives are active it is a floor of the blend's variance, so a
    primitive conditioned more tightly than that (e.g. to 1e-12) blends to about the jitter;
    pass a smaller ``jitter`` for such primitives.
    """

    def __init__(self, promps: Sequence[ProMP], activations: Callable, jitter: float = 1e-9):
        promps = list(promps)
        if len(promps) < 1 or not all(isinstance(p, ProMP) for p in promps):
            raise TypeError("promps must be a non-empty sequence of ProMP")
        if not callable(activations):
            raise TypeError("activations must be a callable z -> (T, n_primitives) array")
        ref = promps[0]
        for i, p in enumerate(promps[1:], 1):
            if p.n_dof != ref.n_dof or not np.isclose(p.duration, ref.duration):
                raise ValueError(f"primitive {i} has a different DoF count or duration than primitive 0")
        if not is_number(jitter) or not math.isfinite(jitter) or jitter < 0:
            raise ValueError(f"jitter must be a finite number >= 0 (added to the diagonal of each inverted "
                             f"covariance), got {jitter!r}")
        self.promps, self.activations, self.jitter = promps, activations, float(jitter)
        self.n_dof, self.duration, self.basis = ref.n_dof, ref.duration, ref.basis

    def _acts(self, z):
        a = np.asarray(self.activations(np.atleast_1d(z)), dtype=float)
        z = np.atleast_1d(z)
        if a.shape != (len(z), len(self.promps)):
            raise ValueError(f"activations(z) must return shape ({len(z)}, {len(self.promps)}), got {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1) or np.any(a.sum(axis=1) <= 0):
            raise ValueError("activations must lie in [0, 1] (finite) with at least one > 0 at every phase")
        return a

    def _combine(self, moments, acts):
        means = np.stack([m for m, _ in moments], axis=1)  # (T, P, n)
        covs = np.stack([c for _, c in moments], axis=1)   # (T, P, n, n)
        t, p, n = means.shape
        prec = np.zeros((t, n, n))
        info = np.zeros((t, n))
        eye = np.eye(n) * self.jitter
        for i in range(p):
            on = acts[:, i] > 0
            if not np.any(on):
                continue
            c = covs[on, i] + eye
            pi = np.linalg.solve(c, np.broadcast_to(np.eye(n), c.shape)) * acts[on, i, None, None]
            prec[on] += pi
            info[on] += np.einsum("tij,tj->ti", pi, means[on, i])
        # a primitive alone: Eq. 2.26 with one term, Sigma / alpha, without the jitter's round trip
        # through an inverse (so that alpha = 1 returns its own moments exactly)
        single = (acts > 0).sum(axis=1) == 1
        cov = np.empty_like(prec)
        mean = np.empty_like(info)
        idx = np.argmax(acts > 0, axis=1)
        cov[single] = covs[single, idx[single]] / acts[single, idx[single], None, None]
        mean[single] = means[single, idx[single]]
        multi = ~single
        if np.any(multi):
            cov[multi] = symmetrize(np.linalg.inv(prec[multi]))
            mean[multi] = np.einsum("tij,tj->ti", cov[multi], info[multi])
        return mean, cov

    def state_distribution(self, z, speed=1.0, dt=None, velocity="analytic"):
        """Blended mean ``(T, 2d)`` and covariance ``(T, 2d, 2d)`` (Eq. 2.26)."""
        z = np.atleast_1d(z)
        return self._combine([p.state_distribution(z, speed, dt, velocity) for p in self.promps], self._acts(z))

    def joint_moments(self, z, z_next, speed=1.0, dt=None, velocity="analytic"):
        """Joint Gaussian of ``(y(z_t), y(z_next_t))`` for the controller (Sec. 2.4.4), as
        :meth:`ProMP.joint_moments`: mean ``(T, 4d)``, covariance ``(T, 4d, 4d)``.

        Eq. 2.25-2.26 define the blend one time step at a time; the controller also needs the
        cross-covariance of consecutive states.  Decision: the two marginals are Eq. 2.26 at
        ``z`` and at ``z_next``, each with its own activations (so consecutive pairs agree on
        the state they share and the controller aims at the blend this object reports; a per-step
        blend is not kinematically consistent, so no controller reproduces it exactly), and the
        cross-covariance carries the correlation of the product of the primitives' pair
        distributions (Eq. 2.26 applied to the pairs, activations of ``z``): with that
        product's blocks ``S11, S12, S22``, ``K = S11^-1/2 S12 S22^-1/2`` and
        ``C* = Sigma*_t^1/2 K Sigma*_next^1/2`` (symmetric square roots; pseudo-inverse roots
        on singular blocks).  ``||K|| <= 1``, so the joint is a covariance.  Why not the
        product of the pairs itself (this method before): a product of joint Gaussians does
        not have the product of their marginals as its marginals, so the controller tracked
        another mean and spread than Eq. 2.26 (for activations ``(1 - z, z)`` the marginal means
        missed Eq. 2.26 by up to 0.18 standard deviations at a step of 0.01 in phase and 0.24 at
        0.05: ``tests/core/test_promp.py``'s primitives; 1000 rollouts of a via-point blend kept
        79.7 % / 81.0 % of the steps within two standard deviations of Eq. 2.26, 82.7 % / 88.8 % now,
        ``tests/control/test_model_based.py``).
        Where one primitive is active alone, with one activation at both phases, this is its
        own pair distribution with the covariance over the activation, exactly.
        """
        z = np.atleast_1d(np.asarray(z, dtype=float))
        z_next = np.atleast_1d(np.asarray(z_next, dtype=float))
        pairs = [p.joint_moments(z, z_next, speed, dt, velocity) for p in self.promps]
        n = pairs[0][0].shape[-1] // 2
        # the step after the last one sits a hair past z = 1 (ProMP.joint_moments): activations of z = 1
        a_now = self._acts(z)
        a_next = self._acts(z_next if self.basis.periodic else np.clip(z_next, 0.0, 1.0))
        pair_mean, s = self._combine(pairs, a_now)
        m1, c1 = self._combine([(m[:, :n], c[:, :n, :n]) for m, c in pairs], a_now)
        m2, c2 = self._combine([(m[:, n:], c[:, n:, n:]) for m, c in pairs], a_next)
        k = _psd_root(s[:, :n, :n], inverse=True) @ s[:, :n, n:] @ _psd_root(s[:, n:, n:], inverse=True)
        cross = _psd_root(c1) @ k @ _psd_root(c2)
        mean = np.concatenate([m1, m2], axis=1)
        cov = symmetrize(np.block([[c1, cross], [np.swapaxes(cross, -1, -2), c2]]))
        alone = ((a_now > 0).sum(axis=1) == 1) & np.all(a_now == a_next, axis=1)
        mean[alone], cov[alone] = pair_mean[alone], s[alone]
        return mean, cov


def _psd_root(c, inverse: bool = False, rtol: float = 1e-12):
    """Symmetric square root of PSD matrices ``(..., n, n)``; ``inverse``: the pseudo-inverse
    root (eigenvalues below ``rtol`` times the largest count as 0)."""
    vals, vecs = np.linalg.eigh(symmetrize(c))
    vals = np.clip(vals, 0.0, None)
    if inverse:
        kept = vals > rtol * vals.max(axis=-1, keepdims=True)
        root = np.where(kept, 1.0 / np.sqrt(np.where(kept, vals, 1.0)), 0.0)
    else:
        root = np.sqrt(vals)
    return (vecs * root[..., None, :]) @ np.swapaxes(vecs, -1, -2)


def blend(promps: Sequence[ProMP], activations: Callable, jitter: float = 1e-9) -> BlendedDistribution:
    """Blend primitives with time-varying activations ``activations(z) -> (T, P)`` (Eq. 2.25-2.26)."""
    return BlendedDistribution(promps, activations, jitter)
