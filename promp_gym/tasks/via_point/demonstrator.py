"""Exact stochastic optimal controller of the via-point task (the demonstrator).

The via-point task is linear-quadratic-Gaussian: dynamics ``x' = A x + B u + B eps``
and cost Eq. 2.4.  With the affine state ``x = [q, qdot, 1]`` the via-point costs
``via_weight * ||q - q*||^2`` are quadratic forms, and the finite-horizon,
time-varying LQR from the backward Riccati recursion

    P_T = Q_T,   K_t = -(R + B^T P_{t+1} B)^-1 B^T P_{t+1} A,
    P_t = Q_t + A^T P_{t+1} (A + B K_t),   c_t = c_{t+1} + tr(B^T P_{t+1} B Sigma_eps)

is optimal also under the additive noise (certainty equivalence); its expected cost
from the fixed start ``x_0`` is exactly ``x_0^T P_0 x_0 + c_0``.  The thesis generated
its demonstrations with the approximate inference controller of Toussaint (2009),
which for a linear-Gaussian problem computes the same controller.
"""
from __future__ import annotations

import numpy as np

from ...core.checks import real_array

__all__ = ["LQRDemonstrator"]


class LQRDemonstrator:
    """Time-varying LQR for a :class:`~promp_gym.tasks.via_point.env.ViaPointEnv`.

    :param env: the (unwrapped) via-point environment whose cost is optimised.
    :param bias: added to every via-point target the controller aims at (the
        demonstrator's mistake, for imperfect demonstrations): a number or one per DoF; default 0.
    """

    def __init__(self, env, bias=0.0):
        env = getattr(env, "unwrapped", env)
        self.env = env
        d, dt, n = env.n_dof, env.dt, 2 * env.n_dof + 1
        a = np.eye(n)
        a[:d, d:2 * d] = dt * np.eye(d)
        b = np.zeros((n, d))
        b[d:2 * d] = dt * np.eye(d)
        r = env.action_cost * np.eye(d)
        noise = (env.noise_std ** 2 / dt) * np.eye(d)
        offset = real_array(bias)
        # a number or one per DoF: True, "0.5" or NaN were aimed at (NaN actions recorded, a bias of 1.0)
        if offset is None or offset.ndim > 1 or (offset.ndim == 1 and offset.shape != (d,)) \
                or not np.all(np.isfinite(offset)):
            raise ValueError(f"bias must be a finite number or {d} finite numbers (one per DoF), got {bias!r}")
        targets = env.via_targets + offset
        qs = np.zeros((env.horizon + 1, n, n))
        for s, q in zip(env.via_steps, targets):
            h = np.zeros((d, n))
            h[:, :d] = np.eye(d)
            h[:, -1] = -q
            qs[s] += env.via_weight * h.T @ h
        p = qs[-1].copy()
        const = 0.0
        gains = np.zeros((env.horizon, d, n))
        for t in range(env.horizon - 1, -1, -1):
            const += float(np.trace(b.T @ p @ b @ noise))
            k = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
            gains[t] = k
            p = qs[t] + a.T @ p @ (a + b @ k)
            p = 0.5 * (p + p.T)
        x0 = np.concatenate([env.start_position, np.zeros(d), [1.0]])
        self.gains = gains
        self.value_matrix = p
        self.expected_cost = float(x0 @ p @ x0 + const)
        self.noise_cost = const

    def act(self, obs, t: int) -> np.ndarray:
        """Optimal action for observation ``obs`` at step ``t``."""
        d = self.env.n_dof
        x = np.concatenate([np.asarray(obs, dtype=float)[: 2 * d], [1.0]])
        return self.gains[min(int(t), len(self.gains) - 1)] @ x


def cost_over_optimal(row: dict, env) -> float:
    """Table 2.2's figure for an evaluation row of this task: the mean episode cost (Eq. 2.4) over
    the optimal controller's exact expected cost (:class:`LQRDemonstrator` without bias, from the
    Riccati recursion) on the same env.  1 is optimal; the thesis's ProMP (ridge) has 1.135."""
    return float(row["info_means"]["episode_cost"]) / LQRDemonstrator(env).expected_cost


def make_demonstrator(env, **kwargs):
    """Factory used by :func:`promp_gym.collect_demonstrations`."""
    return LQRDemonstrator(env, **kwargs)
