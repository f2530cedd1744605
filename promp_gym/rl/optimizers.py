"""Episodic black-box optimisers of ProMP weights with one ask/tell interface.

All optimisers *maximise* the episode return and work in the whitened weight coordinates of
:class:`promp_gym.rl.EpisodicWeightSpace`: the search space is ``R^dim``, ``0`` is the imitation
mean and ``N(0, I)`` is a draw from the demonstrations.  The initial search distribution is
``N(mean, sigma^2 I)``.

=====================  ==========================================  =================================
registry name          class                                       reference
=====================  ==========================================  =================================
``"power"``            :class:`PoWER`                              Kober & Peters (2009, 2011)
``"reps"``             :class:`EpisodicREPS`                       Peters et al. (2010); Deisenroth
                                                                   et al. (2013), Sec. 2.4.2
``"contextual_reps"``  :class:`ContextualREPS`                     Kupcsik et al. (2013)
``"cmaes"``            :class:`CMAES` (the ``cma`` package)        Hansen & Ostermeier (2001)
=====================  ==========================================  =================================

The interface::

    opt = make_optimizer("reps", dim, seed=0)
    for it in range(n_iterations):
        x = opt.ask(n)                 # (n, dim) float64
        R = [rollout(xi) for xi in x]  # episode returns, larger is better
        opt.tell(x, R)
    policy_weights = opt.mean          # (dim,) the refined policy

Contextual REPS takes the contexts: ``ask(n, contexts)`` / ``tell(samples, returns, contexts)``
and ``mean_for(context)``; ``opt.contextual`` says which call to use.

Returns must be finite: ``tell`` raises ``ValueError`` on NaN or inf returns (and on NaN/inf
samples).  A rollout that blew up has no meaningful return; the training loop replaces it by its
stated penalty *before* calling ``tell`` (so the penalty is part of the record and resuming
reproduces it), instead of the optimiser silently guessing one.

Checkpoints.  :meth:`Optimizer.state_dict` returns a ``dict`` (string keys) whose values are
either numpy arrays or JSON-serialisable values (``None``, ``bool``, ``int``, ``float``, ``str``
and nested ``list``/``dict`` of those; no ``inf``/``nan``), so it can be written with
``np.savez(..., allow_pickle=False)`` for the arrays and ``json`` for the rest.  It includes the
state of the random generator, and :meth:`Optimizer.from_state_dict` (or
:meth:`Optimizer.load_state_dict`) restores an optimiser whose subsequent ``ask`` samples and
updates are bit-identical to those of the original.

References
----------
* J. Kober and J. Peters. Policy search for motor primitives in robotics. NIPS 21, 2009;
  extended in Machine Learning 84:171-203, 2011.
* J. Peters, K. Mülling and Y. Altün. Relative entropy policy search. AAAI 2010.
* M. P. Deisenroth, G. Neumann and J. Peters. A survey on policy search for robotics.
  Foundations and Trends in Robotics 2(1-2):1-142, 2013 (Sec. 2.4.2: episodic and contextual
  REPS).
* A. Kupcsik, M. P. Deisenroth, J. Peters and G. Neumann. Data-efficient generalization of robot
  skills with contextual policy search. AAAI 2013.
* N. Hansen and A. Ostermeier. Completely derandomized self-adaptation in evolution strategies.
  Evolutionary Computation 9(2):159-195, 2001; N. Hansen, The CMA evolution strategy: a tutorial,
  arXiv:1604.00772.
"""
from __future__ import annotations

import abc
import json
import math
import numbers
import warnings
from typing import Any

import numpy as np
from scipy import linalg, optimize, stats

from promp_gym.core.basis import normalised_gaussians
from promp_gym.core.learning import nearest_spd, symmetrize

__all__ = ["Optimizer", "PoWER", "EpisodicREPS", "ContextualREPS", "CMAES", "OPTIMIZERS",
           "make_optimizer", "optimizer_from_state", "kl_to_uniform", "reps_dual_weights"]

STATE_FORMAT_VERSION = 1


# ----------------------------------------------------------------------------- validation helpers
def _check_int(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


def _check_float(value, name: str, *, positive: bool = False, nonnegative: bool = False,
                 maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if nonnegative and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def _check_seed(seed):
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
    return int(seed)


def _check_choice(value, name: str, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def _as_vector(x, name: str, dim: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (dim,):
        raise ValueError(f"{name} must have shape ({dim},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    return x.copy()


def _as_samples(samples, dim: int, name: str = "samples") -> np.ndarray:
    x = np.asarray(samples, dtype=float)
    if x.ndim != 2 or x.shape[1] != dim or x.shape[0] < 1:
        raise ValueError(f"{name} must have shape (n, {dim}) with n >= 1, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    return x.copy()


def _as_returns(returns, n: int) -> np.ndarray:
    r = np.asarray(returns, dtype=float)
    if r.ndim == 2 and r.shape[1] == 1:
        r = r[:, 0]
    if r.shape != (n,):
        raise ValueError(f"returns must have shape ({n},) (one per sample), got {r.shape}")
    if not np.all(np.isfinite(r)):
        bad = np.flatnonzero(~np.isfinite(r)).tolist()
        raise ValueError(
            f"returns must be finite, got NaN or inf at indices {bad}; replace the returns of "
            "rollouts that blew up by a penalty before tell()")
    return r.copy()


def _as_contexts(contexts, n: int, n_context: int, name: str = "contexts") -> np.ndarray:
    if contexts is None:
        if n_context == 0:
            return np.zeros((n, 0))
        raise ValueError(f"{name} must be given, shape ({n}, {n_context}), got None")
    c = np.asarray(contexts, dtype=float)
    if n_context == 1 and c.ndim == 1:
        c = c[:, None]
    if c.shape != (n, n_context):
        raise ValueError(f"{name} must have shape ({n}, {n_context}), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    return c.copy()


def _check_spd_matrix(a, name: str, dim: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim}, {dim}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be symmetric positive definite (Cholesky failed)") from None
    return a.copy()


def _cholesky(cov: np.ndarray, name: str = "search covariance") -> np.ndarray:
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        vals = np.linalg.eigvalsh(symmetrize(cov))
        raise ValueError(f"the {name} is not positive definite (smallest eigenvalue "
                         f"{vals[0]:.3g}); raise min_std") from None


def _floor_cov(cov: np.ndarray, min_std: float) -> np.ndarray:
    """Symmetrise and lift all eigenvalues to at least ``min_std**2`` (Higham projection)."""
    return nearest_spd(cov, min_eig=max(min_std ** 2, 1e-300))


def _rng_from_state(state: dict) -> np.random.Generator:
    try:
        bit_generator = getattr(np.random, state["bit_generator"])()
        bit_generator.state = state
    except (KeyError, TypeError, AttributeError, ValueError) as err:
        raise ValueError(f"state['rng_state'] is not a numpy bit generator state: {err}") from None
    return np.random.Generator(bit_generator)


def _get(state: dict, key: str):
    try:
        return state[key]
    except KeyError:
        raise ValueError(f"state is missing the key {key!r}") from None


def _check_finite_state(state: dict) -> None:
    """Refuse a state whose numbers are not all finite (an edited or corrupted checkpoint).

    A fresh optimiser's state never holds NaN or inf (the training loop scores a blown-up rollout
    with a finite penalty), and a NaN mean would otherwise be resumed silently and sample NaN
    weights from then on.
    """
    for key, value in state.items():
        if isinstance(value, (dict, str, bytes)) or value is None:
            continue
        a = np.asarray(value)
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise ValueError(f"state[{key!r}] has NaN or inf entries: not a state this optimiser wrote "
                             f"(an edited or corrupted checkpoint?)")


def _state_array(state: dict, key: str, shape: tuple) -> np.ndarray:
    a = np.asarray(_get(state, key), dtype=float)
    if a.shape != shape:
        raise ValueError(f"state[{key!r}] must have shape {shape}, got {a.shape}")
    return a.copy()


def _unrepresentable_spread(r: np.ndarray) -> ValueError:
    """The error for returns whose spread passes the float64 range (REPS and PoWER refuse them)."""
    return ValueError(f"returns must differ by less than the float64 range (from {float(r.min()):.3g} to "
                      f"{float(r.max()):.3g}); rescale them")


def kl_to_uniform(weights) -> float:
    """``KL(p || uniform) = sum_i p_i log(N p_i)`` of sample weights ``p`` (normalised here; they must
    not all be zero).

    The episodic REPS dual makes this equal to the bound ``epsilon`` at its optimum
    (Deisenroth et al. 2013, Sec. 2.4.2): the empirical version of the KL divergence between the
    reweighted and the sampling distribution.
    """
    p = np.asarray(weights, dtype=float)
    if p.ndim != 1 or p.size == 0 or np.any(p < 0) or not np.all(np.isfinite(p)) or not p.sum() > 0:
        raise ValueError("weights must be a non-empty 1-D array of finite non-negative numbers, not all zero")
    p = p / p.sum()
    nz = p > 0
    return float(np.sum(p[nz] * np.log(p.size * p[nz])))


def _exp_shifted(d: np.ndarray) -> np.ndarray:
    """``exp(d)`` for ``d <= 0`` with terms below ``1e-30`` set to 0.

    Against a sum >= 1 (the largest term is ``exp(0)``) such terms are far below round-off, but
    left in they become denormal numbers in the weighted covariance products and slow the linear
    algebra down by orders of magnitude.
    """
    e = np.exp(d)
    e[d < -69.0] = 0.0  # exp(-69) ~ 1e-30
    return e


def reps_dual_weights(returns, epsilon: float, features=None, eta_range=(1e-8, 1e8)):
    """Sample weights of (contextual) episodic REPS from its dual.

    Episodic REPS (Peters et al. 2010; Deisenroth et al. 2013, Sec. 2.4.2, episodic REPS)
    solves ``max_p E_p[R]`` s.t. ``KL(p || q) <= epsilon`` over the samples ``q``; its dual is

        g(eta) = eta * epsilon + eta * log(1/N sum_i exp(R_i / eta)),

    and the weights are ``p_i ∝ exp(R_i / eta)``.  Contextual REPS (same section; Kupcsik et al.
    2013) adds the context-feature matching ``E_p[phi(s)] = mean_i phi(s_i)`` with Lagrangian
    baseline ``V(s) = v^T phi(s)``:

        g(eta, v) = eta * epsilon + v^T phi_hat + eta * log(1/N sum_i exp((R_i - v^T phi_i) / eta)),

    ``p_i ∝ exp((R_i - v^T phi_i) / eta)``.  A constant feature cancels out of ``g`` exactly
    (``g`` is invariant to ``v_0``), so ``features`` should hold the non-constant features only.

    Numerics: returns are shifted by their maximum and divided by their standard deviation (the
    weights are invariant to this; ``eta`` and ``v`` scale with it), the log-sum-exp is shifted by
    its maximum, and ``g`` is minimised over ``(log eta, v)`` by L-BFGS-B with the analytic
    gradient, ``log eta`` bounded to ``log(eta_range)`` (in units of the return standard
    deviation); where that stops short with context features, BFGS continues from its end point
    (kept if it meets the optimality conditions within the bounds).  If all returns are equal
    the weights are uniform.  If ``epsilon >= log N`` the bound cannot bind (``log N`` is the
    largest possible KL to uniform) and ``eta`` hits its lower
    bound (greedy weights).  If the minimiser fails and its weights break the KL bound or the
    feature matching (with features nearly as many as samples the matching leaves the weights almost
    no freedom and the dual's minimum lies at infinity), the weights are moved from uniform weights
    (which meet both) towards them only as far as both hold, with a ``RuntimeWarning``
    (``info["repaired_fraction"]``: how far); ``dual_converged`` stays False.

    :param returns: ``(N,)`` finite returns.
    :param epsilon: KL bound > 0.
    :param features: ``(N, m)`` context features without the constant, or ``None`` (m = 0).
    :returns: ``(p, info)``: the ``(N,)`` normalised weights and a dict with ``eta`` (in return
        units), ``kl`` (``KL(p || uniform)``), ``n_eff`` (``1 / sum p^2``), ``dual_converged`` and
        ``v`` (list, in return units, for the given features).
    """
    r = np.asarray(returns, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"returns must be a non-empty 1-D array (one per sample), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("returns must be finite, got NaN or inf entries")
    n = r.size
    epsilon = _check_float(epsilon, "epsilon", positive=True)
    phi = np.zeros((n, 0)) if features is None else np.asarray(features, dtype=float)
    if phi.ndim != 2 or phi.shape[0] != n:
        raise ValueError(f"features must have shape ({n}, m), got {phi.shape}")
    if not np.all(np.isfinite(phi)):
        raise ValueError("features must be finite, got NaN or inf entries")
    m = phi.shape[1]
    with np.errstate(over="ignore", invalid="ignore"):
        scale = float(np.std(r))
        if not math.isfinite(scale):
            # np.std of returns near 1e155 overflows (its squares pass 1e308): the same standard deviation
            # from the deviations divided by the largest of them
            dev = r - r.max()
            spread = float(np.max(np.abs(dev)))
            # equal returns (spread 0) are uniform weights below, not 0 / 0
            scale = spread * float(np.std(dev / spread)) if spread > 0 else 0.0
    if not math.isfinite(scale):
        raise _unrepresentable_spread(r)
    if n < 2 or not scale > 1e-300 * max(1.0, float(np.max(np.abs(r)))):
        p = np.full(n, 1.0 / n)
        return p, {"eta": None, "kl": 0.0, "n_eff": float(n), "dual_converged": True,
                   "v": [0.0] * m}
    rn = (r - r.max()) / scale
    phi_hat = phi.mean(axis=0)

    def dual(x):
        eta = math.exp(x[0])
        v = x[1:]
        a = (rn - phi @ v) / eta
        amax = a.max()
        e = _exp_shifted(a - amax)
        z = e.sum()
        p = e / z
        log_mean = amax + math.log(z / n)
        g = eta * epsilon + float(v @ phi_hat) + eta * log_mean
        dg_deta = epsilon + log_mean - float(p @ a)
        grad = np.empty_like(x)
        grad[0] = dg_deta * eta
        grad[1:] = phi_hat - p @ phi
        return g, grad

    lo, hi = math.log(eta_range[0]), math.log(eta_range[1])
    feature_tol = 1e-6 * (1.0 + float(np.max(np.abs(phi)))) if m else 0.0

    def weights_of(x):
        """The weights, their KL and whether the dual's optimality conditions hold at ``x``."""
        a = (rn - phi @ x[1:]) / math.exp(x[0])
        w = _exp_shifted(a - a.max())
        w /= w.sum()
        kl_w = kl_to_uniform(w)
        # L-BFGS-B can end on a line-search failure at the optimum (ftol 1e-15): the dual's own
        # optimality conditions decide too -- the bound binds (or eta sits at its lower bound with KL
        # below it) and the weighted features match their mean
        feat = m == 0 or float(np.max(np.abs(phi_hat - w @ phi))) <= feature_tol
        kl_good = abs(kl_w - epsilon) <= 1e-6 * max(1.0, epsilon) or (x[0] <= lo + 1e-9 and kl_w <= epsilon)
        return w, kl_w, feat, kl_good

    x0 = np.zeros(1 + m)
    res = optimize.minimize(dual, x0, jac=True, method="L-BFGS-B",
                            bounds=[(lo, hi)] + [(None, None)] * m,
                            options={"maxiter": 2000, "ftol": 1e-15, "gtol": 1e-10})
    x = res.x
    p, kl, features_ok, kl_ok = weights_of(x)
    # L-BFGS-B's success alone is not enough: with features nearly as many as samples it stops with eta
    # near its lower bound while the weighted features miss their means (a probe: 25 of 60 random
    # cases, up to 70 times feature_tol, reported as converged and never repaired)
    converged = bool(features_ok and (res.success or kl_ok))
    if not converged and m:
        # with many context features (rbf: 14 on 2 context dimensions) L-BFGS-B can run out of
        # iterations short of an optimum that exists (a probe: 9 of 30 updates on 60-120 samples,
        # where BFGS and a primal SLSQP found it); BFGS from where it stopped gets there, and a run
        # L-BFGS-B solves never comes here
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                alt = optimize.minimize(dual, x, jac=True, method="BFGS", options={"maxiter": 20000, "gtol": 1e-10})
            if (np.all(np.isfinite(alt.x)) and lo - 1e-9 <= alt.x[0] <= hi + 1e-9
                    and alt.fun <= getattr(res, "fun", np.inf)):
                q, kl_q, feat_q, kl_good_q = weights_of(alt.x)
                if feat_q and kl_good_q:
                    x, res = alt.x, alt
                    p, kl, features_ok, kl_ok, converged = q, kl_q, feat_q, kl_good_q, True
        except (OverflowError, FloatingPointError, ValueError):
            pass   # the retry left the bounds' range of eta: keep L-BFGS-B's result (repaired below)
    eta = math.exp(x[0])
    repaired = None
    if not converged and (kl > epsilon * (1 + 1e-6) or not features_ok):
        # no finite optimum was found (e.g. context features nearly as many as samples: matching their
        # means leaves the weights almost no freedom and the dual's minimum lies at infinity) and the
        # weights break a constraint: step from uniform weights (feasible) towards them only as far as
        # both constraints hold
        p, repaired = _feasible_blend(p, phi, phi_hat, epsilon, feature_tol)
        kl = kl_to_uniform(p)
        warnings.warn(f"REPS dual not solved ({res.message!s:.60}); the weights broke the KL bound or the "
                      f"context-feature matching, so the update uses {repaired:.3g} of the way from uniform "
                      f"weights to them ({m} features, {n} samples: fewer features or more samples per update "
                      "avoid this)", RuntimeWarning, stacklevel=2)
    info = {"eta": eta * scale, "kl": kl, "n_eff": float(1.0 / np.sum(p ** 2)),
            "dual_converged": converged, "v": (x[1:] * scale).tolist()}
    if repaired is not None:
        info["repaired_fraction"] = float(repaired)
    return p, info


def _feasible_blend(p, phi, phi_hat, epsilon, feature_tol):
    """``(q, lam)``: ``q = (1 - lam) u + lam p`` (``u`` uniform) with the largest ``lam`` in [0, 1] for
    which ``KL(q || u) <= epsilon`` and the features' weighted means are within ``feature_tol`` of
    their means (both hold at ``lam = 0``; the mismatch grows linearly and the KL convexly in ``lam``)."""
    n = p.size
    u = np.full(n, 1.0 / n)
    lam = 1.0
    if phi.shape[1]:
        mismatch = float(np.max(np.abs(phi_hat - p @ phi)))
        if mismatch > feature_tol:
            lam = feature_tol / mismatch
    if kl_to_uniform((1 - lam) * u + lam * p) > epsilon:
        lo_, hi_ = 0.0, lam
        for _ in range(60):   # bisection on the convex KL(lam)
            mid = 0.5 * (lo_ + hi_)
            lo_, hi_ = (mid, hi_) if kl_to_uniform((1 - mid) * u + mid * p) <= epsilon else (lo_, mid)
        lam = lo_
    q = (1 - lam) * u + lam * p
    return q / q.sum(), lam


# ----------------------------------------------------------------------------- base class
class Optimizer(abc.ABC):
    """Abstract ask/tell optimiser over ``R^dim`` (maximising).

    :param dim: dimension of the search space (number of whitened weights), >= 1.
    :param mean: ``(dim,)`` initial search mean; default ``zeros(dim)`` (the imitation mean).
    :param sigma: initial search standard deviation; the initial distribution is
        ``N(mean, sigma^2 I)``.  Default 1: the spread of the demonstrations.
    :param seed: ``None`` (fresh OS entropy) or a non-negative integer; the same seed gives the
        same samples and updates.

    Attributes: ``name`` (registry name), ``dim``, ``contextual`` (whether ``ask``/``tell`` take
    contexts), ``n_iterations`` (completed ``tell`` calls), ``n_evaluations`` (told samples),
    ``info`` (JSON-able diagnostics of the last update), ``settings`` (the JSON-able algorithm
    settings, for provenance metadata), ``required_batch_size`` (``None``, or the ``n`` that
    ``ask`` insists on).
    """

    name: str = ""
    contextual: bool = False
    n_context: int = 0

    def __init__(self, dim, mean=None, sigma=1.0, seed=None):
        self.dim = _check_int(dim, "dim", 1)
        self._initial_mean = (np.zeros(self.dim) if mean is None
                              else _as_vector(mean, "mean", self.dim))
        self._sigma0 = _check_float(sigma, "sigma", positive=True)
        self._seed = _check_seed(seed)
        self._rng = np.random.default_rng(self._seed)
        self._settings: dict[str, Any] = {}
        self.n_iterations = 0
        self.n_evaluations = 0
        self.info: dict[str, Any] = {}

    # -- interface ---------------------------------------------------------------------------
    @abc.abstractmethod
    def ask(self, n: int) -> np.ndarray:
        """Return ``(n, dim)`` float64 samples of the current search distribution."""

    @abc.abstractmethod
    def tell(self, samples, returns) -> None:
        """Update the search distribution from ``(n, dim)`` samples and their ``(n,)`` returns."""

    @property
    @abc.abstractmethod
    def mean(self) -> np.ndarray:
        """``(dim,)`` current search mean: the refined policy's (whitened) weights."""

    @property
    @abc.abstractmethod
    def cov(self) -> np.ndarray:
        """``(dim, dim)`` current search covariance."""

    @property
    def settings(self) -> dict:
        """The algorithm settings (constructor keyword arguments), JSON-able."""
        return dict(self._settings)

    @property
    def required_batch_size(self) -> int | None:
        """``None`` if ``ask`` accepts any ``n``, else the only accepted ``n``."""
        return None

    @property
    def sigma0(self) -> float:
        """Initial search standard deviation."""
        return self._sigma0

    @property
    def seed(self) -> int | None:
        return self._seed

    # -- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to resume identically: numpy arrays and JSON-able values only."""
        state = {
            "name": self.name,
            "format_version": STATE_FORMAT_VERSION,
            "dim": self.dim,
            "seed": self._seed,
            "sigma0": self._sigma0,
            "initial_mean": self._initial_mean.copy(),
            "settings": self.settings,
            "rng_state": self._rng.bit_generator.state,
            "n_iterations": self.n_iterations,
            "n_evaluations": self.n_evaluations,
            "info": dict(self.info),
        }
        state.update(self._state_arrays())
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore the state saved by :meth:`state_dict` into this (compatible) optimiser."""
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict, got {type(state).__name__}")
        name = str(np.asarray(_get(state, "name")))
        if name != self.name:
            raise ValueError(f"state belongs to optimiser {name!r}, not {self.name!r}")
        version = int(_get(state, "format_version"))
        if version != STATE_FORMAT_VERSION:
            raise ValueError(f"state format_version {version} is not supported "
                             f"(expected {STATE_FORMAT_VERSION})")
        dim = int(_get(state, "dim"))
        if dim != self.dim:
            raise ValueError(f"state has dim={dim}, this optimiser has dim={self.dim}")
        _check_finite_state(state)
        self._rng = _rng_from_state(_get(state, "rng_state"))
        self._load_state_arrays(state)
        self.n_iterations = int(_get(state, "n_iterations"))
        self.n_evaluations = int(_get(state, "n_evaluations"))
        self.info = dict(state.get("info") or {})

    @classmethod
    def from_state_dict(cls, state: dict) -> "Optimizer":
        """Build the optimiser saved in ``state``.

        Called on :class:`Optimizer` itself it dispatches on ``state["name"]``; called on a
        subclass the name must match.
        """
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict, got {type(state).__name__}")
        name = str(np.asarray(_get(state, "name")))
        if cls is Optimizer:
            if name not in OPTIMIZERS:
                raise ValueError(f"state['name'] must be one of {sorted(OPTIMIZERS)}, got {name!r}")
            target = OPTIMIZERS[name]
        else:
            target = cls
            if name != cls.name:
                raise ValueError(f"state belongs to optimiser {name!r}, not {cls.name!r}")
        _check_finite_state(state)   # before the constructor sees a NaN initial mean
        settings = dict(_get(state, "settings"))
        opt = target._construct(
            dim=int(_get(state, "dim")),
            mean=np.asarray(_get(state, "initial_mean"), dtype=float),
            sigma=float(_get(state, "sigma0")),
            seed=_get(state, "seed"),
            settings=settings, state=state)
        opt.load_state_dict(state)
        return opt

    @classmethod
    def _construct(cls, dim, mean, sigma, seed, settings, state):
        return cls(dim, mean=mean, sigma=sigma, seed=seed, **settings)

    @abc.abstractmethod
    def _state_arrays(self) -> dict:
        """Algorithm-specific part of the state (arrays and JSON-able values)."""

    @abc.abstractmethod
    def _load_state_arrays(self, state: dict) -> None:
        """Inverse of :meth:`_state_arrays`."""

    # -- helpers ----------------------------------------------------------------------------------
    def _check_n(self, n) -> int:
        return _check_int(n, "n", 1)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._settings.items())
        return (f"{type(self).__name__}(dim={self.dim}, sigma={self._sigma0}, seed={self._seed}"
                + (f", {args}" if args else "") + ")")


class _GaussianSearch(Optimizer):
    """Shared part of PoWER and REPS: an explicit Gaussian ``N(mean, cov)`` sampled by Cholesky."""

    def __init__(self, dim, mean=None, sigma=1.0, seed=None):
        super().__init__(dim, mean=mean, sigma=sigma, seed=seed)
        self._mean = self._initial_mean.copy()
        self._cov = np.eye(self.dim) * self._sigma0 ** 2

    @property
    def mean(self) -> np.ndarray:
        return self._mean.copy()

    @property
    def cov(self) -> np.ndarray:
        return self._cov.copy()

    def ask(self, n: int) -> np.ndarray:
        n = self._check_n(n)
        chol = _cholesky(self._cov)
        z = self._rng.standard_normal((n, self.dim))
        return self._mean + z @ chol.T


# ----------------------------------------------------------------------------- PoWER
class PoWER(_GaussianSearch):
    r"""Episodic PoWER: Policy learning by Weighting Exploration with the Returns.

    Kober & Peters, "Policy search for motor primitives in robotics" (NIPS 2009; extended version in
    Machine Learning 2011).  With episodic Gaussian exploration ``theta_i = theta + eps_i``,
    ``eps_i ~ N(0, Sigma)`` held for a whole episode, the EM-based update of the paper reduces to
    reward-weighted averaging of the exploration offsets (their update
    :math:`\theta' = \theta + E[\epsilon Q] / E[Q]` with state-independent exploration, ``Q`` the
    return of the episode):

    .. math::
        \theta_{k+1} = \theta_k + \frac{\sum_i w_i (\theta_i - \theta_k)}{\sum_i w_i},

    and, when ``adapt_cov`` is true, the exploration covariance by the reward-weighted second
    moment of the same offsets (the exploration update of the Machine Learning version)

    .. math::
        \Sigma_w = \frac{\sum_i w_i (\theta_i - \theta_k)(\theta_i - \theta_k)^T}{\sum_i w_i},
        \quad \Sigma_{k+1} = (1 - c)\,\Sigma_k + c\,\Sigma_w,

    followed by an eigenvalue floor ``min_std**2``.

    *Importance sampling.*  The sums run over the ``n_best`` best rollouts among the current batch
    and the best rollouts seen so far, with offsets taken from the *current* mean: the reuse of the
    best earlier rollouts that Kober & Peters describe as PoWER's importance sampling.  No density
    ratio is applied: the policy moves by several exploration standard deviations within a few
    iterations, and self-normalised ratios ``N(theta_i; theta_k, Sigma_k) / q_i(theta_i)`` would
    then put almost all mass on one sample.
    With ``reuse=False`` only the current batch is used.  With noisy returns a lucky rollout stays
    in the memory until ``n_best`` better ones are seen; the training loop evaluates the *mean*
    separately, so this biases the update, not the reported success.

    *Return transform* (the paper assumes positive, improper-probability returns).  ``transform``:

    * ``"exp"`` (default): ``w_i = exp(beta (R_i - max R) / (max R - min R))`` over the pool of
      selected rollouts: positive, invariant to the scale and offset of the returns; the best
      rollout has weight 1 and the worst selected one ``exp(-beta)``.
    * ``"rank"``: ``w_i = log(n + 1) - log(rank_i)`` (rank 1 = best) over the ``n`` selected
      rollouts, log-rank weights like CMA-ES's recombination weights (CMA-ES uses
      ``log(n + 1/2) - log(rank_i)``, which gives the worst selected rollout half this weight);
      robust to outliers.  Tied returns share their mean rank.
    * ``"raw"``: ``w_i = R_i`` as in the paper; every selected return must be > 0.

    Equal returns give equal weights.

    :param n_best: number of rollouts entering each update.
    :param reuse: keep the best rollouts seen so far and reuse them (importance sampling).
    :param transform: ``"exp"``, ``"rank"`` or ``"raw"`` (see above).
    :param beta: sharpness of the ``"exp"`` transform (default 5, the setting the shipped runs
        use; an audit on 10-dimensional quadratics, 20 seeds, found 5, 2 and the rank transform
        about equally fast, so it is a choice, not an optimum).
    :param adapt_cov: adapt the exploration covariance; ``False`` keeps ``sigma^2 I`` fixed.
    :param cov_learning_rate: ``c`` in ``(0, 1]`` above.  The default 0.5 instead of the paper's
        full replacement (``c = 1``) because with ``n_best < dim`` the weighted second moment has
        rank ``< dim`` and full replacement collapses exploration in the other directions to the
        floor at the first update.
    :param min_std: floor of the exploration standard deviation in every direction.
    """

    name = "power"

    def __init__(self, dim, mean=None, sigma=1.0, seed=None, *, n_best: int = 10,
                 reuse: bool = True, transform: str = "exp", beta: float = 5.0,
                 adapt_cov: bool = True, cov_learning_rate: float = 0.5, min_std: float = 0.01):
        super().__init__(dim, mean=mean, sigma=sigma, seed=seed)
        self.n_best = _check_int(n_best, "n_best", 1)
        if not isinstance(reuse, bool):
            raise TypeError(f"reuse must be a bool, got {reuse!r}")
        if not isinstance(adapt_cov, bool):
            raise TypeError(f"adapt_cov must be a bool, got {adapt_cov!r}")
        self.reuse = reuse
        self.transform = _check_choice(transform, "transform", ("exp", "rank", "raw"))
        self.beta = _check_float(beta, "beta", positive=True)
        self.adapt_cov = adapt_cov
        self.cov_learning_rate = _check_float(cov_learning_rate, "cov_learning_rate",
                                              positive=True, maximum=1.0)
        self.min_std = _check_float(min_std, "min_std", positive=True)
        self._settings = {"n_best": self.n_best, "reuse": reuse, "transform": self.transform,
                          "beta": self.beta, "adapt_cov": adapt_cov,
                          "cov_learning_rate": self.cov_learning_rate, "min_std": self.min_std}
        self._memory_x = np.zeros((0, self.dim))
        self._memory_r = np.zeros(0)

    def _weights(self, r: np.ndarray) -> np.ndarray:
        if self.transform == "raw":
            if np.any(r <= 0):
                raise ValueError("returns must be > 0 with transform='raw' (PoWER treats them as "
                                 f"improper probabilities), got min {r.min():.6g}; use "
                                 "transform='exp' or 'rank'")
            return r.copy()
        with np.errstate(over="ignore"):
            spread = float(r.max() - r.min())
        if not math.isfinite(spread):
            raise _unrepresentable_spread(r)
        if spread <= 1e-300 * max(1.0, float(np.abs(r).max())):
            return np.ones_like(r)
        if self.transform == "exp":
            return np.exp(self.beta * (r - r.max()) / spread)
        # tied returns share their mean rank (a stable argsort gave them ranks by batch position, so
        # the update depended on the order of the samples)
        ranks = stats.rankdata(-r, method="average")
        return np.log(r.size + 1.0) - np.log(ranks)

    def tell(self, samples, returns) -> None:
        x = _as_samples(samples, self.dim)
        r = _as_returns(returns, x.shape[0])
        if self.reuse:
            pool_x = np.concatenate([self._memory_x, x])
            pool_r = np.concatenate([self._memory_r, r])
        else:
            pool_x, pool_r = x, r
        order = np.argsort(-pool_r, kind="stable")[: self.n_best]
        sel_x, sel_r = pool_x[order], pool_r[order]
        w = self._weights(sel_r)
        w = w / w.sum()
        offsets = sel_x - self._mean
        new_mean = self._mean + w @ offsets
        if self.adapt_cov:
            sw = (offsets * w[:, None]).T @ offsets
            c = self.cov_learning_rate
            self._cov = _floor_cov((1.0 - c) * self._cov + c * sw, self.min_std)
        self._mean = new_mean
        if self.reuse:
            self._memory_x, self._memory_r = sel_x.copy(), sel_r.copy()
        self.n_iterations += 1
        self.n_evaluations += x.shape[0]
        self.info = {"n_selected": int(sel_r.size), "n_from_memory": int(np.sum(order < (
            pool_r.size - r.size))), "best_return": float(sel_r[0]),
            "n_eff": float(1.0 / np.sum(w ** 2))}

    def _state_arrays(self) -> dict:
        return {"mean": self._mean.copy(), "cov": self._cov.copy(),
                "memory_samples": self._memory_x.copy(), "memory_returns": self._memory_r.copy()}

    def _load_state_arrays(self, state: dict) -> None:
        self._mean = _state_array(state, "mean", (self.dim,))
        self._cov = _check_spd_matrix(_get(state, "cov"), "state['cov']", self.dim)
        mx = np.asarray(_get(state, "memory_samples"), dtype=float).reshape(-1, self.dim)
        mr = np.asarray(_get(state, "memory_returns"), dtype=float).reshape(-1)
        if mx.shape[0] != mr.shape[0]:
            raise ValueError("state['memory_samples'] and state['memory_returns'] have different "
                             f"lengths {mx.shape[0]} and {mr.shape[0]}")
        self._memory_x, self._memory_r = mx.copy(), mr.copy()


# ----------------------------------------------------------------------------- REPS (shared)
def _weighted_cov(residuals: np.ndarray, p: np.ndarray, unbiased: bool) -> np.ndarray:
    s = (residuals * p[:, None]).T @ residuals
    if unbiased:
        denom = 1.0 - float(np.sum(p ** 2))
        if denom > 1e-12:
            s = s / denom
    return symmetrize(s)


_SHRINK_TARGETS = ("scaled_previous", "previous")


def _blend_cov(old: np.ndarray, new: np.ndarray, n_eff: float, prior_count: float,
               min_std: float, target: str) -> np.ndarray:
    """MAP blend ``(nu T + N_eff Sigma_w) / (nu + N_eff)`` with ``T`` the shrinkage target."""
    lam = n_eff / (n_eff + prior_count) if prior_count > 0 else 1.0
    if target == "scaled_previous":
        t_old = float(np.trace(old))
        old = old * (float(np.trace(new)) / t_old) if t_old > 0 else old
    return _floor_cov((1.0 - lam) * old + lam * new, min_std)


def _entropy_bounded(new: np.ndarray, old: np.ndarray, gamma: float, min_std: float) -> np.ndarray:
    """Scale ``new`` up, if needed, to the entropy bound of MORE (Abdolmaleki et al. 2015).

    ``H(new) >= beta = gamma (H(old) - H0) + H0``, ``H0`` the entropy of ``N(., min_std^2 I)``: the
    entropy may fall by at most the fraction ``1 - gamma`` of its distance to that floor per update.
    MORE solves for the bound inside its dual; REPS's weighted ML fit has no entropy term, so here the
    fitted covariance is multiplied by the scalar that meets the bound (its shape is kept).
    """
    dim = new.shape[0]
    h = lambda c: 0.5 * float(np.linalg.slogdet(c)[1])  # noqa: E731  (entropy up to a constant)
    h0 = dim * math.log(min_std)
    beta = gamma * (h(old) - h0) + h0
    deficit = beta - h(new)
    return new * math.exp(2.0 * deficit / dim) if deficit > 0 else new


def _default_prior_count(value, dim: int, target: str) -> float:
    if value is None:
        return float(4 * dim if target == "scaled_previous" else dim)
    return _check_float(value, "cov_prior_count", nonnegative=True)


class _SampleMemory:
    """The last ``k`` batches (for sample reuse) as flat arrays plus batch sizes."""

    def __init__(self, k: int, dim: int, n_context: int = 0):
        self.k, self.dim, self.n_context = k, dim, n_context
        self.x = np.zeros((0, dim))
        self.r = np.zeros(0)
        self.c = np.zeros((0, n_context))
        self.sizes = np.zeros(0, dtype=np.int64)

    def add(self, x, r, c):
        self.x = np.concatenate([self.x, x])
        self.r = np.concatenate([self.r, r])
        self.c = np.concatenate([self.c, c])
        self.sizes = np.append(self.sizes, x.shape[0]).astype(np.int64)
        if self.sizes.size > self.k:
            drop = int(self.sizes[: self.sizes.size - self.k].sum())
            self.x, self.r, self.c = self.x[drop:], self.r[drop:], self.c[drop:]
            self.sizes = self.sizes[-self.k:]

    def count_with(self, n: int) -> int:
        """Number of samples in the memory after adding a batch of ``n``."""
        kept = int(self.sizes[self.sizes.size - (self.k - 1):].sum()) if self.k > 1 else 0
        return kept + n

    def to_state(self) -> dict:
        return {"memory_samples": self.x.copy(), "memory_returns": self.r.copy(),
                "memory_contexts": self.c.copy(), "memory_batch_sizes": self.sizes.copy()}

    def load(self, state: dict) -> None:
        x = np.asarray(_get(state, "memory_samples"), dtype=float).reshape(-1, self.dim)
        r = np.asarray(_get(state, "memory_returns"), dtype=float).reshape(-1)
        c = np.asarray(_get(state, "memory_contexts"), dtype=float).reshape(-1, self.n_context) \
            if self.n_context else np.zeros((x.shape[0], 0))
        sizes = np.asarray(_get(state, "memory_batch_sizes")).astype(np.int64).reshape(-1)
        if not (x.shape[0] == r.shape[0] == c.shape[0] == int(sizes.sum())):
            raise ValueError("state's memory arrays have inconsistent lengths")
        self.x, self.r, self.c, self.sizes = x.copy(), r.copy(), c.copy(), sizes.copy()


_REPS_DOC_COMMON = """
    *Covariance.*  The weighted fit ``Sigma_w`` from ``N_eff = 1 / sum p_i^2`` effective samples is
    singular when ``N_eff <= dim``, and its eigenvalue spread is inflated by sampling noise when
    ``N_eff`` is not much larger than ``dim`` (the smallest eigenvalues come out far too small and
    the search collapses in those directions within a few iterations).  The papers leave this open;
    here the fit is shrunk towards a target ``T`` with ``cov_prior_count`` pseudo-samples ``nu``
    (the MAP estimate under an inverse-Wishart prior with mean ``T``):
    ``Sigma_new = (nu T + N_eff Sigma_w) / (nu + N_eff)``, then an eigenvalue floor ``min_std**2``.
    ``cov_shrink_target``:

    * ``"scaled_previous"`` (default): ``T = Sigma_old * tr(Sigma_w) / tr(Sigma_old)``, the previous
      *shape* at the newly fitted *total variance*.  The total variance is one number and is
      estimated reliably from few samples, so the REPS update sets it fully; only the shape
      (``dim (dim + 1) / 2`` numbers) is regularised.  Default ``nu = 4 dim``.
    * ``"previous"``: ``T = Sigma_old``, which also slows down the change of scale.  Default
      ``nu = dim``.

    ``Sigma_w`` is the weighted second moment of the residuals, divided by ``1 - sum p_i^2`` when
    ``unbiased_cov`` (the reliability-weights correction; the plain weighted ML estimate is biased
    low by that factor at every iteration).

    On 10-40-dimensional quadratics (10-40 samples per update, 50-100 updates) the default
    ``"scaled_previous"`` was the more robust choice when ``N <= dim``, ``"previous"`` with
    ``nu = 2 dim`` when ``N >= 2 dim``; ``epsilon = 1`` converged faster than 0.5 in most settings.
    REPS still converges prematurely more often than CMA-ES (it has no step-size control): the KL
    bound lets the variance shrink at every update.

    *Sample reuse.*  ``n_reuse`` > 1 keeps the last ``n_reuse`` batches and treats them as samples
    of the sampling distribution ``q`` in the dual (a common approximation for data efficiency: the
    older samples come from earlier, slightly different distributions); 1 (default) uses the
    current batch only, the exact algorithm.
"""


# ----------------------------------------------------------------------------- episodic REPS
def _set_reps_settings(opt, epsilon, n_reuse, cov_prior_count, cov_shrink_target, unbiased_cov, min_std):
    """Validate and set the settings the episodic and the contextual REPS share."""
    opt.epsilon = _check_float(epsilon, "epsilon", positive=True)
    opt.n_reuse = _check_int(n_reuse, "n_reuse", 1)
    opt.cov_shrink_target = _check_choice(cov_shrink_target, "cov_shrink_target", _SHRINK_TARGETS)
    opt.cov_prior_count = _default_prior_count(cov_prior_count, opt.dim, opt.cov_shrink_target)
    if not isinstance(unbiased_cov, bool):
        raise TypeError(f"unbiased_cov must be a bool, got {unbiased_cov!r}")
    opt.unbiased_cov = unbiased_cov
    opt.min_std = _check_float(min_std, "min_std", positive=True)


class EpisodicREPS(_GaussianSearch):
    """Episodic Relative Entropy Policy Search with a Gaussian search distribution.

    Peters, Mülling & Altün, "Relative entropy policy search" (AAAI 2010); the episodic form of
    Deisenroth, Neumann & Peters, "A survey on policy search for robotics" (2013), Sec. 2.4.2
    (episodic REPS).  Each update solves

        max_p  sum_i p_i R_i   s.t.  KL(p || q) <= epsilon,  sum_i p_i = 1

    over the samples ``theta_i ~ q`` of the current (and, with ``n_reuse``, the last few) batch(es).
    The solution is ``p_i ∝ exp(R_i / eta)`` with the temperature ``eta`` minimising the dual

        g(eta) = eta epsilon + eta log(1/N sum_i exp(R_i / eta))

    (scipy L-BFGS-B over ``log eta``, returns shifted by their max; see :func:`reps_dual_weights`).
    The new search distribution is the weighted maximum-likelihood Gaussian
    ``mean = sum_i p_i theta_i``, ``Sigma_w = sum_i p_i (theta_i - mean)(theta_i - mean)^T``
    (the survey's weighted maximum-likelihood M-projection, with the covariance regularisation
    below).
""" + _REPS_DOC_COMMON + """
    :param epsilon: KL bound; default 0.5, a moderate step (smaller is more conservative; 1.0 was
        faster on the quadratic benchmarks above).  Must be < ``log N`` to bind.
    :param n_reuse: number of most recent batches used in each update (>= 1).
    :param cov_prior_count: pseudo-count ``nu`` of the covariance prior; ``None`` means ``4 dim``
        (``"scaled_previous"``) or ``dim`` (``"previous"``); 0 gives the plain weighted fit (plus
        the floor).
    :param cov_shrink_target: ``"scaled_previous"`` or ``"previous"`` (see above).
    :param unbiased_cov: divide the weighted second moment by ``1 - sum p_i^2``.
    :param min_std: floor of the search standard deviation in every direction.

    ``info`` after ``tell``: ``eta``, ``kl`` (``KL(p || uniform)``, = ``epsilon`` at the dual
    optimum when the bound binds), ``n_eff``, ``dual_converged``.
    """

    name = "reps"

    def __init__(self, dim, mean=None, sigma=1.0, seed=None, *, epsilon: float = 0.5,
                 n_reuse: int = 1, cov_prior_count: float | None = None,
                 cov_shrink_target: str = "scaled_previous", unbiased_cov: bool = True,
                 min_std: float = 1e-3):
        super().__init__(dim, mean=mean, sigma=sigma, seed=seed)
        _set_reps_settings(self, epsilon, n_reuse, cov_prior_count, cov_shrink_target, unbiased_cov, min_std)
        self._settings = {"epsilon": self.epsilon, "n_reuse": self.n_reuse,
                          "cov_prior_count": self.cov_prior_count,
                          "cov_shrink_target": self.cov_shrink_target, "unbiased_cov": unbiased_cov,
                          "min_std": self.min_std}
        self._memory = _SampleMemory(self.n_reuse, self.dim)
        self.last_weights = np.zeros(0)

    def tell(self, samples, returns) -> None:
        x = _as_samples(samples, self.dim)
        r = _as_returns(returns, x.shape[0])
        if self._memory.count_with(x.shape[0]) < 2:
            raise ValueError("samples must hold at least 2 rows for a REPS update "
                             f"(with the reused batches), got {x.shape[0]}")
        before = self._memory.to_state()
        self._memory.add(x, r, np.zeros((x.shape[0], 0)))
        try:   # an update that fails leaves the optimiser as it was (the batch is not kept for reuse)
            xs, rs = self._memory.x, self._memory.r
            p, info = reps_dual_weights(rs, self.epsilon)
            mean = p @ xs
            sw = _weighted_cov(xs - mean, p, self.unbiased_cov)
            cov = _blend_cov(self._cov, sw, info["n_eff"], self.cov_prior_count,
                             self.min_std, self.cov_shrink_target)
        except BaseException:
            self._memory.load(before)
            raise
        self._cov = cov
        self._mean = mean
        self.last_weights = p
        info.pop("v", None)
        self.info = info
        self.n_iterations += 1
        self.n_evaluations += x.shape[0]

    def _state_arrays(self) -> dict:
        out = {"mean": self._mean.copy(), "cov": self._cov.copy(),
               "last_weights": self.last_weights.copy()}
        out.update(self._memory.to_state())
        return out

    def _load_state_arrays(self, state: dict) -> None:
        self._mean = _state_array(state, "mean", (self.dim,))
        self._cov = _check_spd_matrix(_get(state, "cov"), "state['cov']", self.dim)
        self._memory.load(state)
        self.last_weights = np.asarray(state.get("last_weights", np.zeros(0)), dtype=float).copy()


# ----------------------------------------------------------------------------- contextual REPS
class ContextualREPS(Optimizer):
    """Contextual episodic REPS with a linear-Gaussian upper-level policy.

    Kupcsik, Deisenroth, Peters & Neumann, "Data-efficient generalization of robot skills with
    contextual policy search" (AAAI 2013), and Deisenroth, Neumann & Peters (2013), Sec. 2.4.2
    (contextual episodic REPS).  The upper-level policy is

        pi(theta | s) = N(theta; a + A s, Sigma),

    ``s`` the ``(n_context,)`` context.  Each update maximises ``E_p[R]`` subject to
    ``KL(p(s, theta) || q(s, theta)) <= epsilon`` and to matching the context-feature means
    ``E_p[phi(s)] = mean_i phi(s_i)`` (the context distribution is not the policy's to change).
    The dual is

        g(eta, v) = eta epsilon + v^T phi_hat + eta log(1/N sum_i exp((R_i - v^T phi(s_i)) / eta)),

    minimised with scipy (:func:`reps_dual_weights`); ``V(s) = v^T phi(s)`` is a context-dependent
    baseline and the weights are ``p_i ∝ exp((R_i - V(s_i)) / eta)``.  ``features``:

    * ``"linear"`` (default): ``phi(s) = [1, s]``;
    * ``"quadratic"``: ``phi(s) = [1, s, s_j s_k (j <= k)]``, a better baseline when the return
      depends quadratically on the context, at the price of ``1 + n + n(n+1)/2`` baseline
      parameters to fit per update (so more samples per update);
    * ``"rbf"``: ``phi(s) = [1, s, b(s)]``, ``b`` the normalised Gaussian radial bases
      (:func:`~promp_gym.core.basis.normalised_gaussians`) of each standardised context dimension,
      ``rbf_centres`` centres spread over that dimension's range in the update's samples, standard
      deviation ``rbf_width`` centre spacings: a *localised* baseline for returns whose dependence on
      the context is not one global polynomial (``n rbf_centres`` non-constant features; additive over
      the dimensions, no tensor grid; each dimension's last function is left out, since the
      functions sum to 1 and the constant cancels out of the dual).

    The policy mean stays linear in the context given to :meth:`ask`; to make the *mean* local in a
    raw context ``s``, pass localised features as the context (``context_feature_vector(s, "rbf",
    ...)`` of :mod:`promp_gym.policy`, as :func:`promp_gym.rl.refine` does for a policy with
    ``context_features="rbf"``); the ``"linear"`` baseline over those features is then local too.

    The constant feature cancels out of the dual, and contexts are standardised (batch mean and
    standard deviation) before building ``phi`` (an affine reparametrisation of the same feature
    space, so the weights are unchanged; it only conditions the optimisation).

    The new policy is the weighted linear regression (the survey's weighted ML fit of a
    linear-Gaussian policy)
    ``[a, A] = argmin sum_i p_i ||theta_i - a - A s_i||^2 + ridge ||(A - A_old) D||_F^2`` with
    ``D = diag(std(s))`` (a ridge in standardised contexts, pulling the gain towards its previous
    value when a context direction is unexplored), and ``Sigma_w`` the weighted second moment of the
    regression residuals.
""" + _REPS_DOC_COMMON + """
    :param n_context: number of context dimensions (>= 0; 0 reduces to :class:`EpisodicREPS`).
    :param gain: ``(dim, n_context)`` initial ``A``; default zeros (the policy starts at ``mean``
        for every context).  Use it to start from a context-conditioned imitation policy.
    :param epsilon: KL bound (default 0.5).
    :param features: ``"linear"``, ``"quadratic"`` or ``"rbf"`` context features of the baseline.
    :param rbf_centres: ``"rbf"`` only: centres per context dimension (integer >= 2, default 7).
    :param rbf_width: ``"rbf"`` only: standard deviation in centre spacings (> 0, default 1).
    :param n_reuse: number of most recent batches used in each update.
    :param cov_prior_count: pseudo-count of the covariance prior; ``None`` means ``4 dim``
        (``"scaled_previous"``) or ``dim`` (``"previous"``).
    :param cov_shrink_target: ``"scaled_previous"`` or ``"previous"`` (see above).
    :param unbiased_cov: divide the weighted residual second moment by ``1 - sum p_i^2``.
    :param ridge: ridge on the gain in standardised context units (> 0 keeps the regression
        well-posed when ``N_eff < n_context + 1``).
    :param min_std: floor of the search standard deviation.
    :param residual_dof: with ``unbiased_cov``, also count the regression's fitted coefficients
        in the correction: divide the weighted residual second moment by
        ``1 - sum_i p_i^2 d_i^T G^-1 d_i`` (``d_i = [1, s_i]`` the design row, ``G = sum_i p_i d_i
        d_i^T`` (+ ridge) the weighted Gram matrix), its expectation factor under the weighted
        least-squares fit; it reduces to ``1 - sum p_i^2`` for a constant design and to
        ``(N - k) / N`` for uniform weights and ``k`` coefficients (the textbook residual degrees of
        freedom).  Without it (the default, as before) the residuals of a fit with many context
        features are too small by about ``k / N_eff`` at *every* update, which compounds into a
        premature collapse of the search covariance (e.g. ``k = 9`` coefficients from ``N_eff ~ 37``:
        a factor 0.76 per update).
    :param entropy_gamma: ``None`` (default, as before) or ``gamma`` in (0, 1]: bound the entropy
        of the new search distribution from below as MORE does (Abdolmaleki, Lioutikov, Peters,
        Lau, Reis & Neumann, "Model-based relative entropy stochastic search", NIPS 2015):
        ``H(pi_new) >= gamma (H(pi_old) - H0) + H0``, ``H0`` the entropy at ``min_std``.  REPS alone
        lets the KL-bounded weighted fit shrink the covariance at every update (above); with the bound
        the entropy decays at most geometrically, so the search keeps exploring while the mean still
        has far to go.  ``gamma = 1`` keeps the entropy (the covariance's determinant) fixed.

    ``mean`` is the offset ``a`` (the policy at ``s = 0``); :meth:`mean_for` gives ``a + A s``;
    ``gain`` is ``A``.
    """

    name = "contextual_reps"
    contextual = True

    def __init__(self, dim, mean=None, sigma=1.0, seed=None, *, n_context: int,
                 gain=None, epsilon: float = 0.5, features: str = "linear", n_reuse: int = 1,
                 rbf_centres: int = 7, rbf_width: float = 1.0,
                 cov_prior_count: float | None = None,
                 cov_shrink_target: str = "scaled_previous", unbiased_cov: bool = True,
                 ridge: float = 1e-3, min_std: float = 1e-3, residual_dof: bool = False,
                 entropy_gamma: float | None = None):
        super().__init__(dim, mean=mean, sigma=sigma, seed=seed)
        self.n_context = _check_int(n_context, "n_context", 0)
        if not isinstance(residual_dof, bool):
            raise TypeError(f"residual_dof must be a bool, got {residual_dof!r}")
        self.residual_dof = residual_dof
        self.entropy_gamma = (None if entropy_gamma is None
                              else _check_float(entropy_gamma, "entropy_gamma", positive=True))
        if self.entropy_gamma is not None and self.entropy_gamma > 1:
            raise ValueError(f"entropy_gamma must be None or in (0, 1], got {entropy_gamma!r}")
        _set_reps_settings(self, epsilon, n_reuse, cov_prior_count, cov_shrink_target, unbiased_cov, min_std)
        self.features = _check_choice(features, "features", ("linear", "quadratic", "rbf"))
        self.rbf_centres = _check_int(rbf_centres, "rbf_centres", 2)
        self.rbf_width = _check_float(rbf_width, "rbf_width", positive=True)
        self.ridge = _check_float(ridge, "ridge", nonnegative=True)
        if gain is None:
            self._initial_gain = np.zeros((self.dim, self.n_context))
        else:
            g = np.asarray(gain, dtype=float)
            if g.shape != (self.dim, self.n_context):
                raise ValueError(f"gain must have shape ({self.dim}, {self.n_context}), "
                                 f"got {g.shape}")
            if not np.all(np.isfinite(g)):
                raise ValueError("gain must be finite, got NaN or inf entries")
            self._initial_gain = g.copy()
        self._settings = {"n_context": self.n_context, "epsilon": self.epsilon,
                          "features": self.features, "n_reuse": self.n_reuse,
                          "rbf_centres": self.rbf_centres, "rbf_width": self.rbf_width,
                          "cov_prior_count": self.cov_prior_count,
                          "cov_shrink_target": self.cov_shrink_target,
                          "unbiased_cov": unbiased_cov, "ridge": self.ridge,
                          "min_std": self.min_std, "residual_dof": self.residual_dof,
                          "entropy_gamma": self.entropy_gamma}
        self._a = self._initial_mean.copy()
        self._A = self._initial_gain.copy()
        self._cov = np.eye(self.dim) * self._sigma0 ** 2
        self._memory = _SampleMemory(self.n_reuse, self.dim, self.n_context)
        self.last_weights = np.zeros(0)

    @classmethod
    def _construct(cls, dim, mean, sigma, seed, settings, state):
        return cls(dim, mean=mean, sigma=sigma, seed=seed,
                   gain=np.asarray(_get(state, "initial_gain"), dtype=float).reshape(
                       dim, int(settings["n_context"])), **settings)

    @property
    def mean(self) -> np.ndarray:
        return self._a.copy()

    @property
    def gain(self) -> np.ndarray:
        """``(dim, n_context)`` context gain ``A`` of the policy mean ``a + A s``."""
        return self._A.copy()

    @property
    def cov(self) -> np.ndarray:
        return self._cov.copy()

    def mean_for(self, context) -> np.ndarray:
        """Policy mean ``a + A s`` for one context ``(n_context,)`` or a batch ``(m, n_context)``.

        Returns ``(dim,)`` or ``(m, dim)``.
        """
        c = np.asarray(context, dtype=float)
        if c.ndim == 1 and c.shape == (self.n_context,):
            if not np.all(np.isfinite(c)):
                raise ValueError("context must be finite, got NaN or inf entries")
            return self._a + self._A @ c
        if c.ndim == 2:
            c = _as_contexts(c, c.shape[0], self.n_context, "context")
            return self._a + c @ self._A.T
        raise ValueError(f"context must have shape ({self.n_context},) or (m, {self.n_context}), "
                         f"got {c.shape}")

    def ask(self, n: int, contexts=None) -> np.ndarray:
        """``(n, dim)`` samples ``theta_i ~ N(a + A s_i, Sigma)``, ``contexts`` (n, n_context)."""
        n = self._check_n(n)
        c = _as_contexts(contexts, n, self.n_context)
        chol = _cholesky(self._cov)
        z = self._rng.standard_normal((n, self.dim))
        return self._a + c @ self._A.T + z @ chol.T

    def _features(self, cz: np.ndarray) -> np.ndarray:
        if self.features == "linear" or self.n_context == 0:
            return cz
        if self.features == "rbf":
            cols = [cz]
            for d in range(self.n_context):
                lo, hi = float(cz[:, d].min()), float(cz[:, d].max())
                if hi - lo <= 1e-12:   # one context value in the samples: nothing to localise
                    continue
                centres = np.linspace(lo, hi, self.rbf_centres)
                b = normalised_gaussians(cz[:, d], centres, self.rbf_width * (centres[1] - centres[0]))
                cols.append(b[:, :-1])   # the functions sum to 1: the last one adds only the constant
            return np.concatenate(cols, axis=1)
        j, k = np.triu_indices(self.n_context)
        return np.concatenate([cz, cz[:, j] * cz[:, k]], axis=1)

    def tell(self, samples, returns, contexts=None) -> None:
        """Update from ``(n, dim)`` samples, ``(n,)`` returns, ``(n, n_context)`` contexts."""
        x = _as_samples(samples, self.dim)
        r = _as_returns(returns, x.shape[0])
        c = _as_contexts(contexts, x.shape[0], self.n_context)
        if self._memory.count_with(x.shape[0]) < 2:
            raise ValueError("samples must hold at least 2 rows for a REPS update "
                             f"(with the reused batches), got {x.shape[0]}")
        before = self._memory.to_state()
        self._memory.add(x, r, c)
        try:   # an update that fails leaves the optimiser as it was (the batch is not kept for reuse)
            new_cov, coef, c_std, c_mean, p, info = self._update_from_memory()
        except BaseException:
            self._memory.load(before)
            raise
        n_ctx = self.n_context
        self._cov = new_cov
        gain = (coef[1:].T / c_std) if n_ctx else np.zeros((self.dim, 0))
        self._A = gain
        self._a = coef[0] - gain @ c_mean
        self.last_weights = p
        info.pop("v")  # in standardised-feature coordinates: not meaningful outside this update
        self.info = info
        self.n_iterations += 1
        self.n_evaluations += x.shape[0]

    def _update_from_memory(self):
        """The weighted fit of the samples in memory: ``(cov, coef, c_std, c_mean, p, info)``."""
        xs, rs, cs = self._memory.x, self._memory.r, self._memory.c
        c_mean = cs.mean(axis=0)
        c_std = cs.std(axis=0)
        c_std = np.where(c_std > 1e-12 * np.maximum(1.0, np.abs(c_mean)), c_std, 1.0)
        cz = (cs - c_mean) / c_std
        p, info = reps_dual_weights(rs, self.epsilon, features=self._features(cz))
        # weighted ridge regression in standardised contexts: theta ~ b0 + B cz
        n_ctx = self.n_context
        design = np.concatenate([np.ones((xs.shape[0], 1)), cz], axis=1)
        gram = (design * p[:, None]).T @ design
        rhs = (design * p[:, None]).T @ xs
        if n_ctx:
            reg = np.zeros(1 + n_ctx)
            reg[1:] = self.ridge
            prior = np.zeros((1 + n_ctx, self.dim))
            prior[1:] = (self._A * c_std).T
            gram = gram + np.diag(reg)
            rhs = rhs + reg[:, None] * prior
        try:
            coef = linalg.solve(gram, rhs, assume_a="pos")
        except (linalg.LinAlgError, ValueError):
            coef = linalg.lstsq(gram, rhs)[0]
        resid = xs - design @ coef
        if self.residual_dof and self.unbiased_cov:
            # E[sum p_i r_i r_i^T] = (1 - sum_i p_i^2 d_i^T G^-1 d_i) Sigma for the weighted fit
            try:
                g_inv_d = linalg.solve(gram, design.T, assume_a="pos")
            except (linalg.LinAlgError, ValueError):   # (singular design with ridge 0: as the fit, least squares)
                g_inv_d = linalg.lstsq(gram, design.T)[0]
            lev = float(np.sum(p ** 2 * np.einsum("ij,ji->i", design, g_inv_d)))
            sw = _weighted_cov(resid, p, False) / max(1.0 - lev, 1e-12)
        else:
            sw = _weighted_cov(resid, p, self.unbiased_cov)
        new_cov = _blend_cov(self._cov, sw, info["n_eff"], self.cov_prior_count,
                             self.min_std, self.cov_shrink_target)
        if self.entropy_gamma is not None:
            new_cov = _entropy_bounded(new_cov, self._cov, self.entropy_gamma, self.min_std)
        return new_cov, coef, c_std, c_mean, p, info

    def _state_arrays(self) -> dict:
        out = {"mean": self._a.copy(), "gain": self._A.copy(), "cov": self._cov.copy(),
               "initial_gain": self._initial_gain.copy(), "last_weights": self.last_weights.copy()}
        out.update(self._memory.to_state())
        return out

    def _load_state_arrays(self, state: dict) -> None:
        self._a = _state_array(state, "mean", (self.dim,))
        self._A = np.asarray(_get(state, "gain"), dtype=float).reshape(self.dim, self.n_context)
        self._cov = _check_spd_matrix(_get(state, "cov"), "state['cov']", self.dim)
        self._memory.load(state)
        self.last_weights = np.asarray(state.get("last_weights", np.zeros(0)), dtype=float).copy()


# ----------------------------------------------------------------------------- CMA-ES
class _GeneratorRandn:
    """``randn(*shape)`` drawing from one numpy Generator: the 'randn' option of ``cma``."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


class CMAES(Optimizer):
    """CMA-ES through the ``cma`` package (``cma.CMAEvolutionStrategy``), maximising.

    Hansen & Ostermeier (2001); Hansen, "The CMA evolution strategy: a tutorial" (2016).  Started
    at ``mean`` with step size ``sigma0 = sigma`` (1 in whitened coordinates: the demonstrations'
    spread) and identity covariance (``cma`` perturbs its diagonal by ``1e-5 i`` to break ties);
    ``tell`` passes the *negative* returns, since ``cma``
    minimises.  All other settings are ``cma``'s defaults (e.g. population size
    ``4 + floor(3 ln dim)``), unless given in ``popsize`` / ``cma_options``.  ``cma``'s termination
    criteria are not applied: the training loop decides the budget.

    *Batch size.*  The CMA-ES update ranks one whole population of ``popsize`` samples, and
    ``cma``'s ``tell`` requires exactly the population of the iteration, once.  So
    ``ask(n)`` requires ``n == popsize`` (``ValueError`` otherwise: set ``popsize`` to the number of
    episodes per iteration instead), and ``tell`` requires ``popsize`` samples and a preceding
    ``ask`` (``RuntimeError`` otherwise).  ``ask`` may be repeated before ``tell`` (each call draws
    a new population, as in ``cma``); the samples told need not be the ones asked (``cma`` then
    treats them as injected solutions).

    *Randomness.*  ``cma``'s ``seed`` option calls ``np.random.seed`` and draws from numpy's
    *global* generator: that would reset the global random state of the whole program and make the
    samples depend on whatever else uses ``np.random`` between two calls.  Instead, this class hands
    ``cma`` its own ``numpy.random.Generator`` (seeded with ``seed``) through ``cma``'s ``randn``
    option and sets ``cma``'s ``seed`` to ``nan`` ("do nothing"), so the global state is untouched
    and ``cma``'s seed-0-means-time rule does not apply (seed 0 is an ordinary seed here).

    *Checkpoints.*  ``cma``'s strategy object can only be saved by pickling.  ``state_dict`` stores
    instead the complete ask/tell history (every told population and its returns, the number of
    ``ask`` calls before each ``tell``, pending asks) and the generator's *initial* state;
    ``from_state_dict`` builds a fresh strategy with the same settings and replays the history.
    ``cma`` is deterministic given its random numbers and the told values, so the replayed strategy
    is identical to the saved one; the replay checks this against the saved mean, step size and
    generator state and raises ``ValueError`` if they differ (e.g. a different ``cma`` version).
    The history grows by ``popsize * (dim + 1)`` numbers per iteration and replay costs one
    ``ask``/``tell`` per saved iteration (about 2 ms each for ``dim = 100``, ``popsize = 20``).

    :param popsize: population size (``cma`` option ``popsize``, >= 2); ``None`` for ``cma``'s
        default.
    :param cma_options: further ``cma`` options (JSON-able values), e.g. ``{"CMA_diagonal": True}``;
        ``randn``, ``seed``, ``popsize`` and the verbosity/logging options are set by this class.
    """

    name = "cmaes"
    _RESERVED = ("randn", "seed", "popsize", "verbose", "verb_disp", "verb_log", "verb_plot",
                 "verb_time", "verb_filenameprefix", "verb_append")

    def __init__(self, dim, mean=None, sigma=1.0, seed=None, *, popsize: int | None = None,
                 cma_options: dict | None = None):
        super().__init__(dim, mean=mean, sigma=sigma, seed=seed)
        import cma  # the optional heavy import only when CMA-ES is used

        self._cma = cma
        if popsize is not None:
            popsize = _check_int(popsize, "popsize", 2)
        cma_options = {} if cma_options is None else dict(cma_options)
        bad = sorted(set(cma_options) & set(self._RESERVED))
        if bad:
            raise ValueError(f"cma_options must not set {bad}: they are set by CMAES "
                             "(use popsize= for the population size)")
        try:
            json.dumps(cma_options, allow_nan=False)
        except (TypeError, ValueError) as err:
            raise ValueError("cma_options must hold JSON values only (they are saved in the "
                             f"checkpoint state), got {cma_options!r}: {err}") from None
        self._settings = {"popsize": popsize, "cma_options": cma_options}
        self._initial_rng_state = self._rng.bit_generator.state
        self._es = self._new_strategy()
        self.popsize = int(self._es.popsize)
        self._hist_x: list[np.ndarray] = []
        self._hist_r: list[np.ndarray] = []
        self._hist_asks: list[int] = []
        self._pending_asks = 0

    def _new_strategy(self):
        opts = dict(self._settings["cma_options"])
        opts.update({"randn": _GeneratorRandn(self._rng), "seed": float("nan"),
                     "verbose": -9, "verb_disp": 0, "verb_log": 0, "verb_plot": 0,
                     "verb_time": False})
        if self._settings["popsize"] is not None:
            opts["popsize"] = self._settings["popsize"]
        return self._cma.CMAEvolutionStrategy(self._initial_mean.copy(), self._sigma0, opts)

    @property
    def required_batch_size(self) -> int:
        return self.popsize

    @property
    def mean(self) -> np.ndarray:
        return np.array(self._es.mean, dtype=float)

    @property
    def step_size(self) -> float:
        """CMA-ES's global step size sigma."""
        return float(self._es.sigma)

    @property
    def cov(self) -> np.ndarray:
        """``sigma^2 D C D``: ``cma``'s step size, diagonal scaling ``D`` and covariance ``C``."""
        c = getattr(self._es.sm, "covariance_matrix", None)   # None with CMA_diagonal: C is diagonal
        c = (np.diag(np.broadcast_to(np.asarray(getattr(self._es.sm, "variances", 1.0), dtype=float), (self.dim,)))
             if c is None else np.array(c, dtype=float))
        d = np.broadcast_to(np.asarray(self._es.sigma_vec.scaling, dtype=float), (self.dim,))
        return float(self._es.sigma) ** 2 * (d[:, None] * c * d[None, :])

    def _ask_raw(self) -> np.ndarray:
        return np.array(self._es.ask(), dtype=float)

    def ask(self, n: int | None = None) -> np.ndarray:
        """The population, ``(popsize, dim)``; ``n`` must be ``None`` or ``popsize``."""
        if n is not None:
            n = self._check_n(n)
            if n != self.popsize:
                raise ValueError(
                    f"n must equal the CMA-ES population size {self.popsize}, got {n}: the update "
                    "ranks one whole population; construct CMAES(popsize=n) to evaluate n "
                    "episodes per iteration")
        x = self._ask_raw()
        self._pending_asks += 1
        return x

    def tell(self, samples, returns) -> None:
        x = _as_samples(samples, self.dim)
        if x.shape[0] != self.popsize:
            raise ValueError(f"samples must have shape ({self.popsize}, {self.dim}) (one CMA-ES "
                             f"population), got {x.shape}")
        r = _as_returns(returns, x.shape[0])
        if self._pending_asks == 0:
            raise RuntimeError("tell() needs a preceding ask(): CMA-ES updates once per asked "
                               "population")
        self._tell_raw(x, r)
        self._hist_x.append(x)
        self._hist_r.append(r)
        self._hist_asks.append(self._pending_asks)
        self._pending_asks = 0
        self.n_iterations += 1
        self.n_evaluations += x.shape[0]
        self.info = {"step_size": float(self._es.sigma), "best_return": float(r.max())}

    def _tell_raw(self, x: np.ndarray, r: np.ndarray) -> None:
        self._es.tell([row.copy() for row in x], (-r).tolist())

    def _state_arrays(self) -> dict:
        hx = (np.concatenate(self._hist_x) if self._hist_x else np.zeros((0, self.dim)))
        hr = (np.concatenate(self._hist_r) if self._hist_r else np.zeros(0))
        return {"mean": self.mean, "step_size": float(self._es.sigma),
                "history_samples": hx, "history_returns": hr,
                "history_batch_sizes": np.array([len(a) for a in self._hist_r], dtype=np.int64),
                "history_asks": np.array(self._hist_asks, dtype=np.int64),
                "pending_asks": int(self._pending_asks),
                "initial_rng_state": self._initial_rng_state,
                "cma_version": str(getattr(self._cma, "__version__", "unknown"))}

    def _load_state_arrays(self, state: dict) -> None:
        hx = np.asarray(_get(state, "history_samples"), dtype=float).reshape(-1, self.dim)
        hr = np.asarray(_get(state, "history_returns"), dtype=float).reshape(-1)
        sizes = np.asarray(_get(state, "history_batch_sizes")).astype(np.int64).reshape(-1)
        asks = np.asarray(_get(state, "history_asks")).astype(np.int64).reshape(-1)
        pending = int(_get(state, "pending_asks"))
        if not (hx.shape[0] == hr.shape[0] == int(sizes.sum())) or asks.shape != sizes.shape:
            raise ValueError("state's CMA-ES history arrays have inconsistent lengths")
        if np.any(sizes != self.popsize):
            raise ValueError(f"state's CMA-ES history has populations of sizes "
                             f"{sorted(set(sizes.tolist()))}, this optimiser has popsize "
                             f"{self.popsize}")
        # replay into a fresh strategy driven by a generator in the initial state
        self._initial_rng_state = _get(state, "initial_rng_state")
        self._rng = _rng_from_state(self._initial_rng_state)
        self._es = self._new_strategy()
        self._hist_x, self._hist_r, self._hist_asks = [], [], []
        start = 0
        for size, n_asks in zip(sizes.tolist(), asks.tolist()):
            for _ in range(n_asks):
                self._ask_raw()
            x, r = hx[start:start + size].copy(), hr[start:start + size].copy()
            self._tell_raw(x, r)
            self._hist_x.append(x)
            self._hist_r.append(r)
            self._hist_asks.append(n_asks)
            start += size
        for _ in range(pending):
            self._ask_raw()
        self._pending_asks = pending
        saved_mean = _state_array(state, "mean", (self.dim,))
        saved_sigma = float(_get(state, "step_size"))
        saved_rng = _get(state, "rng_state")
        ok = (np.allclose(self.mean, saved_mean, rtol=1e-9, atol=1e-12)
              and math.isclose(float(self._es.sigma), saved_sigma, rel_tol=1e-9)
              and self._rng.bit_generator.state == _rng_from_state(saved_rng).bit_generator.state)
        if not ok:
            raise ValueError(
                "replaying the saved CMA-ES history did not reproduce the saved strategy (saved "
                f"with cma {state.get('cma_version')!r}, installed cma "
                f"{getattr(self._cma, '__version__', 'unknown')!r})")


# ----------------------------------------------------------------------------- registry
OPTIMIZERS: dict[str, type[Optimizer]] = {
    PoWER.name: PoWER,
    EpisodicREPS.name: EpisodicREPS,
    CMAES.name: CMAES,
    ContextualREPS.name: ContextualREPS,
}


def make_optimizer(name: str, dim: int, mean=None, sigma: float = 1.0, seed=None,
                   **kwargs) -> Optimizer:
    """Build the optimiser registered as ``name`` (see :data:`OPTIMIZERS`).

    :param name: ``"power"``, ``"reps"``, ``"cmaes"`` or ``"contextual_reps"`` (case-insensitive).
    :param kwargs: algorithm settings of that class (e.g. ``epsilon=0.5``, ``popsize=20``,
        ``n_context=2``).
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a string, one of {sorted(OPTIMIZERS)}, got {name!r}")
    key = name.strip().lower()
    if key not in OPTIMIZERS:
        raise ValueError(f"name must be one of {sorted(OPTIMIZERS)}, got {name!r}")
    return OPTIMIZERS[key](dim, mean=mean, sigma=sigma, seed=seed, **kwargs)


def optimizer_from_state(state: dict) -> Optimizer:
    """Rebuild any registered optimiser from its :meth:`Optimizer.state_dict` (dispatch on name)."""
    return Optimizer.from_state_dict(state)
