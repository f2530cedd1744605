"""The non-linear quad-link via-point task (thesis Sec. 3.4.4, Fig. 3.5-3.7)."""
from __future__ import annotations

import numpy as np

from ...core.checks import positive
from ...robots import planar_arm
from ._base import PlanarArmEnv

__all__ = ["QuadLinkViaPointEnv", "QUAD_LINK_VIA_POINTS", "QUAD_LINK_START", "QUAD_LINK_END"]

#: joint angles at the start (rad): the arm hangs down and to the right, slightly bent.
QUAD_LINK_START = (-1.2, 0.3, 0.3, 0.3)
#: (time in s, end-effector (x, z) in m) of the two task-space via-points.
QUAD_LINK_VIA_POINTS = ((0.3, (2.0, -2.2)), (0.8, (2.6, -0.8)))
#: where the demonstrator's movement comes to rest at the end of the episode (not part of success).
QUAD_LINK_END = (2.4, -0.5)


class QuadLinkViaPointEnv(PlanarArmEnv):
    """
    ## Description

    Sec. 3.4.4 of Paraschos' thesis, the "non-linear quad-link pendulum": the planar arm of
    :mod:`promp_gym.robots.planar_arm` (four 1 m, 1 kg links, joint-torque control) moves
    in the vertical x-z plane, so gravity and the Coriolis forces are the main
    non-linearities.  Its end-effector has to pass two task-space via-points, at t = 0.3 s
    and t = 0.8 s.  The dynamics are unknown to the model-free controller of Ch. 3; the
    demonstrator (:class:`~.demonstrator.QuadLinkViaPointDemonstrator`) solves inverse
    kinematics for joint-space via-points with a random posture preference, draws
    minimum-jerk joint trajectories through them and tracks them with an inverse-dynamics
    controller, so that the demonstrations are wide in joint space and narrow at the
    via-points in task space (Fig. 3.5-3.6).

    Physics step 2 ms (``implicitfast``), control step ``dt`` = 10 ms, episode 1.0 s = 100 steps.

    ## Action Space

    ``Box(-limit, limit, (4,), float64)``: joint torques in N m, limits (300, 200, 120, 60)
    from base to tip (clipped).

    ## Observation Space

    ``Box(-inf, inf, (9,), float64)``

    | Num | Observation                                                   | Unit  |
    |-----|---------------------------------------------------------------|-------|
    | 0-3 | joint angles q (base first, relative to the previous link; all 0: along +x) | rad |
    | 4-7 | joint velocities qdot                                          | rad/s |
    | 8   | phase t / duration in [0, 1]                                   | -     |

    ## Rewards

    ``r_t = -1e-4 ||u_t||^2``, and ``-via_weight ||p_ee - p*||^2`` on the step that reaches a
    via-point time (``p_ee`` the end-effector (x, z); ``via_weight`` 100 by default).  With the
    default a miss by the 0.05 m tolerance costs 0.25 against an effort of about 180 per episode:
    the return ranks policies by effort.  Episodic RL on this task (``promp-gym train``) raises
    ``via_weight`` so that the return ranks them by their via-point errors.

    ## Success

    ``info["is_success"]`` (final step) is True when the end-effector is within ``tolerance``
    (default 0.05 m, Euclidean in the x-z plane) of both via-points at their times.

    ## Starting State

    Joint angles ``QUAD_LINK_START`` = (-1.2, 0.3, 0.3, 0.3) rad (end-effector at (2.76, -2.58) m)
    plus uniform noise in ``[-reset_noise_scale, reset_noise_scale]`` (default 0.01 rad);
    velocities zero.  ``reset`` takes no options (a non-empty ``options`` dict is an error).

    ## Episode End

    The episode terminates after 100 steps, or when the simulation becomes unstable
    (``info["sim_unstable"] = True``, reward of that step -1e6).

    ## Info

    Every step: ``phase``, ``ee_position``, ``action_clipped`` (a torque was outside the action
    space and was clipped, as the reward's effort term sees it).  Final step: ``is_success``, ``via_errors``
    (``(2, 2)`` signed errors ``p_ee - p*``, NaN for a via-point not reached), ``via_distances``,
    ``max_via_error``.

    ## Arguments

    ``gym.make("promp_gym/QuadLinkViaPoint-v1", via_points=((0.3, (2.0, -2.2)), (0.8, (2.6, -0.8))),
    tolerance=0.05, reset_noise_scale=0.01, via_weight=100.0, render_mode=None, width=480, height=480)``

    Via-point times must be multiples of 0.01 s in (0, 1] s, positions within the arm's reach.

    ## Version History

    * v0: initial version.
    * v1: the end-effector position (``ee_position``, the via-point errors, the reward and
      the success test) is the forward kinematics of the joint angles after the step; v0 read
      MuJoCo's ``site_xpos``, which ``mj_step`` computes before it integrates, i.e. the position one
      2-ms physics substep earlier (6 mm on average, 11 mm at most on the shipped quad-link policy,
      whose success went from 95 to 98 of 100; ``scripts/diagnose_ee_reading.py``).
      Dynamics, observations and demonstrations are unchanged.
    """

    def __init__(self, via_points=QUAD_LINK_VIA_POINTS, tolerance: float = 0.05, reset_noise_scale: float = 0.01,
                 via_weight: float = 100.0, render_mode: str | None = None, width: int = 480, height: int = 480):
        self.tolerance = positive("tolerance", tolerance)
        self.via_weight = positive("via_weight", via_weight, allow_zero=True)
        self.reset_noise_scale = positive("reset_noise_scale", reset_noise_scale, allow_zero=True)
        xml = planar_arm.planar_arm_xml(model_name="quad_link_via_point",
                                        extra_worldbody=self._via_sites(via_points))
        camera = {"lookat": np.array([1.2, 0.0, -1.0]), "distance": 9.0, "azimuth": 90.0, "elevation": 0.0}
        super().__init__(xml, frame_skip=5, obs_dim=2 * self.n_dof + 1, duration=1.0, render_mode=render_mode,
                         width=width, height=height, camera_config=camera)
        self.via_steps, self.via_targets = self._parse_via_points(via_points)
        self.via_times = self.via_steps * self.dt
        self.init_qpos[: self.n_dof] = QUAD_LINK_START

    @staticmethod
    def _via_sites(via_points):
        try:
            pts = [(float(t), tuple(float(v) for v in p)) for t, p in via_points]
        except (TypeError, ValueError):
            raise ValueError("via_points must be a sequence of (time, (x, z)) pairs, "
                             f"got {via_points!r}") from None
        return "".join(f'    <site name="via{i}" pos="{p[0]:.6g} 0 {p[1]:.6g}" size="0.08" rgba="0.1 0.7 0.2 0.6"/>\n'
                       for i, (_, p) in enumerate(pts) if len(p) == 2)

    def _parse_via_points(self, via_points):
        try:
            pairs = [(float(t), np.asarray(p, dtype=float)) for t, p in via_points]
        except (TypeError, ValueError):
            raise ValueError("via_points must be a sequence of (time, (x, z)) pairs, "
                             f"got {via_points!r}") from None
        if not pairs:
            raise ValueError("via_points must contain at least one (time, (x, z)) pair, got an empty sequence")
        steps, targets = [], []
        reach = self.n_dof * planar_arm.LINK_LENGTH
        for t, p in sorted(pairs, key=lambda x: x[0]):
            s = t / self.dt
            if not np.isfinite(t) or abs(s - round(s)) > 1e-6 or not 0 < round(s) <= self.horizon:
                raise ValueError(f"via_points: time {t} must be a multiple of dt={self.dt} in (0, {self.duration}]")
            if p.shape != (2,) or not np.all(np.isfinite(p)):
                raise ValueError(f"via_points: position at t={t} must be 2 finite numbers (x, z), got {p.tolist()}")
            if np.linalg.norm(p) >= 0.98 * reach:
                raise ValueError(f"via_points: position {p.tolist()} at t={t} is out of the arm's reach "
                                 f"({0.98 * reach:.3g} m from the base)")
            steps.append(int(round(s)))
            targets.append(p)
        if len(set(steps)) != len(steps):
            raise ValueError(f"via_points has two via-points at the same time: {via_points!r}")
        return np.array(steps, dtype=int), np.array(targets)

    # ------------------------------------------------------------------ API
    #: number of sensor channels in the observation (none: nothing touches the arm).
    sensor_dim = 0

    def sensor_from_observation(self, obs) -> np.ndarray:
        """Sensor channels of an observation: none, shape ``(..., 0)`` (for controllers that model sensors)."""
        return np.asarray(obs, dtype=float)[..., :0]

    def _get_obs(self):
        return self._base_obs()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:     # None and {} (what vector envs pass) are fine
            raise ValueError(f"options: this task has no reset options, got {options!r}")
        return super().reset(seed=seed, options=options)

    def reset_model(self):
        n = self.n_dof
        qpos = self.init_qpos.copy()
        c = self.reset_noise_scale
        qpos[:n] += self.np_random.uniform(-c, c, n)
        self.set_state(qpos, np.zeros_like(self.init_qvel))
        self._t = 0
        self._via_errors = np.full((len(self.via_steps), 2), np.nan)
        return self._get_obs()

    def _get_reset_info(self):
        return {"phase": 0.0}

    def step(self, action):
        u, unstable, clipped = self._apply_action(action)
        obs = self._get_obs()
        ee = self.ee_position
        reward = -1e-4 * float(u @ u)
        for i in np.flatnonzero(self.via_steps == self._t):
            err = ee - self.via_targets[i]
            self._via_errors[i] = err
            reward -= self.via_weight * float(err @ err)
        terminated = self._t >= self.horizon or unstable
        info = {"phase": self._t / self.horizon, "ee_position": ee, "action_clipped": clipped}
        if terminated:
            dist = np.linalg.norm(self._via_errors, axis=1)
            max_err = float(np.max(dist)) if np.all(np.isfinite(dist)) else np.inf
            info.update({"is_success": bool(not unstable and max_err <= self.tolerance),
                         "via_errors": self._via_errors.copy(), "via_distances": dist, "max_via_error": max_err})
        if unstable:
            info["sim_unstable"] = True
            reward = -1e6
        return obs, float(reward), bool(terminated), False, info
