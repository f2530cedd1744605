"""Normalised basis functions over the phase (thesis Sec. 2.4.1, Eq. 2.5-2.7).

A basis maps phases ``z`` to the activations ``phi(z)`` of ``n_basis`` normalised
functions (Eq. 2.7) and to their analytic derivatives with respect to ``z`` up to
third order.  Derivatives with respect to time follow from the chain rule with the
phase speed ``zdot`` (Eq. 2.5): ``d^k phi / dt^k = phi^(k)(z) * zdot**k`` for a
constant speed.

Both bases are written as ``b_i(z) = exp(u_i(z))`` with

* Gaussian (stroke-based):   ``u_i = -(z - c_i)^2 / (2 h)``          (Eq. 2.6, left)
* von Mises (rhythmic):      ``u_i = cos(2 pi (z - c_i)) / h``       (Eq. 2.6, right)

so one quotient-rule implementation gives the normalised activations and their
derivatives for both.  The exponent is shifted by its maximum over ``i`` before
exponentiation, which leaves the normalised values unchanged and avoids underflow
for narrow bases.

Decisions the thesis leaves open (all parameters):

* ``h`` in Eq. 2.6 is a *variance* (the Gaussian is ``exp(-(z-c)^2 / (2h))``).  The
  default width for the Gaussian basis is ``h = (width_factor * spacing)**2`` with
  ``spacing = 1 / (n_basis - 1)`` and ``width_factor = 1.0``: the nominal spacing of the
  centres over ``[0, 1]`` is one standard deviation.
* Centres of the Gaussian basis are spread uniformly over ``[-2h, 1 + 2h]`` as the
  thesis states (Sec. 2.4.1), so neighbouring centres lie ``(1 + 4h) / (n_basis - 1)``
  apart, ``(1 + 4h)`` standard deviations at the default width: about one for many
  functions (``h`` small), but 2 for ``n_basis = 3`` and 5 for ``n_basis = 2`` (``h = 1``:
  centres at -2 and 3; over ``[0, 1]`` the first function falls only from 0.92 to 0.08, a
  shallow logistic ramp that cannot follow a straight line); use more functions, or a smaller
  ``width_factor``, for such fits.
* Von Mises centres are spread uniformly over ``[0, 1)`` since the phase is periodic.
"""
from __future__ import annotations

import abc
import math

import numpy as np

from .checks import positive

__all__ = ["Basis", "GaussianBasis", "VonMisesBasis", "basis_from_config", "normalised_gaussians", "phase"]

_DOMAIN_TOL = 1e-9


def phase(t, duration: float, speed: float = 1.0) -> np.ndarray:
    """Phase of a stroke ``z = speed * t / duration`` (Eq. 2.5 with ``zdot = speed / T``).

    :param t: times in seconds.
    :param duration: the nominal duration ``T`` of the movement in seconds (> 0).
    :param speed: temporal modulation factor; ``> 1`` executes faster.
    """
    duration = positive("duration (seconds)", duration)
    speed = positive("speed", speed)
    return np.asarray(t, dtype=float) * (speed / duration)


class Basis(abc.ABC):
    """Base class of the normalised bases; subclasses define the exponent ``u(z)``."""

    periodic: bool = False
    kind: str = ""

    def __init__(self, n_basis: int, width: float, centers: np.ndarray):
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
        positive("width", width)
        self.n_basis = int(n_basis)
        self.width = float(width)
        self.centers = np.asarray(centers, dtype=float)

    # -- exponent and its derivatives: (..., K) arrays, order 0..3 ---------------
    @abc.abstractmethod
    def _exponent(self, z: np.ndarray):
        """The exponent ``u`` of ``b = exp(u)`` and its first three z-derivatives, each ``(..., K)``."""

    def _exponent0(self, z: np.ndarray) -> np.ndarray:
        """The exponent alone, shifted so that its maximum is 0 (overflow-safe)."""
        u = self._exponent(z)[0]
        return u - u.max(axis=-1, keepdims=True)

    def values_at(self, z: float) -> np.ndarray:
        """Activations ``phi(z)`` at one phase, ``(n_basis,)`` (the fast path of conditioning)."""
        if not math.isfinite(z) or (not self.periodic and (z < -_DOMAIN_TOL or z > 1 + _DOMAIN_TOL)):
            self.check_phase(np.array([z]))          # raises with the standard message
        b = np.exp(self._exponent0(np.array([z])[:, None]))[0]
        b /= b.sum()
        return b

    def check_phase(self, z, name: str = "z") -> np.ndarray:
        """Return ``z`` as a float array, raising ``ValueError`` if it leaves the domain."""
        z = np.asarray(z, dtype=float)
        if z.size == 0:
            return z
        lo, hi = z.min(), z.max()
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"{name} must be finite phases, got non-finite values")
        if not self.periodic and (lo < -_DOMAIN_TOL or hi > 1 + _DOMAIN_TOL):
            raise ValueError(
                f"{name} must lie in the basis' domain [0, 1], got values in "
                f"[{z.min():.6g}, {z.max():.6g}]")
        return z

    def __call__(self, z, derivative: int = 0, check: bool = True) -> np.ndarray:
        """Normalised activations (Eq. 2.7) or their ``derivative``-th z-derivative.

        :param z: phases, any shape ``S``.
        :param derivative: 0, 1, 2 or 3.
        :param check: raise if a phase is outside ``[0, 1]`` (stroke bases).  Internal
            callers evaluating a step past the end (finite differences) pass False.
        :return: array of shape ``S + (n_basis,)``.
        """
        return self.all_derivatives(z, derivative, check=check)[derivative]

    def all_derivatives(self, z, max_order: int = 3, check: bool = True):
        """List ``[phi, phi', ..., phi^(max_order)]``, each ``S + (n_basis,)``."""
        # an int: True was order 1, and 2.0 passed this test and failed at the list index, unnamed
        if isinstance(max_order, (bool, np.bool_)) or not isinstance(max_order, (int, np.integer)) \
                or max_order not in (0, 1, 2, 3):
            raise ValueError(f"derivative must be 0, 1, 2 or 3, got {max_order!r}")
        z = self.check_phase(z) if check else np.asarray(z, dtype=float)
        if max_order == 0:
            b = np.exp(self._exponent0(z[..., None]))
            b /= b.sum(-1, keepdims=True)
            return [b]
        u, u1, u2, u3 = self._exponent(z[..., None])
        b = np.exp(u - u.max(axis=-1, keepdims=True))
        # derivatives of the unnormalised b = exp(u)
        b1 = u1 * b
        b2 = (u2 + u1 ** 2) * b
        b3 = (u3 + 3 * u1 * u2 + u1 ** 3) * b
        g = b.sum(-1, keepdims=True)
        g1, g2, g3 = b1.sum(-1, keepdims=True), b2.sum(-1, keepdims=True), b3.sum(-1, keepdims=True)
        # phi = b / g; Leibniz on b = phi * g
        p0 = b / g
        out = [p0]
        if max_order >= 1:
            p1 = (b1 - p0 * g1) / g
            out.append(p1)
        if max_order >= 2:
            p2 = (b2 - 2 * p1 * g1 - p0 * g2) / g
            out.append(p2)
        if max_order >= 3:
            p3 = (b3 - 3 * p2 * g1 - 3 * p1 * g2 - p0 * g3) / g
            out.append(p3)
        return out

    def config(self) -> dict:
        """JSON-serialisable description; ``basis_from_config`` inverts it."""
        return {"kind": self.kind, "n_basis": self.n_basis, "width": self.width}

    def __eq__(self, other) -> bool:
        return (isinstance(other, Basis) and self.kind == other.kind
                and self.n_basis == other.n_basis and np.isclose(self.width, other.width)
                and np.allclose(self.centers, other.centers))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_basis={self.n_basis}, width={self.width:.6g})"


class GaussianBasis(Basis):
    """Normalised Gaussian basis for strokes (Eq. 2.6 left, Eq. 2.7).

    :param n_basis: number of functions ``K`` (>= 2).
    :param width: the variance ``h`` of Eq. 2.6.  Default ``(width_factor / (K - 1))**2``.
    :param width_factor: width in units of the nominal centre spacing ``1 / (K - 1)``,
        used only when ``width`` is None.
    """

    kind = "gaussian"

    def __init__(self, n_basis: int, width: float | None = None, width_factor: float = 1.0):
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
        if width is None:
            width_factor = positive("width_factor", width_factor)
            width = (width_factor / (n_basis - 1)) ** 2
        width = positive("width", width)
        # centres uniformly in [-2h, 1 + 2h] (Sec. 2.4.1)
        super().__init__(n_basis, width, np.linspace(-2 * width, 1 + 2 * width, int(n_basis)))

    def _exponent(self, z):
        d = z - self.centers
        h = self.width
        u = -d ** 2 / (2 * h)
        return u, -d / h, np.full_like(d, -1.0 / h), np.zeros_like(d)

    def _exponent0(self, z):
        u = (z - self.centers) ** 2
        u *= -0.5 / self.width
        u -= u.max(axis=-1, keepdims=True)
        return u


class VonMisesBasis(Basis):
    """Normalised von Mises basis for rhythmic movements (Eq. 2.6 right, Eq. 2.7).

    Periodic in ``z`` with period 1; centres at ``i / K``.

    :param n_basis: number of functions ``K`` (>= 2).
    :param width: ``h`` of Eq. 2.6 (a smaller ``h`` gives narrower bumps).  Default
        from ``width_factor``.
    :param width_factor: ``h = width_factor * (2 pi / K)**2`` when ``width`` is None,
        which makes each bump's curvature at its centre match a Gaussian of standard
        deviation ``width_factor**0.5`` centre spacings.
    """

    kind = "von_mises"
    periodic = True

    def __init__(self, n_basis: int, width: float | None = None, width_factor: float = 1.0):
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
        if width is None:
            width_factor = positive("width_factor", width_factor)
            width = width_factor * (2 * np.pi / n_basis) ** 2
        super().__init__(n_basis, positive("width", width), np.arange(int(n_basis)) / int(n_basis))

    def _exponent(self, z):
        a = 2 * np.pi * (z - self.centers)
        h = self.width
        w = 2 * np.pi
        c, s = np.cos(a), np.sin(a)
        return c / h, -w * s / h, -w ** 2 * c / h, w ** 3 * s / h


def basis_from_config(config: dict) -> Basis:
    """Rebuild a basis from ``Basis.config()``; raises ``ValueError`` for unknown kinds."""
    if not isinstance(config, dict) or "kind" not in config:
        raise ValueError(f"basis config must be a dict with a 'kind', got {config!r}")
    kinds = {"gaussian": GaussianBasis, "von_mises": VonMisesBasis}
    if config["kind"] not in kinds:
        raise ValueError(f"basis kind must be one of {sorted(kinds)}, got {config['kind']!r}")
    missing = [k for k in ("n_basis", "width") if k not in config]
    if missing:
        raise ValueError(f"basis config {config!r} is missing {', '.join(missing)}")
    # as they are: the constructor refuses n_basis=10.7 (int() made it 10) or a width of "0.1"
    return kinds[config["kind"]](config["n_basis"], width=config["width"])


def normalised_gaussians(x, centres, std) -> np.ndarray:
    """Normalised Gaussian activations of scalar inputs (Eq. 2.7 over any real variable).

    ``b_k(x) = exp(-(x - c_k)^2 / (2 std^2)) / sum_j exp(-(x - c_j)^2 / (2 std^2))`` for inputs
    ``x`` of any shape and ``K`` centres; returns ``x.shape + (K,)``, rows summing to 1.  Unlike
    :class:`GaussianBasis` the input is not a phase (no domain check): outside the centres the
    nearest edge function tends to 1, so a map linear in ``b(x)`` extrapolates as a constant.
    The exponent is shifted by its maximum before exponentiation (no underflow far outside).
    """
    c = np.asarray(centres, dtype=float).reshape(-1)
    u = -0.5 * ((np.asarray(x, dtype=float)[..., None] - c) / float(std)) ** 2
    e = np.exp(u - u.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)
