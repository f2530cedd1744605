"""Hand-tuned demonstrators of the quad-link tasks (stand-ins for the thesis' controllers).

* :class:`BoxPushingDemonstrator` (Sec. 3.4.2-3.4.3): the reference push
  :func:`~.env.ee_reference` -- approach, contact, push to the final configuration -- turned
  into a joint path by inverse kinematics and tracked by a computed-torque controller (the
  arm's inverse dynamics around a joint PD).  It does not know where the box is: with or
  without a box the end-effector follows the same path distribution (as in the thesis);
  the box is a load the feedback pushes through.
* :class:`QuadLinkViaPointDemonstrator` (Sec. 3.4.4): inverse kinematics of the task-space
  via-points (a random posture preference per demonstration, so the joint-space
  distribution is wide while the task-space one is narrow at the via-points), minimum-jerk
  joint trajectories through them, tracked by an inverse-dynamics (computed-torque)
  controller.

Both add noise from a per-episode generator: by default drawn from the environment's
``np_random`` when ``act(obs, 0)`` starts an episode (so episode ``i`` of
:func:`promp_gym.collect_demonstrations` depends only on its reset seed), or from the
demonstrator's own ``seed``.  The actions they return are the commanded torques
(noise included, clipped to the motor limits): what the environment applies and what a
demonstration records.
"""
from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from ...core.checks import real_array
from ...robots import planar_arm
from . import env as box_env

__all__ = ["BoxPushingDemonstrator", "QuadLinkViaPointDemonstrator", "make_demonstrator",
           "make_via_point_demonstrator", "minimum_jerk_through"]

_GRID_DT = 0.005


def _check_vector(name, value, n, allow_zero=True):
    # real numbers only: asarray(dtype=float) took gain=True as 1 and gain="2.5" as 2.5
    arr = real_array(value)
    try:
        arr = None if arr is None else np.broadcast_to(arr, (n,)).copy()
    except ValueError:
        arr = None
    if arr is None:
        raise ValueError(f"{name} must be a number or {n} numbers, got {value!r}")
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {kind} (a number or {n} numbers), got {value!r}")
    return arr


def _check_seed(seed):
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
    return seed


class _ArmModel:
    """Arm-only MuJoCo model for inverse dynamics and the joint-space inertia (no box, no table)."""

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_string(planar_arm.planar_arm_xml())
        self.data = mujoco.MjData(self.model)
        self.n = self.model.nv

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Joint torques producing ``qdd`` at ``(q, qd)``: ``M qdd + c + g - passive`` (mj_inverse)."""
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qacc[:] = qdd
        mujoco.mj_inverse(self.model, d)
        return d.qfrc_inverse.copy()

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia ``M`` at the configuration of the last :meth:`inverse_dynamics` call."""
        full = np.zeros((self.n, self.n))
        mujoco.mj_fullM(self.model, self.data, full)
        return full

    def solve_mass(self, rhs) -> np.ndarray:
        """``M^-1 rhs`` at the configuration of the last :meth:`inverse_dynamics` call (rhs: (n, k))."""
        rhs = np.ascontiguousarray(np.asarray(rhs, dtype=float).T)
        out = np.zeros_like(rhs)
        mujoco.mj_solveM(self.model, self.data, out, rhs)
        return out.T


class _EpisodeNoise:
    """Where a demonstrator's randomness comes from."""

    def __init__(self, env, seed):
        self.env = env
        self.seed = _check_seed(seed)
        self._own = None if seed is None else np.random.default_rng(seed)

    def new_episode(self) -> np.random.Generator:
        source = self._own if self._own is not None else self.env.np_random
        return np.random.default_rng(int(source.integers(2 ** 63 - 1)))


# =============================================================================== box pushing
@lru_cache(maxsize=None)
def _nominal_joint_path():
    """Joint path of the reference push on a 5 ms grid: q, qd, qdd (each (n_grid, 4))."""
    t = np.arange(0.0, box_env.MOVE_TIME * 1.3 + 0.5, _GRID_DT)
    p, _, _ = box_env.ee_reference(t)
    q = box_env.initial_posture()
    qs = np.empty((len(t), 4))
    for i, target in enumerate(p):
        q = planar_arm.inverse_kinematics(target, q, box_env.PREFERRED_POSTURE)
        qs[i] = q
    qd = np.gradient(qs, _GRID_DT, axis=0)
    qdd = np.gradient(qd, _GRID_DT, axis=0)
    qd[t >= box_env.MOVE_TIME] = 0.0
    qdd[t >= box_env.MOVE_TIME] = 0.0
    return t, qs, qd, qdd


@lru_cache(maxsize=None)
def _joint_path_by_x():
    """The reference push's joint path as a function of the fingertip's x: x, q(x), dq/dx, d2q/dx2."""
    t, qs, _, _ = _nominal_joint_path()
    xs = box_env.ee_reference(t)[0][:, 0]
    keep = np.r_[True, np.diff(xs) > 1e-9]          # strictly increasing x (the path rests at both ends)
    xs, qs = xs[keep], qs[keep]
    dq = np.gradient(qs, xs, axis=0)
    return xs, qs, dq, np.gradient(dq, xs, axis=0)


class BoxPushingDemonstrator:
    """Computed-torque pusher for :class:`~.env.BoxPushingEnv`.

    The reference is the task-space push :func:`~.env.ee_reference` (fingertip at the box's
    centre height, last link horizontal), turned into a joint path by inverse kinematics
    (null space: the preferred posture) on a 5 ms grid.  Torque command at step ``t``:

        u = ID(q, qd, qdd_ref + K_p (q_ref - q) + K_d (qd_ref - qd)) + eps,

    ``ID`` the arm's inverse dynamics (mj_inverse on an arm-only model: inertia, gravity,
    Coriolis, joint damping), ``K_p = gain^2``, ``K_d = 2 gain`` (critically damped joint
    errors of bandwidth ``gain`` for the arm alone), ``eps ~ N(0, torque_noise_std^2)`` per
    step and joint.  The box is not in the model: it is a load the feedback pushes through,
    so the fingertip's push force is roughly the arm's end-point stiffness
    ``Lambda gain^2`` times its lag behind the reference.

    Reference noise per demonstration: the push height is offset by ``N(0, height_noise_std^2)``,
    the push length scaled so that its end moves by ``N(0, length_noise_std^2)`` (both mapped
    to the joints through the IK Jacobian, ``q_ref + J^+ dp``), and the movement time
    scaled by ``1 + N(0, timing_noise_std^2)`` (clipped to +-10%).

    Measured (20 episodes each): the box ends -0.004 +- 0.007 m (box at 2 m) and
    0.001 +- 0.009 m (3 m) from its target, the fingertip at most 0.023 m from the push
    path; peak torques about (100, 75, 45, 8) N m.  Against a heavy box the default gain
    pushes with the torque limits (about -120 N at 0.6 s, -180 N from 1.2 s); ``gain=2``
    is a compliant pusher (about -12 to -17 N between 0.6 and 1.0 s) that folds the arm into
    the table once its reference runs ahead; the heavy-box demonstrations of Sec. 3.4.3 in
    ``TASKS`` use the pressing mode (``push_force``) instead.

    :param env: the (unwrapped) box-pushing environment.
    :param gain: joint-space bandwidth in rad/s (> 0).
    :param torque_noise_std: std of the torque noise per joint in N m (scalar or 4 values).
    :param height_noise_std, length_noise_std: reference noise in m.
    :param timing_noise_std: relative std of the movement time.
    :param gain_spread: std of ``log`` of a per-demonstration factor on ``gain`` (default 0: every
        demonstration uses ``gain``).  Against a heavy box the push force grows with the gain, so
        a spread makes demonstrations that push with different strengths -- the variation force
        conditioning (Sec. 3.4.3) needs: conditioning can only move the force along directions in
        which the demonstrations' forces and torques vary together.
    :param push_force: ``None`` (default) tracks the reference all the way.  A number switches on
        the *pressing* mode for an immovable box (Sec. 3.4.3), the hand-tuned controller of the
        thesis's heavy-box demonstrations.  The teacher sees the box: it approaches along the
        push line on a minimum-jerk path that comes to rest ``approach_overshoot`` beyond the
        point where the fingertip touches the box, ``approach_time`` (times the episode's timing
        noise) after the start, tracked as above.  Once it feels the box
        (``-F_x > contact_threshold``) it holds the posture it had at that moment with the joint
        PD (``qdd = gain^2 (q_c - q) - 2 gain qd``, through the inverse dynamics) and adds
        ``J_x(q)^T f(t)``, a push of ``f(t)`` newtons along the table, ramped in over 20 ms.  The
        profile ``f(t) = push_force exp(N(0, force_level_spread^2)) + force_variation_std g(t)``
        (clipped at 0) has a per-demonstration level and a smooth variation ``g``: unit-variance
        Gaussian bumps of width ``force_variation_time`` every ``force_variation_time`` seconds
        with ``N(0, 1)`` amplitudes, drawn at contact, so the forces at 0.6 s and 0.8 s vary
        partly independently.  Why: the thesis conditions the heavy-box primitive on two forces
        at two times, which the model can only do along directions in which the demonstrated
        forces and torques vary together; a tracking pusher's force is set by its lag and its
        impact, hardly by its torques (correlations 0.1-0.3), and a compliant one that keeps
        advancing its reference folds the arm into the table (force spikes of -160 N).  The slow
        approach keeps the impact small: arriving at the push reference's speed (``approach_time
        = None``) gives a one-step spike of about -50 +- 55 N that a smooth sensor basis spreads
        over the next 50 ms, biasing the fitted force at 0.6 s by 7 N.  Measured on 20
        demonstrations (``gain=10``, the other arguments at their defaults, demonstration seeds
        3001-3020): ``F_x`` = -14.4 +- 6.6 N at 0.6 s and -14.8 +- 6.6 N at 0.8 s.
    :param approach_time: duration of the pressing mode's approach in s (> 0), or None to follow
        the push reference until contact.
    :param approach_overshoot: how far beyond the touching point the approach aims, in m (>= 0).
    :param force_level_spread: std of ``log`` of the per-demonstration force level.
    :param force_variation_std: std of the smooth force variation in N.
    :param force_variation_time: spacing and width of its bumps in s (> 0).
    :param contact_threshold: push force in N at which the box counts as felt (> 0).
    :param seed: own random seed; default None draws each episode's noise from ``env.np_random``.
    """

    def __init__(self, env, gain: float = 15.0, torque_noise_std=1.0, height_noise_std: float = 0.005,
                 length_noise_std: float = 0.005, timing_noise_std: float = 0.02, gain_spread: float = 0.0,
                 push_force: float | None = None, force_level_spread: float = 0.3,
                 force_variation_std: float = 5.0, force_variation_time: float = 0.15,
                 contact_threshold: float = 1.0, approach_time: float | None = 0.5,
                 approach_overshoot: float = 0.02, seed: int | None = None):
        env = getattr(env, "unwrapped", env)
        if not isinstance(env, box_env.BoxPushingEnv):
            raise ValueError(f"env must be a BoxPushingEnv, got {type(env).__name__}")
        self.env = env
        self.gain = float(_check_vector("gain", gain, 1, allow_zero=False)[0])
        self.torque_noise_std = _check_vector("torque_noise_std", torque_noise_std, env.n_dof)
        self.height_noise_std = float(_check_vector("height_noise_std", height_noise_std, 1)[0])
        self.length_noise_std = float(_check_vector("length_noise_std", length_noise_std, 1)[0])
        self.timing_noise_std = float(_check_vector("timing_noise_std", timing_noise_std, 1)[0])
        self.gain_spread = float(_check_vector("gain_spread", gain_spread, 1)[0])
        self.push_force = None if push_force is None else float(_check_vector("push_force", push_force, 1)[0])
        self.force_level_spread = float(_check_vector("force_level_spread", force_level_spread, 1)[0])
        self.force_variation_std = float(_check_vector("force_variation_std", force_variation_std, 1)[0])
        self.force_variation_time = float(_check_vector("force_variation_time", force_variation_time, 1,
                                                        allow_zero=False)[0])
        self.contact_threshold = float(_check_vector("contact_threshold", contact_threshold, 1, allow_zero=False)[0])
        self.approach_time = None if approach_time is None else float(
            _check_vector("approach_time", approach_time, 1, allow_zero=False)[0])
        self.approach_overshoot = float(_check_vector("approach_overshoot", approach_overshoot, 1)[0])
        self._level, self._bump_centres, self._bump_amplitudes, self._contact = 0.0, np.zeros(0), np.zeros(0), None
        self._approach_end = np.nan
        self._noise = _EpisodeNoise(env, seed)
        self._arm = _ArmModel()
        self._grid = _nominal_joint_path()
        self._rng = None
        self._dz, self._scale, self._kappa = 0.0, 1.0, 1.0
        self._gain = self.gain

    def _start_episode(self):
        rng = self._noise.new_episode()
        self._rng = rng
        self._dz = rng.normal(0.0, self.height_noise_std)
        dist = box_env.EE_FINAL_X - box_env.EE_START[0]
        self._scale = 1.0 + rng.normal(0.0, self.length_noise_std) / dist
        self._kappa = float(np.clip(1.0 + rng.normal(0.0, self.timing_noise_std), 0.9, 1.1))
        # drawn last and only with a spread, so that gain_spread=0 leaves every episode as before
        self._gain = self.gain * (float(np.exp(rng.normal(0.0, self.gain_spread))) if self.gain_spread > 0 else 1.0)
        self._contact = None
        if self.push_force is not None and self.approach_time is not None:
            box = self.env.box_x
            if not np.isfinite(box):
                raise ValueError("the pressing mode's approach (approach_time) needs a box; the env has none "
                                 "(pass approach_time=None to follow the push reference)")
            self._approach_end = box - box_env.BOX_HALF - planar_arm.TIP_RADIUS + self.approach_overshoot

    def _draw_push_profile(self):
        """At contact: the episode's force level and variation."""
        rng = self._rng
        self._level = self.push_force * float(np.exp(rng.normal(0.0, self.force_level_spread)))
        self._bump_centres = np.arange(0.0, self.env.duration + self.force_variation_time, self.force_variation_time)
        self._bump_amplitudes = rng.normal(0.0, 1.0, self._bump_centres.size)

    def push_profile(self, t_sec: float) -> float:
        """This episode's pressing force ``f(t)`` in N (pressing mode only; see ``push_force``)."""
        if self.push_force is None or self._contact is None:
            raise ValueError("push_profile needs push_force (the pressing mode) and an episode that has "
                             f"touched the box; push_force is {self.push_force!r}")
        phi = np.exp(-0.5 * ((t_sec - self._bump_centres) / self.force_variation_time) ** 2)
        variation = phi @ self._bump_amplitudes / np.sqrt(phi @ phi)     # unit variance at every t
        return max(self._level + self.force_variation_std * float(variation), 0.0)

    def reference(self, t_sec: float):
        """This episode's joint reference ``(q, qd, qdd)`` at time ``t_sec``."""
        if self.push_force is not None and self.approach_time is not None:
            return self._approach_reference(t_sec)
        k = self._kappa
        tau = t_sec / k
        tg, qs, qd, qdd = self._grid
        q = np.array([np.interp(tau, tg, qs[:, j]) for j in range(4)])
        qd_r = np.array([np.interp(tau, tg, qd[:, j]) for j in range(4)]) / k
        qdd_r = np.array([np.interp(tau, tg, qdd[:, j]) for j in range(4)]) / k ** 2
        p, v, _ = box_env.ee_reference(tau)
        x0 = box_env.EE_START[0]
        dp = np.array([(self._scale - 1.0) * (p[0] - x0), self._dz, 0.0])
        dv = np.array([(self._scale - 1.0) * v[0] / k, 0.0, 0.0])
        j = planar_arm.jacobian(q)
        j_pinv = np.linalg.pinv(j)
        return q + j_pinv @ dp, qd_r + j_pinv @ dv, qdd_r

    def _approach_reference(self, t_sec: float):
        """The pressing mode's approach: minimum jerk along the push line to ``_approach_end``, at rest there."""
        duration = self.approach_time * self._kappa
        x0, dist = box_env.EE_START[0], self._approach_end - box_env.EE_START[0]
        s = min(max(t_sec / duration, 0.0), 1.0)
        moving = 0.0 < t_sec < duration
        x = x0 + dist * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        xd = dist * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / duration if moving else 0.0
        xdd = dist * (60 * s - 180 * s ** 2 + 120 * s ** 3) / duration ** 2 if moving else 0.0
        xs, qs, dq, ddq = _joint_path_by_x()
        q = np.array([np.interp(x, xs, qs[:, j]) for j in range(4)])
        q_x = np.array([np.interp(x, xs, dq[:, j]) for j in range(4)])
        q_xx = np.array([np.interp(x, xs, ddq[:, j]) for j in range(4)])
        j_pinv = np.linalg.pinv(planar_arm.jacobian(q))
        return q + j_pinv @ np.array([0.0, self._dz, 0.0]), q_x * xd, q_xx * xd ** 2 + q_x * xdd

    def act(self, obs, t: int) -> np.ndarray:
        """Commanded joint torques for observation ``obs`` at step ``t`` (``t == 0`` starts an episode)."""
        if int(t) == 0 or self._rng is None:
            self._start_episode()
        n = self.env.n_dof
        obs = np.asarray(obs, dtype=float)
        q, qd = obs[:n], obs[n:2 * n]
        t_sec = int(t) * self.env.dt
        w = self._gain
        if self.push_force is not None and self._contact is None \
                and -float(self.env.sensor_from_observation(obs)[0]) > self.contact_threshold:
            self._contact = (t_sec, q.copy())
            self._draw_push_profile()
        if self._contact is None:
            q_ref, qd_ref, qdd_ref = self.reference(t_sec)
            u = self._arm.inverse_dynamics(q, qd, qdd_ref + w * w * (q_ref - q) + 2.0 * w * (qd_ref - qd))
        else:   # pressing: hold the contact posture, push along the table with f(t)
            t_c, q_c = self._contact
            u = self._arm.inverse_dynamics(q, qd, w * w * (q_c - q) - 2.0 * w * qd)
            ramp = min(1.0, (t_sec - t_c) / 0.02)
            u = u + planar_arm.jacobian(q)[0] * (ramp * self.push_profile(t_sec))
        u = u + self._rng.normal(0.0, 1.0, n) * self.torque_noise_std
        return np.clip(u, self.env.action_space.low, self.env.action_space.high)


def make_demonstrator(env, **kwargs):
    """Factory used by :func:`promp_gym.collect_demonstrations` for ``BoxPushing-v1``."""
    return BoxPushingDemonstrator(env, **kwargs)


# ========================================================================== quad-link via-point
def minimum_jerk_through(times, points, v0=None, a0=None, v_end=None, a_end=None):
    """Minimum-jerk trajectory through ``points`` at ``times``: a C4 piecewise quintic.

    Minimising the integrated squared jerk subject to passing the knots gives quintic pieces
    whose first four derivatives are continuous at the interior knots; the velocity and
    acceleration are prescribed at both ends (default zero).

    :param times: ``(K,)`` increasing knot times, ``K >= 2``.
    :param points: ``(K, d)`` positions at the knots.
    :return: function ``f(t) -> (q, qd, qdd)``, each ``(d,)``, clamped to the first/last knot
        outside ``[times[0], times[-1]]`` (at rest there when the end conditions are zero).
    """
    times = np.asarray(times, dtype=float)
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if points.shape[0] != times.size:
        points = points.T
    if times.ndim != 1 or times.size < 2 or points.shape[0] != times.size:
        raise ValueError(f"times must be (K,) with K >= 2 and points (K, d), got {times.shape} and {points.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"times must be strictly increasing, got {times.tolist()}")
    d = points.shape[1]
    zeros = np.zeros(d)
    v0, a0, v_end, a_end = (zeros if v is None else np.broadcast_to(np.asarray(v, float), (d,))
                            for v in (v0, a0, v_end, a_end))
    n_seg = times.size - 1
    h = np.diff(times)

    def deriv_row(tau, order):
        row = np.zeros(6)
        for k in range(order, 6):
            coef = np.prod(np.arange(k - order + 1, k + 1)) if order else 1.0
            row[k] = coef * tau ** (k - order)
        return row

    a = np.zeros((6 * n_seg, 6 * n_seg))
    b = np.zeros((6 * n_seg, d))
    r = 0
    for order, val in ((0, points[0]), (1, v0), (2, a0)):
        a[r, 0:6] = deriv_row(0.0, order)
        b[r] = val
        r += 1
    last = 6 * (n_seg - 1)
    for order, val in ((0, points[-1]), (1, v_end), (2, a_end)):
        a[r, last:last + 6] = deriv_row(h[-1], order)
        b[r] = val
        r += 1
    for i in range(1, n_seg):
        left, right = 6 * (i - 1), 6 * i
        a[r, left:left + 6] = deriv_row(h[i - 1], 0)
        b[r] = points[i]
        r += 1
        a[r, right:right + 6] = deriv_row(0.0, 0)
        b[r] = points[i]
        r += 1
        for order in range(1, 5):
            a[r, left:left + 6] = deriv_row(h[i - 1], order)
            a[r, right:right + 6] = -deriv_row(0.0, order)
            r += 1
    coeffs = np.linalg.solve(a, b).reshape(n_seg, 6, d)

    def evaluate(t):
        t = float(np.clip(t, times[0], times[-1]))
        i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, n_seg - 1))
        tau = t - times[i]
        c = coeffs[i]
        return tuple(deriv_row(tau, order) @ c for order in (0, 1, 2))

    return evaluate


class QuadLinkViaPointDemonstrator:
    """IK + minimum-jerk + inverse-dynamics demonstrator for :class:`~.via_point_env.QuadLinkViaPointEnv`.

    Per demonstration: a posture preference ``q_pref = q_start + N(0, posture_noise_std^2)``;
    the joint via-points are the inverse-kinematics solutions of the task-space via-points
    (and of the rest point ``end_position`` at the end of the episode) nearest to ``q_pref``,
    each warm-started from the previous one; the joint reference is the minimum-jerk
    trajectory (:func:`minimum_jerk_through`) from the observed start through them, at rest
    at both ends.  It is tracked by the computed-torque law

        u = ID(q, qd, qdd_ref + gain^2 (q_ref - q) + 2 gain (qd_ref - qd)) + eps,

    ``ID`` = mj_inverse on an arm-only scratch model, ``eps ~ N(0, torque_noise_std^2)``.

    A deviation from Sec. 3.4.4, which defines the desired trajectory as a spline through the two
    via-points in *task* space and turns it into joint references by inverse kinematics: here only
    the via-points (and the rest point) go through inverse kinematics and the spline is in joint
    space, so between the via-points the end-effector's path is not a task-space spline (the task
    scores the via-points only).

    Measured (30 demonstrations, seeds 0-29, ``tests/tasks/test_quad_link_via_point.py``): all
    meet both via-points, distance 3.1 mm on average and 9.7 mm at most (v1's end-effector
    reading; v0's, one substep stale, gave 6 mm on average); at the via-points the end-effector's std is 1-2 mm while the
    joints' is 0.17-0.33 rad; peak torques (227, 147, 72, 20) N m.

    :param env: the (unwrapped) quad-link via-point environment.
    :param gain: joint-space bandwidth in rad/s.
    :param torque_noise_std: std of the torque noise per joint in N m (scalar or 4 values).
    :param posture_noise_std: std of the random posture preference in rad (spreads the
        demonstrations in joint space; 0 gives the same joint path every time).
    :param end_position: task-space (x, z) where the movement comes to rest at the end.
    :param seed: own random seed; default None draws each episode's noise from ``env.np_random``.
    """

    def __init__(self, env, gain: float = 20.0, torque_noise_std=1.0, posture_noise_std: float = 0.3,
                 end_position=None, seed: int | None = None):
        from .via_point_env import QUAD_LINK_END, QuadLinkViaPointEnv

        env = getattr(env, "unwrapped", env)
        if not isinstance(env, QuadLinkViaPointEnv):
            raise ValueError(f"env must be a QuadLinkViaPointEnv, got {type(env).__name__}")
        self.env = env
        self.gain = float(_check_vector("gain", gain, 1, allow_zero=False)[0])
        self.torque_noise_std = _check_vector("torque_noise_std", torque_noise_std, env.n_dof)
        self.posture_noise_std = float(_check_vector("posture_noise_std", posture_noise_std, 1)[0])
        end = QUAD_LINK_END if end_position is None else end_position
        try:
            self.end_position = np.asarray(end, dtype=float).reshape(2)
        except (TypeError, ValueError):
            raise ValueError(f"end_position must be (x, z) in m, got {end_position!r}") from None
        if not np.all(np.isfinite(self.end_position)):
            raise ValueError(f"end_position must be finite, got {end_position!r}")
        self._noise = _EpisodeNoise(env, seed)
        self._arm = _ArmModel()
        self._rng = None
        self._traj = None

    def _start_episode(self, q0, qd0):
        rng = self._noise.new_episode()
        self._rng = rng
        pref = q0 + rng.normal(0.0, 1.0, q0.size) * self.posture_noise_std
        knots_t, knots_q = [0.0], [q0]
        q = q0
        targets = list(zip(self.env.via_times, self.env.via_targets))
        if self.env.duration > self.env.via_times[-1] + 1e-9:
            targets.append((self.env.duration, self.end_position))
        for t_via, p in targets:
            q = planar_arm.inverse_kinematics(p, q, pref, with_orientation=False)
            knots_t.append(float(t_via))
            knots_q.append(q)
        self.joint_via_points = np.array(knots_q)
        self._traj = minimum_jerk_through(knots_t, knots_q, v0=qd0)

    def reference(self, t_sec: float):
        """This episode's joint reference ``(q, qd, qdd)`` at time ``t_sec``."""
        return self._traj(t_sec)

    def act(self, obs, t: int) -> np.ndarray:
        """Commanded joint torques for observation ``obs`` at step ``t`` (``t == 0`` starts an episode)."""
        n = self.env.n_dof
        obs = np.asarray(obs, dtype=float)
        q, qd = obs[:n], obs[n:2 * n]
        if int(t) == 0 or self._traj is None:
            self._start_episode(q.copy(), qd.copy())
        q_ref, qd_ref, qdd_ref = self.reference(int(t) * self.env.dt)
        w = self.gain
        u = self._arm.inverse_dynamics(q, qd, qdd_ref + w * w * (q_ref - q) + 2.0 * w * (qd_ref - qd))
        u = u + self._rng.normal(0.0, 1.0, n) * self.torque_noise_std
        return np.clip(u, self.env.action_space.low, self.env.action_space.high)


def make_via_point_demonstrator(env, **kwargs):
    """Factory used by :func:`promp_gym.collect_demonstrations` for ``QuadLinkViaPoint-v1``."""
    return QuadLinkViaPointDemonstrator(env, **kwargs)
