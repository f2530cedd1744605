"""Box pushing with the quad-link arm (thesis Sec. 3.4.2-3.4.3, Fig. 3.2-3.4)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ...core.checks import positive
from ...robots import planar_arm
from ._base import PlanarArmEnv

__all__ = ["BoxPushingEnv", "ee_reference", "HEAVY_BOX_MASS", "BOX_TARGET", "DEMO_BOX_POSITIONS",
           "BOX_POSITION_LIMITS", "TABLE_TOP", "PUSH_HEIGHT", "EE_START", "EE_FINAL_X", "MOVE_TIME",
           "PREFERRED_POSTURE", "initial_posture"]

# ------------------------------------------------------------------ task geometry (metres)
#: height of the table top below the robot's base joint.
TABLE_TOP = -1.5
#: half edge of the (cubic) box.
BOX_HALF = 0.15
#: height of the end-effector while pushing: the box's centre of mass.
PUSH_HEIGHT = TABLE_TOP + BOX_HALF
#: end-effector start (x, z); the last link points along +x.
EE_START = (1.4, PUSH_HEIGHT)
#: end-effector x at the end of the push.
EE_FINAL_X = 3.3
#: final configuration of the box (Fig. 3.2(c)): its centre when the fingertip is at EE_FINAL_X.
BOX_TARGET = EE_FINAL_X + planar_arm.TIP_RADIUS + BOX_HALF
#: the two demonstrated initial box positions of Sec. 3.4.2 (box centre on the table's x axis).
DEMO_BOX_POSITIONS = (2.0, 3.0)
#: allowed initial box positions: clear of the fingertip at the start, not beyond the target.
BOX_POSITION_LIMITS = (EE_START[0] + planar_arm.TIP_RADIUS + BOX_HALF + 0.05, BOX_TARGET)
#: duration of the reference push (minimum jerk from EE_START to EE_FINAL_X); the episode
#: lasts 0.4 s longer so that the box comes to rest.
MOVE_TIME = 1.6
#: a box this heavy cannot be moved by the arm: its friction (mu m g = 4.9 kN) exceeds any
#: push the torque limits allow in the pushing postures (Sec. 3.4.3).
HEAVY_BOX_MASS = 1000.0
#: joint posture the arm prefers (null space of the end-effector pose): shoulder up, elbow down.
PREFERRED_POSTURE = (0.2, -1.9, 0.6, 1.1)


def ee_reference(t):
    """Nominal end-effector path ``(x, z, theta)`` and its first two time derivatives at ``t``.

    ``x`` follows a minimum-jerk profile from ``EE_START`` to ``EE_FINAL_X`` in ``MOVE_TIME``
    (peak deceleration 4.3 m/s^2, below the box's friction deceleration mu g = 4.9 m/s^2, so a
    pushed box stays in contact instead of sliding off ahead); ``z`` stays at ``PUSH_HEIGHT``
    and the last link horizontal (``theta = 0``).  Returns three arrays of shape ``(..., 3)``.
    """
    t = np.asarray(t, dtype=float)
    s = np.clip(t / MOVE_TIME, 0.0, 1.0)
    inside = (t > 0) & (t < MOVE_TIME)
    dist = EE_FINAL_X - EE_START[0]
    pos = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    vel = np.where(inside, (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / MOVE_TIME, 0.0)
    acc = np.where(inside, (60 * s - 180 * s ** 2 + 120 * s ** 3) / MOVE_TIME ** 2, 0.0)
    zeros = np.zeros_like(t)
    p = np.stack([EE_START[0] + dist * pos, zeros + EE_START[1], zeros], axis=-1)
    v = np.stack([dist * vel, zeros, zeros], axis=-1)
    a = np.stack([dist * acc, zeros, zeros], axis=-1)
    return p, v, a


@lru_cache(maxsize=None)
def _initial_posture() -> tuple:
    q = planar_arm.inverse_kinematics((EE_START[0], EE_START[1], 0.0), PREFERRED_POSTURE, PREFERRED_POSTURE)
    return tuple(float(v) for v in q)


def initial_posture() -> np.ndarray:
    """Nominal joint angles at the start: the pose ``EE_START`` nearest to ``PREFERRED_POSTURE``."""
    return np.array(_initial_posture())


def _scene_xml(box_mass: float, box_friction: float, with_box: bool, solref, solimp) -> str:
    table_x0, table_x1 = 0.6, 5.0
    table = (f'<geom name="table" type="box" pos="{(table_x0 + table_x1) / 2:.6g} 0 {TABLE_TOP - 0.05:.6g}" '
             f'size="{(table_x1 - table_x0) / 2:.6g} 0.3 0.05" rgba="0.55 0.4 0.3 1" contype="2" conaffinity="1"/>\n'
             f'    <geom name="table_leg" type="box" pos="{(table_x0 + table_x1) / 2:.6g} 0.2 {TABLE_TOP - 1.05:.6g}" '
             f'size="0.05 0.05 0.95" rgba="0.45 0.32 0.25 1" contype="0" conaffinity="0"/>\n'
             f'    <site name="target" type="box" pos="{BOX_TARGET:.6g} 0.16 {PUSH_HEIGHT:.6g}" '
             f'size="{BOX_HALF:.6g} 0.005 {BOX_HALF:.6g}" rgba="0.2 0.8 0.2 0.4"/>\n')
    if not with_box:
        return "    " + table
    # the box slides along the table's x axis; its Coulomb friction with the table
    # (mu m g) is the slide joint's dry friction (frictionloss)
    friction_force = box_friction * box_mass * 9.81
    box = (f'    <body name="box" pos="0 0 {PUSH_HEIGHT:.6g}">\n'
           f'      <joint name="box_slide" type="slide" axis="1 0 0" frictionloss="{friction_force:.10g}"/>\n'
           f'      <geom name="box" type="box" size="{BOX_HALF:.6g} 0.15 {BOX_HALF:.6g}" mass="{box_mass:.10g}" '
           f'contype="2" conaffinity="1" friction="0.1 0.005 0.0001" '
           f'solref="{solref[0]:.6g} {solref[1]:.6g}" solimp="{solimp[0]:.6g} {solimp[1]:.6g} {solimp[2]:.6g}" '
           f'rgba="0.85 0.65 0.2 1"/>\n'
           f'    </body>\n')
    return "    " + table + box


class BoxPushingEnv(PlanarArmEnv):
    """
    ## Description

    Sec. 3.4.2-3.4.3 and Fig. 3.2 of Paraschos' thesis: a planar quad-link robot (four 1 m,
    1 kg links, joint-torque control, :mod:`promp_gym.robots.planar_arm`) pushes a box along
    a table with its end-effector into a final configuration.  The arm moves in the vertical
    x-z plane with gravity in the plane of motion; the table is horizontal, 1.5 m below the
    base joint, and the box's Coulomb friction ``mu m g`` (``mu = box_friction``) is what the
    push overcomes.  The box slides along the table's x axis on one slide joint whose dry
    friction is that constant ``mu m g`` (it does not tip; box and table do not collide: the
    joint carries the box, so a downward push does not raise its friction).  The
    end-effector-box contact is compliant (a soft, over-damped spring-damper: ``solref``
    (0.02 s, damping ratio 2), i.e. MuJoCo's default damping with a quarter of its default
    stiffness, so the fingertip does not bounce off the box): the fingertip penetrates the box,
    as in the thesis, by up to about 1.5 cm at the impact and mostly under a millimetre, at
    times about a centimetre, while it pushes steadily.

    The box's initial position is **not** in the observation; the end-effector's force
    reading is.  The reference push (the path the demonstrator follows and the success test
    compares with, :func:`ee_reference`) starts at ``x = 1.4 m`` at the height of the box's
    centre (0.15 m above the table), the last link horizontal, and moves along +x with a
    minimum-jerk profile to ``x = 3.3 m`` in 1.6 s; the fingertip (radius 0.05 m) then holds
    the box (a 0.3 m cube, 1 kg by default) at its target centre ``x* = 3.5 m``
    (Fig. 3.2(c)).  A box at 2 m is touched after about 0.53 s (Fig. 3.2(a)) and pushed
    along, one at 3 m is hit at about 1.0 s at 2.0 m/s, the reference's speed there (Fig. 3.2(b)),
    then pushed to the target.

    Physics step 2 ms (``implicitfast``), control step ``dt`` = 10 ms (frame skip 5),
    episode 2.0 s = 200 steps.

    ## Action Space

    ``Box(-limit, limit, (4,), float64)``: joint torques in N m, limits (300, 200, 120, 60)
    from base to tip (clipped).

    ## Observation Space

    ``Box(-inf, inf, (11,), float64)``

    | Num  | Observation                                                  | Unit  |
    |------|--------------------------------------------------------------|-------|
    | 0-3  | joint angles q (base first, relative to the previous link; all 0: along +x) | rad |
    | 4-7  | joint velocities qdot                                         | rad/s |
    | 8    | phase t / duration in [0, 1]                                  | -     |
    | 9    | force on the end-effector along the table, F_x (pushing: < 0) | N     |
    | 10   | force on the end-effector, vertical, F_z                      | N     |

    The force is MuJoCo's ``force`` sensor at the fingertip, negated and rotated to the world
    (:attr:`ee_force`), read at the last physics sub-step.  :meth:`state_from_observation`
    returns ``[q, qdot]``, :meth:`sensor_from_observation` the forces.

    ## Rewards

    ``r_t = -(||p_ee - p_ref(t)||^2 + 1e-4 ||u_t||^2)`` with the end-effector position
    ``p_ee = (x, z)`` and the reference path; on the final step additionally
    ``-box_weight (x_box - x*)^2`` when there is a box (``box_weight`` 10 by default) and
    ``-path_weight (e_path^2 + e_end^2)``, ``e_path`` the largest distance from the push path and
    ``e_end`` the final distance from its end (the two path errors the success test bounds;
    ``path_weight`` 0 by default).  With the defaults a 5-cm miss of the box costs 0.025 against a
    tracking and effort cost of about 70-150, and leaving the path costs only through the tracking
    of the timed reference, so the return hardly ranks pushes by success; RL refinement
    (``promp-gym train``) raises both weights so that it does.

    ## Success

    ``info["is_success"]`` (final step) is True when

    * the box ends within ``box_tolerance`` (default 0.05 m) of its target ``x* = 3.5 m``
      (no box: this part is skipped), and
    * the end-effector follows the demonstrated path: at every step its distance to the
      path of the reference push (the segment from (1.4, -1.35) to (3.3, -1.35); timing is
      not compared, the demonstrations vary it) is at most ``path_tolerance`` (default
      0.05 m), and it ends within ``path_tolerance`` of the path's end.

    The demonstrator meets this in 100% of 100 episodes each with the box at 3 m and with the
    box uniform in [2, 3] m, and in 20 of 20 at 2 m and without a box (``collect_demonstrations``
    seed 0; box errors: mean -0.004 to 0.000 m, std 0.007-0.008 m, worst 0.029 m; largest
    distance from the path 0.040 m); ``tests/tasks/test_box_pushing.py`` checks >= 90%.  The
    largest distance from the path falls on the first steps: the reset's joint noise puts the
    fingertip 0.013 m off the path on average, 0.027 m at the 95th percentile and 0.048 m at most
    (200 resets, seeds 0-199), which uses up most of the tolerance before the push begins.

    A heavy box (``box_mass=HEAVY_BOX_MASS``) never succeeds: it does not move.

    ## Starting State

    Joint angles: the pose with the fingertip at (1.4, -1.35) and the last link horizontal,
    nearest to the posture (0.2, -1.9, 0.6, 1.1) rad, plus uniform noise in
    ``[-reset_noise_scale, reset_noise_scale]`` rad (default 0.01); velocities zero.  Box centre:
    ``options["box_position"]`` if given, else the ``box_position`` argument, else uniform in
    ``box_position_range`` (default [2, 3] m, between the two demonstrated positions; the
    thesis' text says it tested "1 m to 2 m", which does not lie between its demonstrations at
    2 m and 3 m, and a box at 1 m would overlap this arm's start).  The box position is drawn
    after the joint noise and always drawn, so it never changes the initial observation.

    ## Episode End

    The episode terminates after 200 steps (the phase is in the observation), or when the
    simulation becomes unstable (non-finite state or a MuJoCo BADQACC warning:
    ``info["sim_unstable"] = True``, reward of that step -1e6).

    ## Info

    Every step: ``phase``, ``box_position`` (current box centre x; absent without a box),
    ``force`` (``(F_x, F_z)``), ``ee_position``, ``path_error`` (distance to the reference
    path), ``tracking_error`` (distance to the reference point of this time), ``action_clipped``
    (a torque was outside the action space and was clipped, as the reward's effort term sees it).  Final step:
    ``is_success``, ``box_final_position``, ``box_error`` (``x_box - x*``) and
    ``box_displacement`` (these three only with a box), ``max_path_error``, ``ee_end_error``,
    ``max_tracking_error``, ``max_push_force`` (largest ``-F_x``), ``contact_time`` (first
    time ``-F_x`` exceeded 0.5 N, NaN if never).  With a box, ``reset`` returns
    ``box_position`` in its info, for the experimenter: a policy must not use it.

    ## Arguments

    ``gym.make("promp_gym/BoxPushing-v1", box_mass=1.0, box_friction=0.5, no_box=False,
    box_position=None, box_position_range=(2.0, 3.0), box_tolerance=0.05, path_tolerance=0.05,
    reset_noise_scale=0.01, contact_solref=(0.02, 2.0), contact_solimp=(0.9, 0.95, 0.002),
    box_weight=10.0, path_weight=0.0, render_mode=None, width=480, height=480)``

    Box positions must lie in ``BOX_POSITION_LIMITS`` = [1.65, 3.5] m.  ``box_mass`` in kg
    (``HEAVY_BOX_MASS`` = 1000 kg: friction 4.9 kN, the arm's torque-limited push of about
    200 N moves it by less than 0.3 mm); ``box_friction`` is the box-table friction
    coefficient; ``contact_solref``/``contact_solimp`` are MuJoCo's parameters of the
    fingertip-box contact.

    ## Version History

    * v0: initial version.
    * v1: the end-effector position (``ee_position``, the reward's tracking term, ``path_error``, ``ee_end_error`` and
      the success test) is the forward kinematics of the joint angles after the step; v0 read
      MuJoCo's ``site_xpos``, which ``mj_step`` computes before it integrates, i.e. the position one
      2-ms physics substep earlier (6 mm on average, 11 mm at most on the shipped quad-link policy,
      whose success went from 95 to 98 of 100; ``scripts/diagnose_ee_reading.py``).
      Dynamics, observations and demonstrations are unchanged.
    """

    def __init__(self, box_mass: float = 1.0, box_friction: float = 0.5, no_box: bool = False,
                 box_position: float | None = None, box_position_range=(2.0, 3.0), box_tolerance: float = 0.05,
                 path_tolerance: float = 0.05, reset_noise_scale: float = 0.01, contact_solref=(0.02, 2.0),
                 contact_solimp=(0.9, 0.95, 0.002), box_weight: float = 10.0, path_weight: float = 0.0,
                 render_mode: str | None = None, width: int = 480,
                 height: int = 480):
        self.box_mass = positive("box_mass", box_mass)
        self.box_friction = positive("box_friction", box_friction, allow_zero=True)
        if not isinstance(no_box, (bool, np.bool_)):
            raise ValueError(f"no_box must be True or False, got {no_box!r}")
        self.no_box = bool(no_box)
        self.box_position_range = self._check_range(box_position_range)
        self.box_position = None if box_position is None else self._check_box_position("box_position", box_position)
        if self.no_box and self.box_position is not None:
            raise ValueError(f"box_position={box_position!r} and no_box=True contradict each other: without a box "
                             f"there is no box position; pass one of the two")
        self.box_tolerance = positive("box_tolerance", box_tolerance)
        self.box_weight = positive("box_weight", box_weight, allow_zero=True)
        self.path_weight = positive("path_weight", path_weight, allow_zero=True)
        self.path_tolerance = positive("path_tolerance", path_tolerance)
        self.reset_noise_scale = positive("reset_noise_scale", reset_noise_scale, allow_zero=True)
        solref = self._check_params("contact_solref", contact_solref, 2)
        solimp = self._check_params("contact_solimp", contact_solimp, 3)
        if not (0 < solimp[0] <= solimp[1] < 1):
            raise ValueError(f"contact_solimp must have 0 < dmin <= dmax < 1, got {contact_solimp!r}")
        xml = planar_arm.planar_arm_xml(tip_solref=solref, tip_solimp=solimp,
                                        extra_worldbody=_scene_xml(self.box_mass, self.box_friction,
                                                                   not self.no_box, solref, solimp),
                                        model_name="box_pushing")
        camera = {"lookat": np.array([1.8, 0.0, -0.6]), "distance": 7.5, "azimuth": 90.0, "elevation": 0.0}
        super().__init__(xml, frame_skip=5, obs_dim=2 * self.n_dof + 3, duration=MOVE_TIME + 0.4,
                         render_mode=render_mode, width=width, height=height, camera_config=camera)
        self.init_qpos[: self.n_dof] = initial_posture()
        self._box_qpos = None if self.no_box else int(self.model.joint("box_slide").qposadr[0])
        self._box_x0 = np.nan
        self._ref = ee_reference(np.arange(self.horizon + 1) * self.dt)[0][:, :2]

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_params(name, value, n):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"{name} must be {n} positive numbers, got {value!r}")
        return arr

    def _check_box_position(self, name, value):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not np.isfinite(value):
            raise ValueError(f"{name} must be a number (box centre x in m), got {value!r}")
        lo, hi = BOX_POSITION_LIMITS
        if not lo - 1e-9 <= value <= hi + 1e-9:   # (hi is BOX_TARGET = 3.3 + 0.05 + 0.15 = 3.4999999999999996)
            raise ValueError(f"{name} must lie in [{lo:.3g}, {hi:.3g}] m (clear of the fingertip at the "
                             f"start, not beyond the target), got {value!r}")
        return float(value)

    def _check_range(self, value):
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"box_position_range must be a pair (low, high) in m, got {value!r}") from None
        for v in (lo, hi):
            self._check_box_position("box_position_range", v)
        if lo > hi:
            raise ValueError(f"box_position_range must have low <= high, got {value!r}")
        return lo, hi

    # ------------------------------------------------------------------ API
    #: number of sensor channels in the observation (the end-effector force (F_x, F_z)).
    sensor_dim = 2
    #: axis labels of the sensor channels (``promp-gym plot``)
    sensor_labels = ("force F_x [N]", "force F_z [N]")

    def sensor_from_observation(self, obs) -> np.ndarray:
        """End-effector force ``(F_x, F_z)`` from an observation (or a batch of them)."""
        return np.asarray(obs, dtype=float)[..., 2 * self.n_dof + 1: 2 * self.n_dof + 3]

    @property
    def box_x(self) -> float:
        """Current x of the box centre (NaN without a box)."""
        return np.nan if self._box_qpos is None else float(self.data.qpos[self._box_qpos])

    def _get_obs(self):
        return np.concatenate([self._base_obs(), self.ee_force])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        self._options = dict(options or {})
        unknown = set(self._options) - {"box_position"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)}; the only option is 'box_position'")
        if "box_position" in self._options and self._options["box_position"] is not None:
            self._check_box_position("options['box_position']", self._options["box_position"])
            if self.no_box:
                raise ValueError("options['box_position'] is for an env with a box; this one was made with no_box=True")
        return super().reset(seed=seed, options=options)

    def reset_model(self):
        n = self.n_dof
        qpos = self.init_qpos.copy()
        qvel = np.zeros_like(self.init_qvel)
        c = self.reset_noise_scale
        qpos[:n] += self.np_random.uniform(-c, c, n)
        sampled = float(self.np_random.uniform(*self.box_position_range))   # always drawn
        box = self._options.get("box_position")
        if box is None:
            box = self.box_position if self.box_position is not None else sampled
        if self._box_qpos is not None:
            qpos[self._box_qpos] = box
            self._box_x0 = float(box)
        else:
            self._box_x0 = np.nan
        self.set_state(qpos, qvel)
        self._t = 0
        self._max_path_error = 0.0
        self._max_tracking_error = 0.0
        self._max_push = 0.0
        self._contact_time = np.nan
        return self._get_obs()

    def _get_reset_info(self):
        return {"phase": 0.0} if self._box_qpos is None else {"phase": 0.0, "box_position": self._box_x0}

    @staticmethod
    def distance_to_path(p) -> np.ndarray:
        """Distance of points ``p (..., 2)`` from the reference path (the push segment, timing ignored)."""
        p = np.asarray(p, dtype=float)
        dx = np.maximum(0.0, np.maximum(EE_START[0] - p[..., 0], p[..., 0] - EE_FINAL_X))
        return np.hypot(dx, p[..., 1] - PUSH_HEIGHT)

    def step(self, action):
        u, unstable, clipped = self._apply_action(action)
        obs = self._get_obs()
        ee, force = self.ee_position, obs[-2:]
        tracking_error = float(np.linalg.norm(ee - self._ref[self._t]))
        path_error = float(self.distance_to_path(ee))
        self._max_path_error = max(self._max_path_error, path_error)
        self._max_tracking_error = max(self._max_tracking_error, tracking_error)
        push = float(-force[0])
        self._max_push = max(self._max_push, push)
        if np.isnan(self._contact_time) and push > 0.5:
            self._contact_time = self._t * self.dt
        reward = -(tracking_error ** 2 + 1e-4 * float(u @ u))
        terminated = self._t >= self.horizon or unstable
        info = {"phase": self._t / self.horizon, "force": force.copy(), "ee_position": ee,
                "path_error": path_error, "tracking_error": tracking_error, "action_clipped": clipped}
        if self._box_qpos is not None:
            info["box_position"] = self.box_x
        if terminated:
            box_ok = True
            if self._box_qpos is not None:
                box_error = self.box_x - BOX_TARGET
                reward -= self.box_weight * box_error ** 2
                box_ok = abs(box_error) <= self.box_tolerance
                info.update({"box_final_position": self.box_x, "box_error": box_error,
                             "box_displacement": self.box_x - self._box_x0})
            end_error = float(np.linalg.norm(ee - np.array([EE_FINAL_X, PUSH_HEIGHT])))
            reward -= self.path_weight * (self._max_path_error ** 2 + end_error ** 2)
            path_ok = self._max_path_error <= self.path_tolerance and end_error <= self.path_tolerance
            info.update({"is_success": bool(not unstable and box_ok and path_ok),
                         "max_path_error": self._max_path_error, "ee_end_error": end_error,
                         "max_tracking_error": self._max_tracking_error, "max_push_force": self._max_push,
                         "contact_time": self._contact_time})
        if unstable:
            info["sim_unstable"] = True
            reward = -1e6
        return obs, float(reward), bool(terminated), False, info
