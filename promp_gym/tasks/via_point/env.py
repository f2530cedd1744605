"""The via-point task: the thesis' running example (Sec. 2.4.1, Fig. 2.2, Table 2.2)."""
from __future__ import annotations

from typing import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ...core.checks import action_vector, count, positive, real_array
from ...core.dynamics import LinearDynamics

__all__ = ["ViaPointEnv", "DEFAULT_VIA_POINTS", "COMBINATION_VIA_POINTS", "UNSTABLE_COST"]

#: (time in s, position) of the via-points of the reproduction experiment.
DEFAULT_VIA_POINTS = ((0.4, 1.0), (0.7, -0.5))
#: via-points of the second task of the combination experiment (Sec. 2.4.3, Fig. 2.5).
COMBINATION_VIA_POINTS = ((0.2, 0.6), (0.9, -0.8))
#: cost charged for a step on which the simulation blew up (non-finite state or cost).
UNSTABLE_COST = 1e12


class ViaPointEnv(gym.Env):
    """
    ## Description

    The running example of Paraschos' thesis (Sec. 2.4.1, Fig. 2.2, Table 2.2): a point
    mass per DoF, a linear double integrator under acceleration control with Wiener
    process noise on the action, has to pass through via-points at given times while
    spending little control effort.  The cost of an episode is Eq. 2.4,

        C = sum_via via_weight * ||q(t_via) - q*||^2 + sum_t action_cost * ||u_t||^2,

    where ``u_t`` is the commanded action clipped to ``[-max_action, max_action]``, the
    acceleration the plant receives (the noise is not charged).  The thesis gives
    no numbers for this set-up; the defaults below are this package's choice and all
    are arguments.  The demonstrator (:mod:`.demonstrator`) is the exact stochastic
    optimal controller of this linear-quadratic-Gaussian problem.

    The plant is integrated with explicit Euler steps
    ``q' = q + dt * qdot``, ``qdot' = qdot + dt * (u + eps)``, ``eps ~ N(0, noise_std^2 / dt)``,
    so the velocity it reports is the forward difference of its positions
    (:meth:`dynamics_model` says so to the model-based controller).

    ## Action Space

    ``Box(-max_action, max_action, (n_dof,), float64)``

    | Num | Action                           | Min         | Max        | Unit   |
    |-----|----------------------------------|-------------|------------|--------|
    | i   | commanded acceleration of DoF i  | -max_action | max_action | m/s^2  |

    ## Observation Space

    ``Box(-inf, inf, (2 * n_dof + 1,), float64)``

    | Num            | Observation                  | Unit |
    |----------------|------------------------------|------|
    | 0..n-1         | position q of each DoF       | m    |
    | n..2n-1        | velocity qdot of each DoF    | m/s  |
    | 2n             | phase t / duration in [0, 1] | -    |

    ## Rewards

    ``reward_t = -(action_cost * ||u_t||^2 + via_weight * ||q_{t+1} - q*||^2 [t+1 is a via-point step])``,
    so the return is minus the cost of Eq. 2.4.

    ## Success

    ``info["is_success"]`` (final step) is True when every via-point is met within
    ``tolerance`` in every DoF: ``max |q(t_via) - q*| <= tolerance``.  Under the default
    noise the optimal controller's via-point errors have a standard deviation of about
    0.032 m and a deliberate bias of up to 0.018 m (it trades accuracy for effort), so
    the default tolerance 0.1 m is met by the optimal controller in about 99% of
    episodes (``scripts/bench_via_point.py`` reports the measured rate).

    ## Starting State

    ``(q, qdot) = (start_position, 0)`` exactly (default 0): all variability comes from
    the plant noise.  ``reset`` takes no options (a non-empty ``options`` dict is an error).

    ## Episode End

    The episode terminates after ``round(duration / dt)`` actions (the phase is part
    of the observation, so the end is part of the task, not a time limit), or earlier
    if the state stops being finite or the action is not (``info["sim_unstable"] = True``;
    that step is charged ``UNSTABLE_COST`` = 1e12, so returns stay finite).

    ## Info

    Every step: ``cost`` (this step's cost), ``phase``, ``action_clipped`` (an entry of the
    action was outside ``[-max_action, max_action]`` and was clipped, in the dynamics and the
    cost alike).  Final step: ``is_success``,
    ``episode_cost``, ``via_errors`` (``(n_via, n_dof)`` signed errors ``q - q*``),
    ``max_via_error``, ``action_cost_total``, ``via_cost_total``.

    ## Arguments

    ``gym.make("promp_gym/ViaPoint-v0", n_dof=1, dt=0.01, duration=1.0, noise_std=4.0,
    via_points=((0.4, 1.0), (0.7, -0.5)), via_weight=1e6, action_cost=0.5,
    tolerance=0.1, start_position=0.0, max_action=1e4, render_mode=None)``

    ``via_points`` is a sequence of ``(time, position)`` pairs; a position may be a scalar
    (all DoFs) or a sequence of ``n_dof`` values.  Times must be multiples of ``dt``.
    ``render_mode="rgb_array"``: :meth:`render` returns a 240 x 320 (height x width) RGB plot of
    the positions so far and the via-points (matplotlib, no display needed);
    ``metadata["render_fps"]`` is ``1 / dt`` rounded, one frame per step (it was 30 whatever ``dt``).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}   # 1 / dt of the default dt; per env: 1 / dt
    #: units of the state's positions and velocities (figures; the arm tasks' joints are in rad)
    state_units = ("m", "m/s")

    def __init__(self, n_dof: int = 1, dt: float = 0.01, duration: float = 1.0, noise_std: float = 4.0,
                 via_points: Sequence = DEFAULT_VIA_POINTS, via_weight: float = 1e6,
                 action_cost: float = 0.5, tolerance: float = 0.1, start_position=0.0,
                 max_action: float = 1e4, render_mode: str | None = None):
        count("n_dof", n_dof)
        for name, val in (("dt", dt), ("duration", duration), ("max_action", max_action), ("tolerance", tolerance)):
            positive(name, val)
        for name, val in (("noise_std", noise_std), ("via_weight", via_weight), ("action_cost", action_cost)):
            positive(name, val, allow_zero=True)
        horizon = duration / dt
        if abs(horizon - round(horizon)) > 1e-6:
            raise ValueError(f"duration ({duration}) must be a multiple of dt ({dt})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.n_dof, self.dt, self.duration = int(n_dof), float(dt), float(duration)
        self.horizon = int(round(horizon))
        self.noise_std, self.via_weight, self.action_cost = float(noise_std), float(via_weight), float(action_cost)
        self.tolerance, self.max_action = float(tolerance), float(max_action)
        self.render_mode = render_mode
        # one frame per step: a video of an episode plays in real time (RecordVideo reads render_fps)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.dt)))
        try:
            raw = real_array(start_position)
            if raw is None:   # True was a start of 1.0, "0.5" one of 0.5
                raise TypeError
            self.start_position = np.broadcast_to(raw, (self.n_dof,)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"start_position must be a scalar or {self.n_dof} values (one per DoF), "
                             f"got {start_position!r}") from None
        if not np.all(np.isfinite(self.start_position)):
            raise ValueError(f"start_position must be finite, got {start_position!r}")
        self.via_steps, self.via_targets = self._parse_via_points(via_points)
        self.via_times = self.via_steps * self.dt
        self.action_space = spaces.Box(-self.max_action, self.max_action, (self.n_dof,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (2 * self.n_dof + 1,), np.float64)
        self._y = np.zeros(2 * self.n_dof)
        self._t = 0
        self._ended = True         # no episode before reset(); set again when one ends (horizon, blow-up)
        self._trajectory: list[np.ndarray] = []

    def _parse_via_points(self, via_points):
        def number(x):   # not float(): "0.4" and True were taken
            a = real_array(x)
            if a is None:
                raise TypeError
            return a

        try:
            pairs = [(float(number(t).reshape(())), np.broadcast_to(number(q), (self.n_dof,)).copy())
                     for t, q in via_points]
        except (TypeError, ValueError):
            raise ValueError("via_points must be a sequence of (time, position) pairs with scalar or "
                             f"n_dof={self.n_dof} positions, got {via_points!r}") from None
        steps, targets = [], []
        if not pairs:
            raise ValueError("via_points must contain at least one (time, position) pair, got an empty sequence")
        for t, q in sorted(pairs, key=lambda p: p[0]):
            if not np.isfinite(t):
                raise ValueError(f"via-point time must be finite, got {t}")
            s = t / self.dt
            if abs(s - round(s)) > 1e-6 or not 0 < round(s) <= self.horizon:
                raise ValueError(f"via-point time {t} must be a multiple of dt={self.dt} in (0, {self.duration}]")
            if not np.all(np.isfinite(q)):
                raise ValueError(f"via-point position at t={t} must be finite, got {q}")
            steps.append(int(round(s)))
            targets.append(q)
        if len(set(steps)) != len(steps):
            raise ValueError(f"via_points has two via-points at the same time: {via_points!r}")
        return np.array(steps, dtype=int), np.array(targets).reshape(len(steps), self.n_dof)

    # ----------------------------------------------------------------- model
    def dynamics_model(self) -> LinearDynamics:
        """The plant for the model-based controller: a double integrator, forward-difference velocity."""
        return LinearDynamics.double_integrator(self.n_dof, self.dt, self.noise_std, velocity="forward")

    def state_from_observation(self, obs) -> np.ndarray:
        """``y = [q, qdot]`` from an observation (or a batch of them)."""
        return np.asarray(obs, dtype=float)[..., : 2 * self.n_dof]

    # ------------------------------------------------------------------- API
    def _obs(self):
        return np.concatenate([self._y, [self._t / self.horizon]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:     # None and {} (what vector envs pass) are fine
            raise ValueError(f"options: this task has no reset options, got {options!r}")
        super().reset(seed=seed)
        self._y = np.concatenate([self.start_position, np.zeros(self.n_dof)])
        self._t = 0
        self._ended = False
        self._cost = 0.0
        self._action_cost_total = 0.0
        self._via_cost_total = 0.0
        self._via_errors = np.full((len(self.via_steps), self.n_dof), np.nan)
        self._trajectory = [self._y.copy()]
        return self._obs(), {"phase": 0.0}

    def step(self, action):
        if self._ended:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        # (None would become NaN, scored as a blow-up: it is a caller's mistake, as is another shape)
        u = action_vector(action, self.n_dof, "joint accelerations")
        if not np.all(np.isfinite(u)):
            u = np.where(np.isfinite(u), u, 0.0)
            unstable = True
        else:
            unstable = False
        # the plant and the cost both take the clipped action; info says when it was clipped
        clipped = bool(np.any(np.abs(u) > self.max_action))
        u = np.clip(u, -self.max_action, self.max_action)
        d = self.n_dof
        eps = self.np_random.normal(0.0, self.noise_std / np.sqrt(self.dt), d)
        q, qd = self._y[:d], self._y[d:]
        self._y = np.concatenate([q + self.dt * qd, qd + self.dt * (u + eps)])
        self._t += 1
        step_action_cost = self.action_cost * float(u @ u)
        step_via_cost = 0.0
        hit = np.flatnonzero(self.via_steps == self._t)
        for i in hit:
            err = self._y[:d] - self.via_targets[i]
            self._via_errors[i] = err
            step_via_cost += self.via_weight * float(err @ err)
        cost = step_action_cost + step_via_cost
        self._trajectory.append(self._y.copy())
        unstable = unstable or not np.all(np.isfinite(self._y)) or not np.isfinite(cost)
        if unstable:
            # a blown-up step is charged UNSTABLE_COST (finite, so returns stay usable) and
            # ends the episode; the totals in info add up to the charged cost
            self._y = np.where(np.isfinite(self._y), self._y, 0.0)
            step_action_cost = float(np.nan_to_num(step_action_cost, nan=UNSTABLE_COST, posinf=UNSTABLE_COST))
            step_via_cost = float(np.nan_to_num(step_via_cost, nan=UNSTABLE_COST, posinf=UNSTABLE_COST))
            cost = max(step_action_cost + step_via_cost, UNSTABLE_COST)
            step_via_cost = cost - step_action_cost
        self._action_cost_total += step_action_cost
        self._via_cost_total += step_via_cost
        self._cost += cost
        terminated = self._t >= self.horizon or unstable
        self._ended = terminated
        info = {"cost": cost, "phase": self._t / self.horizon, "action_clipped": clipped}
        if unstable:
            info["sim_unstable"] = True
        if terminated:
            max_err = float(np.nanmax(np.abs(self._via_errors))) if np.all(np.isfinite(self._via_errors)) else np.inf
            info.update({"is_success": bool(not unstable and max_err <= self.tolerance),
                         "episode_cost": self._cost, "via_errors": self._via_errors.copy(),
                         "max_via_error": max_err, "action_cost_total": self._action_cost_total,
                         "via_cost_total": self._via_cost_total})
        return self._obs(), -cost, terminated, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(4, 3), dpi=80)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        traj = np.array(self._trajectory).reshape(-1, 2 * self.n_dof)   # (before reset: no samples yet)
        t = np.arange(len(traj)) * self.dt
        for j in range(self.n_dof):
            ax.plot(t, traj[:, j], lw=1.5)
        for s, q in zip(self.via_steps, self.via_targets):
            ax.plot(np.full(self.n_dof, s * self.dt), q, "ks", ms=4)
        ax.set_xlim(0, self.duration)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("q [m]")
        fig.tight_layout()
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()
