"""Mixture of model-free primitives with time offsets (thesis Sec. 3.3.7, Eq. 3.26-3.29).

Each primitive ``j`` is a :class:`~promp_gym.control.model_free.ModelFreeProMP` run on the
shifted time ``z(t) = t + b`` (Eq. 3.26) with a Gaussian prior over its offset,
``b ~ N(mu_b,j, sigma_b,j^2)`` (Eq. 3.27).  The marginal over ``b`` (Eq. 3.28) is
approximated by ``L`` offsets per primitive; during reproduction the primitive and
offset of highest likelihood are selected (Eq. 3.29) and the action is that
primitive's model-free controller at the shifted phase.

Decisions the thesis leaves open, with their reasons:

* **Offset samples.**  Instead of random draws from the prior, the ``L`` offsets are
  its quantiles ``mu_b + sigma_b Phi^-1((i + 1/2) / L)``: a deterministic sample of the
  same distribution that covers it evenly with few points (``L`` odd contains ``mu_b``).
  Explicit offsets can be given instead.
* **Likelihood of the history.**  Eq. 3.29 scores the current state only.  Observed
  states carry noise the smooth basis does not represent, and several primitives can
  agree at one instant (all three box-pushing primitives start alike), so the score
  here accumulates the per-step log-likelihoods of the observed history,
  ``S_t = memory * S_(t-1) + log p(ytilde_t | b_i; theta_j)``: ``memory = 1`` (default) is
  the sum over the whole history (the steps treated as independent given ``b, theta``),
  ``memory = 0`` is Eq. 3.29 literally.  The per-step likelihood is that of the
  observable state ``[q, qdot, s]`` -- sensor readings included, they are what tells
  contact from no contact -- under the primitive's state marginal widened by the
  controller's regularisation and the demonstrations' residual noise ``Sigma_y``
  (Eq. 3.7-3.8).
  The likelihoods are those of the controllers' ``reference`` distribution (by default
  each primitive as demonstrated, before any conditioning).
* **Limitation of the independent-steps score.**  Low-variance stretches dominate it.
  A movement whose start is delayed while the plant noise keeps acting (a PD controller
  holding the start) is, at the primitive's start phase, wider than the primitive
  allows, and the score then prefers too small an offset (tests' double integrator:
  median -0.05 s for a true -0.10 s); a start that is truly held still is recovered
  (-0.10 s).
* **Phase range.**  Shifted phases outside ``[0, 1]`` are clipped: a primitive that
  is late holds its start, one that is early holds its end.

Call :meth:`PrimitiveMixture.act` once per step, in order; a row whose step index is
0 starts a new episode (its scores are cleared), and :meth:`reset` clears all rows.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.special import ndtri

from ..core.checks import flag, generator, is_number, real_array
from .model_free import ModelFreeController, ModelFreeProMP, _act, _batch, _log_likelihood, _positive

__all__ = ["PrimitiveMixture", "offset_samples", "estimate_offsets"]


def offset_samples(mean: float, std: float, n: int) -> np.ndarray:
    """``n`` quantiles ``mean + std Phi^-1((i + 1/2) / n)`` of ``N(mean, std^2)`` (a single ``mean`` if ``std == 0``)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n_offsets must be an integer >= 1, got {n!r}")
    if not is_number(mean):   # not float(): True was an offset of 1 s
        raise ValueError(f"offset_mean must be a finite number of seconds, got {mean!r}")
    mean = float(mean)
    std = _positive("offset_std", std, allow_zero=True)
    if std == 0 or n == 1:
        return np.array([mean])
    return mean + std * ndtri((np.arange(n) + 0.5) / n)


def _per_primitive(name, value, n):
    a = real_array(value)
    if a is None:   # True, "0.1": refused, not cast
        raise ValueError(f"{name} must be a number or one number per primitive ({n}), got {value!r}")
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a number or one value per primitive ({n}), got shape {a.shape}")
    return a


def estimate_offsets(promp: ModelFreeProMP, states, candidates, sensors=None, dt: float | None = None,
                     regularization=(1e-6, 1e-4, 1e-6)) -> np.ndarray:
    """Most likely time offset ``b`` of each observed trajectory under ``promp`` (for fitting Eq. 3.27).

    :param promp: the primitive.
    :param states: ``(N, T + 1, 2 d)`` observed ``[q, qdot]``.
    :param candidates: offsets in seconds to score, ``(L,)``.
    :param sensors: ``(N, T + 1, n_s)`` sensor readings (when the primitive has sensors).
    :return: ``(N,)`` offsets; their mean and standard deviation are ``mu_b, sigma_b``.
    """
    try:
        x = np.asarray(states, dtype=float)
    except ValueError:   # ragged: numpy's "inhomogeneous shape"
        raise ValueError(f"states must be one (N, T + 1, {2 * promp.n_dof}) array: trajectories of equal length "
                         "(score ragged ones one at a time)") from None
    if x.ndim != 3 or x.shape[2] != 2 * promp.n_dof:
        raise ValueError(f"states must have shape (N, T + 1, {2 * promp.n_dof}), got {x.shape}")
    if promp.n_sensor:
        if sensors is None:
            raise ValueError("sensors must be given: the primitive models sensor channels")
        s = np.asarray(sensors, dtype=float)
        if s.shape[:2] != x.shape[:2] or s.shape[2] != promp.n_sensor:
            raise ValueError(f"sensors must have shape {x.shape[:2] + (promp.n_sensor,)}, got {s.shape}")
        x = np.concatenate([x, s], axis=2)
    cands = np.atleast_1d(np.asarray(candidates, dtype=float))
    if cands.ndim != 1 or cands.size == 0 or not np.all(np.isfinite(cands)):
        raise ValueError(f"candidates must be a non-empty 1-D array of finite offsets, got {candidates!r}")
    scores = np.empty((x.shape[0], cands.size))
    for i, b in enumerate(cands):
        ctl = ModelFreeController(promp, dt=dt, horizon=x.shape[1], time_offset=b, regularization=regularization,
                                  correction=False)
        tab = ctl.tables
        ll = _log_likelihood(tab["state_whiten"][None], tab["state_logdet"][None], x - tab["lik_mean"][None], False)
        scores[:, i] = ll.sum(axis=1)
    return cands[np.argmax(scores, axis=1)]


def _is_default(value, default) -> bool:
    try:
        return bool(np.all(np.asarray(value, dtype=float) == default))
    except (TypeError, ValueError):
        return False


class PrimitiveMixture:
    """A set of model-free primitives with time offsets, selected online by likelihood (Eq. 3.26-3.29).

    :param primitives: :class:`ModelFreeProMP` s with the same numbers of DoFs, sensors and controls.
    :param offset_mean, offset_std: prior ``N(mu_b, sigma_b^2)`` of each primitive's offset in
        seconds (a number for all, or one per primitive).
    :param n_offsets: offsets per primitive (quantiles of the prior; see :func:`offset_samples`).
    :param offsets: explicit offsets instead: a sequence of 1-D arrays, one per primitive.
    :param dt: control step (default the first primitive's ``dt``).
    :param horizon: number of steps (default from the first primitive's duration).
    :param memory: forgetting factor of the accumulated log-likelihood in ``[0, 1]`` (module docstring).
    :param seed: seed of the control noise when :meth:`act` gets no ``rng``.
    :param controller_kwargs: settings of the primitives' :class:`ModelFreeController` s
        (``regularization``, ``kp``, ``kd``, ``alpha``, ``beta``, ``correction``, ...).

    After :meth:`act`: :attr:`selected_primitive` ``(B,)`` indices, :attr:`selected_offset`
    ``(B,)`` seconds, :attr:`scores` ``(B, P, L)`` and the correction statistics of
    :class:`ModelFreeController` (:attr:`last_correction_weight`, :attr:`correction_fraction`).
    """

    def __init__(self, primitives: Sequence[ModelFreeProMP], offset_mean=0.0, offset_std=0.0, n_offsets: int = 11,
                 offsets=None, dt: float | None = None, horizon: int | None = None, memory: float = 1.0,
                 seed: int | None = None, **controller_kwargs):
        prims = list(primitives) if isinstance(primitives, (list, tuple)) else None
        if not prims or not all(isinstance(p, ModelFreeProMP) for p in prims):
            raise TypeError("primitives must be a non-empty list of ModelFreeProMP")
        ref = prims[0]
        for j, p in enumerate(prims[1:], 1):
            if (p.n_dof, p.n_sensor, p.n_control) != (ref.n_dof, ref.n_sensor, ref.n_control):
                raise ValueError(f"primitives[{j}] has (n_dof, n_sensor, n_control) = {(p.n_dof, p.n_sensor, p.n_control)}"
                                 f", primitives[0] has {(ref.n_dof, ref.n_sensor, ref.n_control)}")
        if "time_offset" in controller_kwargs:
            raise ValueError("time_offset is set per offset sample; give offset_mean/offset_std or offsets")
        controller_kwargs.pop("seed", None)
        self.primitives = prims
        n_p = len(prims)
        if offsets is None:
            means = _per_primitive("offset_mean", offset_mean, n_p)
            stds = _per_primitive("offset_std", offset_std, n_p)
            samples = [offset_samples(m, s, n_offsets) for m, s in zip(means, stds)]
        else:
            # (offset_std and n_offsets were ignored silently beside explicit offsets)
            given = [k for k, v, d in (("offset_mean", offset_mean, 0.0), ("offset_std", offset_std, 0.0),
                                       ("n_offsets", n_offsets, 11)) if not _is_default(v, d)]
            if given:
                raise ValueError(f"offsets are given explicitly: leave out {', '.join(given)} (they describe the "
                                 "prior the offsets would otherwise be drawn from)")
            if not isinstance(offsets, (list, tuple)) or len(offsets) != n_p:
                raise ValueError(f"offsets must be a list of one 1-D array per primitive ({n_p})")
            samples = []
            for j, o in enumerate(offsets):
                o = np.atleast_1d(np.asarray(o, dtype=float))
                if o.ndim != 1 or o.size == 0 or not np.all(np.isfinite(o)):
                    raise ValueError(f"offsets[{j}] must be a non-empty 1-D array of finite seconds, got {o!r}")
                samples.append(o)
        if not is_number(memory) or not 0.0 <= memory <= 1.0:
            raise ValueError(f"memory must be a number in [0, 1], got {memory!r}")
        self.memory = float(memory)
        n_l = max(len(s) for s in samples)
        # pad shorter offset lists by repeating an offset; padded hypotheses are masked out
        self.offsets = np.array([np.r_[s, np.full(n_l - len(s), s[-1])] for s in samples])      # (P, L)
        self._valid = np.array([[i < len(s) for i in range(n_l)] for s in samples])
        if dt is None:
            # the first primitive's step for all (as documented): each controller took its own primitive's,
            # so a primitive recorded at another step ran at another speed
            if ref.dt is None:
                raise ValueError("dt must be given: the first primitive has no step of its own")
            dt = ref.dt
        self.controllers = [[ModelFreeController(p, dt=dt, horizon=horizon, time_offset=b, **controller_kwargs)
                             for b in row] for p, row in zip(prims, self.offsets)]
        first = self.controllers[0][0]
        self.dt, self.horizon = first.dt, first.horizon
        for j, row in enumerate(self.controllers):
            if row[0].horizon != self.horizon:
                raise ValueError(f"primitive {j} gives a horizon of {row[0].horizon} steps, primitive 0 "
                                 f"{self.horizon}: pass horizon")
        self.tables = {k: np.stack([np.stack([c.tables[k] for c in row]) for row in self.controllers])
                       for k in first.tables}                                              # (P, L, H, ...)
        self.kp, self.kd = first.kp, first.kd
        self.alpha, self.beta, self.likelihood = first.alpha, first.beta, first.likelihood
        self.correction = first.correction
        self.n_state = ref.n_state
        self.rng = generator(seed, "seed")
        self._scores = None
        self.selected_primitive = self.selected_offset = self.selected_offset_index = None
        self.last_correction_weight = None
        self.correction_steps = self.total_steps = 0

    @property
    def n_primitives(self) -> int:
        return len(self.primitives)

    @property
    def correction_fraction(self) -> float:
        """Fraction of the (state, step) pairs at which the correction dominated (1 - sigma > 0.5)."""
        return self.correction_steps / self.total_steps if self.total_steps else 0.0

    def reset(self) -> None:
        """Forget the observed history of every row (start new episodes) and the statistics."""
        self._scores = None
        self.correction_steps = self.total_steps = 0

    def log_likelihoods(self, y, t) -> np.ndarray:
        """``log p(ytilde_t | b_i; theta_j)`` of states ``y (B, n)`` at steps ``t``: ``(B, P, L)``."""
        yb, tb, _ = _batch(y, t, self.n_state, self.horizon, what="[q, qdot, s]")
        tab = self.tables
        mean = np.moveaxis(tab["lik_mean"][:, :, tb], 2, 0)                   # (B, P, L, n)
        whiten = np.moveaxis(tab["state_whiten"][:, :, tb], 2, 0)             # (B, P, L, n, n)
        logdet = np.moveaxis(tab["state_logdet"][:, :, tb], 2, 0)             # (B, P, L)
        return _log_likelihood(whiten, logdet, yb[:, None, None, :] - mean, relative=False)

    @property
    def scores(self):
        """Accumulated log-likelihood of each row's history per (primitive, offset): ``(B, P, L)`` (or None)."""
        if self._scores is None:
            return None
        return np.where(self._valid[None], self._scores, -np.inf)

    def observe(self, y, t):
        """Add the states ``y`` at steps ``t`` to the history; return the selected ``(primitive, offset index)``.

        Rows whose ``t`` is 0 start a new history.
        """
        yb, tb, _ = _batch(y, t, self.n_state, self.horizon, what="[q, qdot, s]")
        ll = self.log_likelihoods(yb, tb)
        raw_t = np.broadcast_to(np.asarray(t), (yb.shape[0],))
        if self._scores is None or self._scores.shape[0] != yb.shape[0]:
            if self._scores is not None and np.any(raw_t != 0):
                raise ValueError(f"y has {yb.shape[0]} rows but the mixture tracks {self._scores.shape[0]} "
                                 "episodes: start new episodes at t = 0 or call reset()")
            self._scores = np.zeros_like(ll)
        prev = np.where((raw_t == 0)[:, None, None], 0.0, self._scores)
        self._scores = self.memory * prev + ll
        flat = self.scores.reshape(len(yb), -1).argmax(axis=1)
        j, i = np.unravel_index(flat, self.offsets.shape)
        self.selected_primitive = j
        self.selected_offset = self.offsets[j, i]
        self.selected_offset_index = i
        return j, i

    def act(self, y, t, rng: np.random.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Observe ``y = [q, qdot, s]`` at step ``t`` and act with the most likely primitive and offset.

        :param y: ``(n,)`` or ``(B, n)`` observable states.
        :param t: step index (int or one per row); 0 starts a new episode for that row.
        :param rng: generator of the control noise (default the mixture's own, ``seed``).
        :param deterministic: the selected primitive's conditional mean action (no ``Sigma_u`` noise).
        :return: ``(m,)`` or ``(B, m)`` actions.
        """
        yb, tb, single = _batch(y, t, self.n_state, self.horizon, what="[q, qdot, s]")
        j, i = self.observe(yb, np.broadcast_to(np.asarray(t), (yb.shape[0],)))
        rows = {k: v[j, i, tb] for k, v in self.tables.items()}
        u, w = _act(rows, yb, np.arange(len(yb)), self.rng if rng is None else rng, flag("deterministic", deterministic),
                    self.primitives[0].n_dof, self.kp, self.kd, self.alpha, self.beta, self.likelihood,
                    self.correction)
        self.last_correction_weight = w
        self.correction_steps += int(np.count_nonzero(w > 0.5))
        self.total_steps += w.shape[0]
        return u[0] if single else u
