"""Description of a plant for the model-based controller (thesis Eq. 2.27).

Tasks describe their dynamics with :class:`LinearDynamics`: the continuous-time
linearisation ``ydot = A y + B u + c`` that Eq. 2.27 discretises as
``y' = (I + A dt) y + B dt u + c dt``, the step ``dt``, the intensity of the plant's
own control noise ``Sigma'_u`` (the ``eps_u ~ N(0, Sigma_u / dt)`` of Eq. 2.28; Eq. 2.45
subtracts it), and how the plant's reported velocity relates to its positions
(``velocity="forward"`` for an explicit Euler plant, ``"backward"`` for semi-implicit
Euler, ``"analytic"`` for a continuous-time view).  Non-linear plants provide a
callable ``linearize(y, t) -> (A, B, c)`` that is evaluated online at the current state.

Kept in ``core`` so that tasks can describe themselves without importing ``control``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .checks import count, is_number, positive
from .learning import check_psd

__all__ = ["LinearDynamics"]


def _matrix(name: str, value) -> np.ndarray:
    """``value`` as a finite 2-D float matrix; a scalar is a (1, 1) matrix.  A 1-D array is
    refused: (2,) could mean a column (2, 1) or a row (1, 2), and guessing the row for an input
    matrix ``B`` of a 2-state plant would blame ``A``'s shape."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got shape {a.shape}"
                         + (f" (for a column write {name}.reshape(-1, 1))" if a.ndim == 1 else ""))
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN or inf entries")
    return a


@dataclass
class LinearDynamics:
    """Continuous-time (possibly state-dependent) linear model ``ydot = A y + B u + c``.

    :param A: ``(n, n)`` system matrix (ignored when ``linearize`` is given).
    :param B: ``(n, m)`` input matrix.
    :param c: ``(n,)`` drift.
    :param dt: control step in seconds.
    :param system_noise: ``(m, m)`` intensity ``Sigma'_u`` of the plant's control noise
        (``u + eps``, ``eps ~ N(0, Sigma'_u / dt)``).
    :param velocity: how the plant's velocity relates to its positions (see module doc).
    :param linearize: optional ``(y, t) -> (A, B, c)`` for non-linear plants.
    """

    A: np.ndarray
    B: np.ndarray
    c: Optional[np.ndarray] = None
    dt: float = 0.01
    system_noise: Optional[np.ndarray] = None
    velocity: str = "forward"
    linearize: Optional[Callable] = field(default=None, repr=False)

    def __post_init__(self):
        self.B = _matrix("B", self.B)
        n, m = self.B.shape
        self.A = _matrix("A", self.A)
        if self.A.shape != (n, n):
            raise ValueError(f"A must have shape ({n}, {n}) to match B {self.B.shape}, got {self.A.shape}")
        if self.c is None:
            self.c = np.zeros(n)
        else:
            self.c = np.asarray(self.c, dtype=float)
            if self.c.size != n:
                raise ValueError(f"c must have shape ({n},) to match B {self.B.shape}, got {self.c.shape}")
            self.c = self.c.reshape(n)
            if not np.all(np.isfinite(self.c)):
                raise ValueError(f"c must be finite, got {self.c}")
        if not is_number(self.dt) or self.dt <= 0:
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        self.dt = float(self.dt)
        if self.system_noise is None:
            self.system_noise = np.zeros((m, m))
        self.system_noise = np.atleast_2d(np.asarray(self.system_noise, dtype=float))
        if self.system_noise.shape != (m, m):
            raise ValueError(f"system_noise must have shape ({m}, {m}), got {self.system_noise.shape}")
        if not np.all(np.isfinite(self.system_noise)):
            raise ValueError("system_noise must be finite, got NaN or inf entries")
        # an intensity (a covariance per second): symmetric positive semi-definite, zero allowed
        check_psd(self.system_noise, "system_noise")
        if self.velocity not in ("analytic", "forward", "backward"):
            raise ValueError(f"velocity must be 'analytic', 'forward' or 'backward', got {self.velocity!r}")
        if self.linearize is not None and not callable(self.linearize):
            raise TypeError(f"linearize must be a callable (y, t) -> (A, B, c), got {type(self.linearize).__name__}")

    @property
    def n_state(self) -> int:
        return self.B.shape[0]

    @property
    def n_control(self) -> int:
        return self.B.shape[1]

    @property
    def is_time_invariant(self) -> bool:
        return self.linearize is None

    def discrete(self, y=None, t: float = 0.0):
        """``(A_d, B_d, c_d) = (I + A dt, B dt, c dt)`` at state ``y`` (Eq. 2.27)."""
        if self.linearize is None:
            a, b, c = self.A, self.B, self.c
        else:
            a, b, c = self.linearize(y, t)
            a, b, c = np.asarray(a, float), np.asarray(b, float), np.asarray(c, float)
            n, m = self.B.shape
            if a.shape != (n, n) or b.shape != (n, m) or c.shape != (n,):
                raise ValueError(f"linearize must return A ({n}, {n}), B ({n}, {m}) and c ({n},) like the model's "
                                 f"own, got {a.shape}, {b.shape} and {c.shape}")
        return np.eye(a.shape[-1]) + a * self.dt, b * self.dt, c * self.dt

    @classmethod
    def double_integrator(cls, n_dof: int, dt: float, noise_std: float = 0.0,
                          velocity: str = "forward") -> "LinearDynamics":
        """``qddot = u`` per DoF with control noise intensity ``noise_std**2``."""
        n_dof = count("n_dof", n_dof)
        noise_std = positive("noise_std", noise_std, allow_zero=True)
        a = np.zeros((2 * n_dof, 2 * n_dof))
        a[:n_dof, n_dof:] = np.eye(n_dof)
        b = np.vstack([np.zeros((n_dof, n_dof)), np.eye(n_dof)])
        return cls(a, b, None, dt, noise_std ** 2 * np.eye(n_dof), velocity)
