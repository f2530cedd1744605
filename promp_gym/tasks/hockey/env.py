"""Robot hockey on the 7-DoF arm (thesis Sec. 2.5.5, Fig. 2.12, Table 2.4)."""
from __future__ import annotations

import contextlib
import io
from functools import lru_cache

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

from ...core.checks import action_vector, count, positive, real_array
from ...core.dynamics import LinearDynamics
from ...robots import panda
from ...robots.simulation import CopyableMujocoEnv
from . import scene

with contextlib.redirect_stderr(io.StringIO()):     # gymnasium-robotics prints a notice on import
    from gymnasium_robotics.core import GoalEnv

__all__ = ["HockeyEnv", "start_posture", "OBS_DIM", "GOAL_DIM"]

N = panda.N_DOF
#: length of the ``observation`` entry: q (7), qdot (7), puck (x, y), puck (vx, vy), phase.
OBS_DIM = 2 * N + 5
#: goals are (angle in degrees, distance in m) of the puck's displacement from its start.
GOAL_DIM = 2
_UNSTABLE_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                                            mujoco.mjtWarning.mjWARN_BADQPOS))


@lru_cache(maxsize=None)
def _start_posture(puck_position: tuple) -> tuple:
    model = scene.hockey_spec(puck_position=puck_position).compile()
    pos, rot = scene.address_pose(puck_position)
    return tuple(float(v) for v in scene.blade_ik(model, pos, rot, scene.PREFERRED_POSTURE))


def start_posture(puck_position=scene.PUCK_START) -> np.ndarray:
    """The arm's nominal start: the blade 12 cm behind the puck, 2 cm above the strike height, face along +x."""
    return np.array(_start_posture(tuple(float(v) for v in puck_position)))


def _pair(name, value, unit):
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) in {unit}, got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise ValueError(f"{name} must be finite with low <= high, got {value!r}")
    return lo, hi


def wrap_degrees(a):
    """Angles in degrees wrapped to [-180, 180)."""
    return (np.asarray(a, dtype=float) + 180.0) % 360.0 - 180.0


#: why ``compute_reward`` refuses an info without ``"final"`` (class docstring, Rewards)
_NO_FINAL_FLAG = ("info has no 'final' flag: the reward scores the final step only, and an info without the flag "
                  "does not say which step it was (read as not final, every reward was 0); pass the step's info "
                  "(SB3's HerReplayBuffer: replay_buffer_kwargs=dict(copy_info_dict=True)) or None to score every "
                  "goal as final")


class HockeyEnv(CopyableMujocoEnv, MujocoEnv, GoalEnv):
    """
    ## Description

    Sec. 2.5.5 and Fig. 2.12 of Paraschos' thesis: a 7-DoF arm holding a hockey stick shoots a
    puck lying in front of it at a desired angle and over a desired distance.  The thesis used a
    KUKA lightweight arm commanded with joint accelerations through inverse dynamics at
    1 ms; here the arm is the torque-driven Franka Panda of :mod:`promp_gym.robots.panda`
    (gymnasium-robotics' model files) with the same acceleration interface: the action is the
    desired joint acceleration q̈, a reference (q, q̇) is integrated from it (Euler), and
    computed torques (``mujoco.mj_inverse`` at the measured state, feedback ``kp``/``kd`` on the
    reference) drive the motors, clipped to +-87 N m (joints 1-4) and +-12 N m (joints 5-7).  The
    stick (0.36 m shaft, 12 cm blade) is mounted on the flange; the puck (ice-hockey puck,
    0.17 kg, radius 3.8 cm) starts at (0.70, 0) m, the robot's base at the origin, x forward.
    Its sliding physics (friction 0.13, elliptic cone, 0.095 N s/m damping) stop a puck sliding
    at 2 m/s after 1.0 m and at 4 m/s after 3.0 m (:mod:`promp_gym.tasks.hockey.scene`).

    This is a goal-conditioned env (gymnasium-robotics ``GoalEnv``): the goal is the puck's
    displacement from its start in polar form, ``(angle, distance)`` with the angle in degrees
    (0 = straight ahead along +x, positive to the left, towards +y) and the distance in m.

    Timing.  Physics and control step ``dt`` = 1 ms (the thesis' control step; frame skip 1).
    The movement lasts ``movement_duration`` (default 1.0 s = 1000 steps; the phase in the
    observation runs from 0 to 1 over it).  On the last movement step the env holds the arm
    still (reference frozen, q̈ = 0) and simulates on, inside that step, until the puck has
    stopped (planar speed below ``stop_speed``) or ``max_settle_time`` has passed: the outcome
    is the puck's resting position, as in the thesis' pictures "after the execution of the
    primitive and the puck has stopped".  Episodes therefore have a fixed number of steps,
    which a ProMP (a function of the phase) needs.

    ## Action Space

    ``Box(-acceleration_limit, acceleration_limit, (7,), float64)``: desired joint accelerations
    in rad/s^2 (default limit 200), joint 1 (base) first; clipped.

    ## Observation Space

    ``Dict(observation: Box(-inf, inf, (19,)), achieved_goal: Box(-inf, inf, (2,)),
    desired_goal: Box(-inf, inf, (2,)))``, float64.

    | Num   | ``observation``                          | Unit  |
    |-------|------------------------------------------|-------|
    | 0-6   | joint angles q                           | rad   |
    | 7-13  | joint velocities q̇                       | rad/s |
    | 14-15 | puck position (x, y)                     | m     |
    | 16-17 | puck velocity (vx, vy)                   | m/s   |
    | 18    | phase t / movement_duration in [0, 1]    | -     |

    ``achieved_goal``: the puck's current displacement from its start, (angle in degrees,
    distance in m); on the final step its resting displacement.  ``desired_goal``: the target
    (angle, distance).  The puck's height and spin are simulated but not observed (the puck
    slides flat; its spin does not affect where it stops).  :meth:`state_from_observation`
    returns ``[q, qdot]`` from an observation dict or from its ``observation`` entry.  A flattened
    observation comes in two orders: gymnasium's ``spaces.flatten`` and ``FlattenObservation``
    (the Dict space sorts its keys) give ``[achieved_goal, desired_goal, observation]``, the
    demonstration files and :meth:`flatten_observation` ``[observation, achieved_goal,
    desired_goal]`` (the joint state first); the two cannot be told apart, so the helpers refuse a
    flattened vector and say how to slice it.

    ## Rewards

    ``compute_reward(achieved_goal, desired_goal, info)`` (vectorised over leading dimensions):
    ``-((Δangle / angle_tolerance)^2 + (Δdistance / distance_tolerance)^2)`` on the final step
    (``info["final"]``), 0 on the others; Δangle is wrapped to [-180, 180) degrees.  ``info`` may
    be one dict (broadcast), a sequence or array of dicts (one per goal), or None (every entry
    is scored as final); a dict without ``"final"`` is an error (SB3's ``HerReplayBuffer`` passes
    empty dicts unless ``copy_info_dict=True``, which would have scored every relabelled goal 0).
    SB3's ``check_env`` calls ``compute_reward`` on the object it is given, and gymnasium 1.x
    wrappers do not forward it: check ``env.unwrapped`` (as the tests do; HER reaches it through
    the vector env's ``env_method`` and needs nothing).  The step reward equals
    ``compute_reward`` of the returned goals and info.
    A simulation that blows up ends the episode scored like any other end, by where the puck lies
    then (no extra penalty: the reward stays a function of the goals, as hindsight relabelling
    needs; within the action space's bounds no measured run blew up).  An RL loop that must not
    prefer a blow-up to a poor shot penalises ``info["sim_unstable"]`` itself, as
    :class:`~promp_gym.rl.EpisodicWeightSpace` does (``unstable_return``).

    ## Success

    ``info["is_success"]`` on the final step: the resting angle within ``angle_tolerance``
    (default 3 degrees) and the distance within ``distance_tolerance`` (default 0.1 m) of the
    desired goal, and the simulation stable.  (The thesis gives no tolerance; these make the
    demonstrations' spread visible: the straight-shot set varies its distance over 0.9 m, the
    angle set its angle over 30 degrees, while each keeps the other quantity within them.)

    ## Starting State

    Arm: the address posture (:func:`start_posture`: blade 12 cm behind the puck, 2 cm above
    the strike height, face along +x), plus uniform noise in ``[-reset_noise_scale,
    reset_noise_scale]`` rad (default 0.005) per joint; velocities zero.  Puck at
    ``puck_position`` (default (0.70, 0) m), at rest.  Desired goal: ``options["goal"]`` if
    given, else ``goal`` if given, else angle uniform in ``goal_angle_range`` (default
    [-20, 20] degrees) and distance uniform in ``goal_distance_range`` (default [1.0, 2.0] m),
    drawn after the joint noise and always drawn.

    ## Episode End

    Terminates after the last movement step (``movement_duration / dt`` steps), once the puck
    rests or ``max_settle_time`` (default 6 s) has passed (``info["puck_at_rest"]`` says
    which).  A simulation blow-up (non-finite state or a MuJoCo BADQACC/BADQVEL/BADQPOS warning)
    ends the episode at once with ``info["sim_unstable"] = True`` (and ``is_success`` False);
    ``step`` never raises for it.  No truncation: wrap with ``TimeLimit`` for shorter episodes.

    ## Info

    Every step: ``phase``, ``final``, ``puck_position`` (x, y), ``puck_speed``, ``action_clipped``
    (a commanded acceleration was beyond ``acceleration_limit`` and was clipped),
    ``torque_clipped`` (the inverse dynamics asked for more than the motor limits),
    ``constraint_torque`` (it needed large joint-limit constraint torques), ``hit`` (the puck
    has moved more than 1 cm).  Final step: ``is_success``, ``angle_error`` (degrees, wrapped),
    ``distance_error`` (m), ``rest_angle``, ``rest_distance``, ``settle_time`` (s simulated
    after the movement), ``puck_at_rest``, ``n_torque_clipped`` (steps of the movement with
    clipped torques).

    ## Arguments

    ``gym.make("promp_gym/Hockey-v0", goal=None, goal_angle_range=(-20, 20),
    goal_distance_range=(1.0, 2.0), angle_tolerance=3.0, distance_tolerance=0.1,
    movement_duration=1.0, max_settle_time=6.0, stop_speed=0.005, acceleration_limit=200.0,
    kp=400.0, kd=40.0, reset_noise_scale=0.005, puck_position=(0.70, 0.0), puck_mass=0.17,
    puck_friction=0.13, puck_damping=0.095, timestep=0.001, render_mode=None, width=480,
    height=480)``

    ``timestep`` is the physics and control step (s); 2 ms halves the cost of an episode and
    tracks twice as coarsely (the arm's tracking RMS 6.6e-4 instead of 3.3e-4 rad on a test
    sine), 1 ms is the thesis' value and the default.  ``kp``/``kd`` are the computed-torque
    feedback gains (s^-2, s^-1).

    ## Speed

    Measured with ``OMP_NUM_THREADS=1 python scripts/bench_hockey_speed.py --json OUT`` (2-core
    machine, mujoco 4.0.1; three runs of this release with the machine otherwise idle,
    ``scripts/results/bench_hockey_speed.json`` one of them): 13,900-14,200 steps/s with zero
    actions, 4,480-4,720 agent steps/s for the demonstrator's strikes counting the puck's slide
    inside the final step (8,400-8,900 physics steps/s), about 4.5 episodes per second; raw
    ``mj_step`` of the scene 86,600-88,600 steps/s.  The machine is shared: runs beside other jobs
    measured 3,800-4,300 strike and 8,900-14,300 zero-action steps/s.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1000}

    def __init__(self, goal=None, goal_angle_range=(-20.0, 20.0), goal_distance_range=(1.0, 2.0),
                 angle_tolerance: float = 3.0, distance_tolerance: float = 0.1, movement_duration: float = 1.0,
                 max_settle_time: float = 6.0, stop_speed: float = 0.005, acceleration_limit: float = 200.0,
                 kp: float = 400.0, kd: float = 40.0, reset_noise_scale: float = 0.005,
                 puck_position=scene.PUCK_START, puck_mass: float = scene.PUCK_MASS, puck_friction: float = 0.13,
                 puck_damping: float = 0.095, timestep: float = panda.TIMESTEP, render_mode: str | None = None,
                 width: int = 480, height: int = 480):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        width, height = count("width", width), count("height", height)
        self.goal_angle_range = _pair("goal_angle_range", goal_angle_range, "degrees")
        if not -90.0 <= self.goal_angle_range[0] <= self.goal_angle_range[1] <= 90.0:
            raise ValueError(f"goal_angle_range must lie in [-90, 90] degrees (in front of the arm), "
                             f"got {goal_angle_range!r}")
        self.goal_distance_range = _pair("goal_distance_range", goal_distance_range, "m")
        if self.goal_distance_range[0] <= 0:
            raise ValueError(f"goal_distance_range must be positive distances (m), got {goal_distance_range!r}")
        self.goal = None if goal is None else self._check_goal("goal", goal)
        self.angle_tolerance = positive("angle_tolerance", angle_tolerance)
        self.distance_tolerance = positive("distance_tolerance", distance_tolerance)
        self.movement_duration = positive("movement_duration", movement_duration)
        self.max_settle_time = positive("max_settle_time", max_settle_time, allow_zero=True)
        self.stop_speed = positive("stop_speed", stop_speed)
        self.acceleration_limit = positive("acceleration_limit", acceleration_limit)
        self.kp = positive("kp", kp, allow_zero=True)
        self.kd = positive("kd", kd, allow_zero=True)
        self.reset_noise_scale = positive("reset_noise_scale", reset_noise_scale, allow_zero=True)
        try:
            pp = tuple(float(v) for v in puck_position)
        except (TypeError, ValueError):
            pp = ()
        if len(pp) != 2 or not all(np.isfinite(pp)) or not 0.55 <= pp[0] <= 0.8 or abs(pp[1]) > 0.15:
            raise ValueError(f"puck_position must be (x, y) with x in [0.55, 0.8] m and |y| <= 0.15 m (within the "
                             f"arm's strike zone), got {puck_position!r}")
        self.puck_position = np.array(pp)
        self.puck_mass = positive("puck_mass", puck_mass)
        self.puck_friction = positive("puck_friction", puck_friction, allow_zero=True)
        self.puck_damping = positive("puck_damping", puck_damping, allow_zero=True)
        self.timestep = positive("timestep", timestep)
        if self.timestep > 0.005:
            raise ValueError(f"timestep must be at most 0.005 s (the strike needs a fine step), got {timestep!r}")
        horizon = self.movement_duration / self.timestep
        if abs(horizon - round(horizon)) > 1e-6:
            raise ValueError(f"movement_duration ({movement_duration}) must be a multiple of timestep ({timestep})")
        self.horizon = int(round(horizon))
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.timestep)))

        observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64),
            "achieved_goal": spaces.Box(-np.inf, np.inf, (GOAL_DIM,), np.float64),
            "desired_goal": spaces.Box(-np.inf, np.inf, (GOAL_DIM,), np.float64),
        })
        camera = {"lookat": np.array([1.1, 0.0, 0.0]), "distance": 3.2, "azimuth": 0.0, "elevation": -50.0}
        # the model is built with MjSpec, not read from a file: MujocoEnv only checks that
        # model_path exists, so it names the scene's builder
        MujocoEnv.__init__(self, scene.__file__, 1, observation_space, render_mode=render_mode, width=int(width),
                           height=int(height), default_camera_config=camera)
        self.init_qpos[:N] = start_posture(self.puck_position)
        self._puck_qpos = int(self.model.joint("puck_x").qposadr[0])
        self._puck_qvel = int(self.model.joint("puck_x").dofadr[0])
        self.inverse_dynamics = panda.InverseDynamics(self.model, kp=self.kp, kd=self.kd)
        self._desired = np.zeros(GOAL_DIM)
        self._t = 0
        self._ended = True      # no episode before reset()
        self._n_clipped = 0

    # ------------------------------------------------------------------ MuJoCo plumbing
    def _initialize_simulation(self):
        spec = scene.hockey_spec(puck_position=tuple(self.puck_position), puck_mass=self.puck_mass,
                                 puck_friction=self.puck_friction, puck_damping=self.puck_damping,
                                 timestep=self.timestep)
        spec.visual.global_.offwidth = max(640, self.width)
        spec.visual.global_.offheight = max(480, self.height)
        model = spec.compile()
        return model, mujoco.MjData(model)

    def _set_action_space(self):
        lim = np.full(N, getattr(self, "acceleration_limit", 200.0))
        self.action_space = spaces.Box(low=-lim, high=lim, dtype=np.float64)
        return self.action_space

    def _warning_counts(self) -> np.ndarray:
        return np.array([self.data.warning[w].number for w in _UNSTABLE_WARNINGS], dtype=int)

    # ------------------------------------------------------------------ validation
    def _check_goal(self, name, value):
        g = real_array(value)   # numbers only: (True, 1.5) aimed at 1 degree
        if g is None or g.shape != (GOAL_DIM,) or not np.all(np.isfinite(g)) or g[1] <= 0 or abs(g[0]) > 90:
            raise ValueError(f"{name} must be (angle in degrees within [-90, 90], distance > 0 in m), got {value!r}")
        return g   # (a new array: real_array converts)

    # ------------------------------------------------------------------ API
    n_dof = N

    def dynamics_model(self) -> LinearDynamics:
        """The plant for the model-based controller: the computed-torque arm is a double integrator
        in joint space (q̈ = action), stepped velocity first (semi-implicit Euler, ``velocity="backward"``)."""
        return LinearDynamics.double_integrator(N, self.dt, 0.0, velocity="backward")

    @staticmethod
    def flatten_observation(obs) -> np.ndarray:
        """``[observation, achieved_goal, desired_goal]`` as one vector (or a batch), q and q̇ first: the
        demonstration files' layout, not gymnasium's ``spaces.flatten`` order (goals first)."""
        keys = ("observation", "achieved_goal", "desired_goal")
        return np.concatenate([np.asarray(obs[k], dtype=float) for k in keys], axis=-1)

    @staticmethod
    def _vector(obs) -> np.ndarray:
        """The ``observation`` entry of a dict, or the entry itself; a flattened observation is refused."""
        if isinstance(obs, dict):
            return np.asarray(obs["observation"], dtype=float)
        v = np.asarray(obs, dtype=float)
        if v.ndim and v.shape[-1] == OBS_DIM:
            return v
        if v.ndim and v.shape[-1] == OBS_DIM + 2 * GOAL_DIM:
            # two layouts of the same size (class docstring): reading the wrong one returned goal and
            # puck values as joint angles
            raise ValueError(f"a flattened Hockey-v0 observation ({OBS_DIM + 2 * GOAL_DIM} values) is ambiguous: "
                             "gymnasium's spaces.flatten / FlattenObservation order is [achieved_goal, desired_goal, "
                             "observation] (pass obs[..., 4:]), the demonstration files' and "
                             "flatten_observation's [observation, achieved_goal, desired_goal] "
                             f"(pass obs[..., :{OBS_DIM}]); or pass the dict")
        raise ValueError(f"a Hockey-v0 observation is a dict or its 'observation' entry ({OBS_DIM} values); "
                         f"got shape {v.shape}")

    def state_from_observation(self, obs) -> np.ndarray:
        """``y = [q, qdot]`` from an observation dict or its ``observation`` entry (or batches of these)."""
        return self._vector(obs)[..., : 2 * N]

    def phase_from_observation(self, obs) -> np.ndarray:
        """Phase ``t / movement_duration`` from an observation dict or its ``observation`` entry."""
        return self._vector(obs)[..., 2 * N + 4]

    @property
    def puck_xy(self) -> np.ndarray:
        """Puck centre (x, y) in the world (the slide joints measure from the start position)."""
        return self.puck_position + self.data.qpos[self._puck_qpos:self._puck_qpos + 2]

    @property
    def puck_velocity(self) -> np.ndarray:
        return self.data.qvel[self._puck_qvel:self._puck_qvel + 2].copy()

    def displacement_goal(self, xy=None) -> np.ndarray:
        """(angle in degrees, distance in m) of the puck's displacement from its start."""
        d = (self.puck_xy if xy is None else np.asarray(xy, dtype=float)) - self.puck_position
        dist = float(np.hypot(d[0], d[1]))
        return np.array([float(np.degrees(np.arctan2(d[1], d[0]))) if dist > 1e-9 else 0.0, dist])

    def reference_state(self) -> np.ndarray:
        """``[q_ref, qd_ref]`` (14,): the reference the computed-torque loop tracks.

        It is integrated from the commanded accelerations by second-order Euler steps (thesis
        Sec. 2.5.5: "the desired position is obtained from second-order Euler integration of the
        acceleration") and starts at the measured state at reset, or where
        :meth:`set_reference_state` put it.
        """
        ctrl = self.inverse_dynamics
        return np.concatenate([ctrl.q_ref, ctrl.qd_ref])

    def set_reference_state(self, y) -> None:
        """Start the reference at ``y = [q, qd]`` (14,) instead of the measured state.

        Only between :meth:`reset` and the first step; the arm itself stays where the reset put
        it, and the loop's PD pulls it onto the reference.
        """
        if self._t != 0 or self._ended:
            raise RuntimeError("set_reference_state() only between reset() and the first step")
        raw = real_array(y)
        if raw is None or raw.shape != (2 * N,):   # a (7, 2) array was interleaved by reshape
            raise ValueError(f"y must be {2 * N} numbers [q, qd] (shape ({2 * N},)), got {np.shape(y)} of "
                             f"{np.asarray(y).dtype}")
        y = raw
        if not np.all(np.isfinite(y)):
            raise ValueError("y must be finite")
        self.inverse_dynamics.q_ref, self.inverse_dynamics.qd_ref = y[:N].copy(), y[N:].copy()

    def _get_obs(self):
        obs = np.concatenate([self.data.qpos[:N], self.data.qvel[:N], self.puck_xy, self.puck_velocity,
                              [self._t / self.horizon]])
        return {"observation": obs.astype(np.float64), "achieved_goal": self.displacement_goal(),
                "desired_goal": self._desired.copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        self._options = dict(options or {})
        unknown = set(self._options) - {"goal"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)}; the only option is 'goal'")
        if self._options.get("goal") is not None:
            self._options["goal"] = self._check_goal("options['goal']", self._options["goal"])
        self._ended = False
        return MujocoEnv.reset(self, seed=seed, options=options)

    def reset_model(self):
        qpos = self.init_qpos.copy()
        qvel = np.zeros_like(self.init_qvel)
        c = self.reset_noise_scale
        qpos[:N] += self.np_random.uniform(-c, c, N)
        sampled = np.array([self.np_random.uniform(*self.goal_angle_range),
                            self.np_random.uniform(*self.goal_distance_range)])   # always drawn
        goal = self._options.get("goal")
        if goal is None:
            goal = self.goal if self.goal is not None else sampled
        self._desired = np.array(goal, dtype=float)
        self.set_state(qpos, qvel)
        self.inverse_dynamics.reset(self.data)
        self._t = 0
        self._n_clipped = 0
        self._hit = False
        return self._get_obs()

    def _get_reset_info(self):
        return {"phase": 0.0, "final": False}

    # ------------------------------------------------------------------ reward
    def compute_reward(self, achieved_goal, desired_goal, info):
        """Vectorised reward (see the class docstring): ``-(normalised squared error)`` where final, else 0."""
        a = np.asarray(achieved_goal, dtype=float)
        d = np.asarray(desired_goal, dtype=float)
        if a.shape[-1:] != (GOAL_DIM,) or d.shape[-1:] != (GOAL_DIM,):
            raise ValueError(f"achieved_goal and desired_goal must end in a dimension of {GOAL_DIM} "
                             f"(angle, distance), got shapes {a.shape} and {d.shape}")
        cost = (wrap_degrees(a[..., 0] - d[..., 0]) / self.angle_tolerance) ** 2 \
            + ((a[..., 1] - d[..., 1]) / self.distance_tolerance) ** 2
        # non-final steps are 0 whatever the goals (no NaN * 0)
        return np.where(self._final_mask(info, cost.shape), -cost, 0.0)

    @staticmethod
    def _final_mask(info, shape):
        """Which goals are scored: a bool array of ``shape``."""
        if info is None:
            return np.ones(shape, dtype=bool)
        if isinstance(info, dict):
            if "final" not in info:
                raise ValueError(_NO_FINAL_FLAG)
            final = np.asarray(info["final"])
            if final.dtype.kind != "b":   # bool("no") was True: the step writes a bool, a vector env bools
                raise ValueError(f"info['final'] must be a bool or one bool per goal, got {info['final']!r}")
            if final.ndim == 0:
                return np.full(shape, bool(final))
            # a vector env's info: a dict of per-env arrays ("final" one flag per goal)
            if final.size != int(np.prod(shape)):
                raise ValueError(f"info['final'] must be one flag or one per goal ({int(np.prod(shape))}), got "
                                 f"{final.size}")
            return final.astype(bool).reshape(shape)
        items = np.ravel(np.asarray(info, dtype=object))
        if not all(isinstance(i, dict) for i in items):
            raise ValueError(f"info must be a dict or one dict per goal, got {type(info).__name__} holding "
                             f"{sorted({type(i).__name__ for i in items})}")
        if not all("final" in i for i in items):
            raise ValueError(_NO_FINAL_FLAG)
        if not all(isinstance(i["final"], (bool, np.bool_)) for i in items):
            raise ValueError("each info's 'final' must be a bool, got "
                             f"{sorted({type(i['final']).__name__ for i in items})}")
        flags = np.array([bool(i["final"]) for i in items], dtype=bool)
        if flags.size != int(np.prod(shape)):
            raise ValueError(f"info must be a dict or one dict per goal ({int(np.prod(shape))}), got {flags.size}")
        return flags.reshape(shape)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self._final_mask(info, np.shape(np.asarray(achieved_goal))[:-1])

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return np.zeros(np.shape(np.asarray(achieved_goal))[:-1], dtype=bool)

    # ------------------------------------------------------------------ step
    def _simulate(self, qdd) -> bool:
        """One physics step with computed torques; True if the simulation became unstable."""
        before = self._warning_counts()
        tau = self.inverse_dynamics.torques(self.data, qdd)
        self.data.ctrl[:N] = tau
        mujoco.mj_step(self.model, self.data)
        if np.any(self._warning_counts() > before):
            return True
        return not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel)))

    def _settle(self) -> tuple:
        """Hold the arm and simulate until the puck stops; returns (unstable, at_rest, seconds)."""
        ctrl = self.inverse_dynamics
        ctrl.qd_ref = np.zeros(N)
        zero = np.zeros(N)
        n_max = int(round(self.max_settle_time / self.timestep))
        for k in range(n_max):
            if float(np.hypot(*self.puck_velocity)) < self.stop_speed:
                return False, True, k * self.timestep
            if self._simulate(zero):
                return True, False, (k + 1) * self.timestep
        return False, float(np.hypot(*self.puck_velocity)) < self.stop_speed, n_max * self.timestep

    def step(self, action):
        if self._ended or self._t >= self.horizon:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        a = action_vector(action, N, "joint accelerations in rad/s^2")
        unstable = not np.all(np.isfinite(a))
        a = np.where(np.isfinite(a), a, 0.0)
        action_clipped = bool(np.any(np.abs(a) > self.acceleration_limit))
        a = np.clip(a, -self.acceleration_limit, self.acceleration_limit)
        unstable = self._simulate(a) or unstable
        ctrl = self.inverse_dynamics
        self._n_clipped += int(ctrl.last_clipped)
        clipped, constraint = ctrl.last_clipped, ctrl.last_constraint
        self._t += 1
        info = {}
        at_rest, settle = False, 0.0
        if not unstable and self._t >= self.horizon:
            unstable, at_rest, settle = self._settle()
        final = unstable or self._t >= self.horizon
        if unstable and not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))):
            # leave a finite state behind so that render() and the observation stay usable
            mujoco.mj_resetData(self.model, self.data)
            mujoco.mj_forward(self.model, self.data)
        self._ended = final
        obs = self._get_obs()
        self._hit = self._hit or obs["achieved_goal"][1] > 0.01
        info.update({"phase": self._t / self.horizon, "final": bool(final), "puck_position": self.puck_xy,
                     "puck_speed": float(np.hypot(*self.puck_velocity)), "action_clipped": action_clipped,
                     "torque_clipped": bool(clipped),
                     "constraint_torque": bool(constraint), "hit": bool(self._hit)})
        if final:
            err_a = float(wrap_degrees(obs["achieved_goal"][0] - self._desired[0]))
            err_d = float(obs["achieved_goal"][1] - self._desired[1])
            info.update({"is_success": bool(not unstable and abs(err_a) <= self.angle_tolerance
                                            and abs(err_d) <= self.distance_tolerance),
                         "angle_error": err_a, "distance_error": err_d, "rest_angle": float(obs["achieved_goal"][0]),
                         "rest_distance": float(obs["achieved_goal"][1]), "settle_time": float(settle),
                         "puck_at_rest": bool(at_rest), "n_torque_clipped": int(self._n_clipped)})
        if unstable:
            info["sim_unstable"] = True
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, bool(final), False, info
