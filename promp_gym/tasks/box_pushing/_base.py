"""What the two quad-link tasks share: a MujocoEnv on a generated planar-arm model."""
from __future__ import annotations

import numpy as np
import mujoco
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

from ...core.checks import action_vector, count
from ...robots import planar_arm
from ...robots.simulation import CopyableMujocoEnv

__all__ = ["PlanarArmEnv"]

#: MuJoCo warnings that mean the simulation blew up (MuJoCo resets the state on BADQACC).
_UNSTABLE_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                                            mujoco.mjtWarning.mjWARN_BADQPOS))


class PlanarArmEnv(CopyableMujocoEnv, MujocoEnv):
    """Base class: a torque-controlled planar arm whose MJCF is generated in Python.

    Subclasses pass the MJCF text and implement ``_task_obs`` / ``_task_step`` hooks.
    Observations start with ``[q (n_dof), qdot (n_dof), phase]``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}
    n_dof = 4

    def __init__(self, xml: str, frame_skip: int, obs_dim: int, duration: float, render_mode=None,
                 width: int = 480, height: int = 480, camera_config: dict | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        width, height = count("width", width), count("height", height)
        self._xml = xml
        observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        # the model is generated, not read from a file: _initialize_simulation builds it from
        # self._xml; MujocoEnv only checks that model_path exists, so it names the generator
        super().__init__(planar_arm.__file__, frame_skip, observation_space, render_mode=render_mode,
                         width=int(width), height=int(height), default_camera_config=camera_config)
        self.duration = float(duration)
        horizon = self.duration / self.dt
        if abs(horizon - round(horizon)) > 1e-6:
            raise ValueError(f"duration ({duration}) must be a multiple of the control step dt ({self.dt})")
        self.horizon = int(round(horizon))
        self._t = 0
        self._ended = True      # no episode before reset()
        self._site_ee = self.model.site("ee").id
        # scratch data for the forward kinematics of the current joint angles (ee_position)
        self._kinematics = mujoco.MjData(self.model)
        self._sensor_adr = int(self.model.sensor("ee_force").adr[0])
        self._warn_counts = np.zeros(len(_UNSTABLE_WARNINGS), dtype=int)

    # ------------------------------------------------------------------ MuJoCo plumbing
    def _initialize_simulation(self):
        model = mujoco.MjModel.from_xml_string(self._xml)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    def _set_action_space(self):
        low, high = self.model.actuator_ctrlrange.copy().T
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float64)
        return self.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._ended = False
        return super().reset(seed=seed, options=options)

    def _warning_counts(self) -> np.ndarray:
        return np.array([self.data.warning[w].number for w in _UNSTABLE_WARNINGS], dtype=int)

    # ------------------------------------------------------------------ shared API
    def state_from_observation(self, obs) -> np.ndarray:
        """``y = [q, qdot]`` from an observation (or a batch of them)."""
        return np.asarray(obs, dtype=float)[..., : 2 * self.n_dof]

    def phase_from_observation(self, obs) -> np.ndarray:
        """Phase ``t / duration`` from an observation (or a batch of them)."""
        return np.asarray(obs, dtype=float)[..., 2 * self.n_dof]

    @property
    def ee_position(self) -> np.ndarray:
        """End-effector ``(x, z)`` in the world: the site ``ee`` at the current joint angles.

        Computed by ``mj_kinematics`` on scratch data from ``data.qpos``, not read from
        ``data.site_xpos``: ``mj_step`` computes positions *before* it integrates, so after a step
        ``site_xpos`` belongs to the state one physics substep (2 ms) earlier -- 6 mm on average and
        11 mm at most on the shipped quad-link policy, against a 5 cm tolerance (the v0 behaviour;
        ``scripts/diagnose_ee_reading.py``).
        The simulation itself is left untouched.
        """
        k = self._kinematics
        k.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(self.model, k)
        return k.site_xpos[self._site_ee][[0, 2]].copy()

    def ee_positions(self, states) -> np.ndarray:
        """End-effector ``(x, z)`` of joint states ``[q, qdot, ...]``, ``(..., 2)``: the planar arm's
        forward kinematics (:func:`promp_gym.robots.forward_kinematics`, the site ``ee`` of the
        model at those joint angles).  What the figures use to show demonstrations and reproductions
        in the task space where the via-points are.
        """
        y = np.asarray(states, dtype=float)
        if y.ndim < 1 or y.shape[-1] < self.n_dof:
            raise ValueError(f"states must have at least {self.n_dof} entries [q, ...] per row, got shape {y.shape}")
        return planar_arm.forward_kinematics(y[..., : self.n_dof])[..., :2]

    @property
    def ee_force(self) -> np.ndarray:
        """Force ``(F_x, F_z)`` in N that the environment exerts on the end-effector, world frame.

        MuJoCo's ``force`` sensor reports, in the site frame, the force the last link exerts on
        the fingertip body; its negative, rotated to the world, is the force of the
        surroundings on the fingertip (up to the fingertip's 1 g weight and inertia).  Pushing
        a box along +x therefore reads ``F_x < 0``, the sign convention of Fig. 3.4.

        MuJoCo evaluates sensors before it integrates, so after a step this is the force of the
        last physics substep's start (2 ms earlier), rotated with that substep's frame: a 2-ms
        sensor lag, kept as it is because it is part of the observation (unlike
        :attr:`ee_position`, which v1 computes at the observed joint angles).
        """
        f_site = self.data.sensordata[self._sensor_adr:self._sensor_adr + 3]
        f_world = -self.data.site_xmat[self._site_ee].reshape(3, 3) @ f_site   # the sensor's own (substep) frame
        return f_world[[0, 2]].copy()

    def _base_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[: self.n_dof], self.data.qvel[: self.n_dof],
                               [self._t / self.horizon]]).astype(np.float64)

    def _apply_action(self, action):
        """Validate, clip and simulate one control step; returns ``(u, unstable, clipped)``, ``u`` the
        applied (clipped) torques, ``clipped`` whether an entry was outside the action space."""
        if self._t >= self.horizon or self._ended:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        u = action_vector(action, self.n_dof, "joint torques in N m")
        unstable = not np.all(np.isfinite(u))
        u = np.where(np.isfinite(u), u, 0.0)
        low, high = self.action_space.low, self.action_space.high
        clipped = bool(np.any((u < low) | (u > high)))
        u = np.clip(u, low, high)
        before = self._warning_counts()
        self.do_simulation(u, self.frame_skip)
        self._t += 1
        state = np.concatenate([self.data.qpos, self.data.qvel, self.data.sensordata])
        if np.any(self._warning_counts() > before) or not np.all(np.isfinite(state)):
            unstable = True
        self._ended = unstable or self._t >= self.horizon
        if unstable and not np.all(np.isfinite(state)):
            # leave a finite state behind so that render() and the observation stay usable
            mujoco.mj_resetData(self.model, self.data)
            mujoco.mj_forward(self.model, self.data)
        return u, unstable, clipped
