"""The shared 7-DoF arm: a torque-driven Franka Emika Panda with an inverse-dynamics interface.

The thesis' arm experiments (Sec. 2.5.3 astrojax, 2.5.4 maracas, 2.5.5 hockey; Sec. 3.4.6
flask) ran on a 7-DoF KUKA lightweight arm whose accelerations were commanded through an
inverse-dynamics controller at a control step of 1 ms (Sec. 2.5.5: "The ProMPs provide at every
time point the desired acceleration, while the desired position is obtained from second-order
Euler integration of the acceleration").  No KUKA model ships with the installed packages; the
Franka Panda of gymnasium-robotics (``envs/assets/kitchen_franka/franka_assets``, Apache-2.0,
after github.com/vikashplus/franka) is the closest 7-DoF arm at hand.  Its model files are read
from the installed package at run time (:func:`panda_spec`), never copied.

Changes to the shipped model (each a decision; the parameters are arguments of :func:`panda_spec`)
--------------------------------------------------------------------------------------------------
* **Actuators.** The shipped position servos (``actuator.xml``) are left out; seven direct
  torque motors take their place, limited to ``TORQUE_LIMITS`` = +-87 N m (joints 1-4) and
  +-12 N m (joints 5-7), Franka's published limits.
* **Gripper.** The two finger bodies (and their slide joints) and the hand housing are
  removed: a task mounts its tool on the flange instead.  Link 7 keeps its own 0.2 kg.
* **Attachment frame.** A massless body ``attachment`` (with a site of the same name) sits at the
  flange, 0.107 m along link 7's z axis (where the shipped hand was mounted); its z axis is the
  flange normal.  Tools are added as children of that body (:func:`attach_tool` helps).
* **Joint damping.** The shipped damping (100 N m s/rad on joints 1-4, 10 on 5-7) belongs to
  the position servos; with torque motors it saturates the torque limits at moderate speeds
  (100 N m s/rad x 1 rad/s > 87 N m).  Default here: ``JOINT_DAMPING`` = 1 (joints 1-4) and 0.5
  (joints 5-7) N m s/rad with armature ``ARMATURE`` = 0.1 kg m^2 on every joint (rotor inertia;
  it also keeps the light wrist well conditioned).  MuJoCo 4 stores joint damping as a
  3-vector ``[d, 0, 0]``.
* **Timestep.** ``TIMESTEP`` = 1 ms (the thesis' control step), ``implicitfast`` integrator.

Joint limits (rad, from the shipped model)
------------------------------------------
``JOINT_LIMITS`` = joint 1 +-2.8973, joint 2 +-1.7628, joint 3 +-2.8973, joint 4 [-3.0718, -0.4],
joint 5 +-2.8973, joint 6 [-1.6573, 2.1127], joint 7 +-2.8973: those of gymnasium-robotics'
``chain.xml``.  They differ from Franka's published ones in two joints: joint 4's upper limit
(Franka: -0.0698) and joint 6, whose zero is shifted in that model (Franka: [-0.0175, 3.7525]).
They are MuJoCo joint limits (soft constraints).  Franka's velocity limits (2.175 rad/s joints 1-4, 2.61 rad/s joints 5-7) are
documented as ``VELOCITY_LIMITS`` but not enforced by the simulation.

Inverse-dynamics acceleration interface (:class:`InverseDynamics`)
------------------------------------------------------------------
The action is a desired joint acceleration ``qdd_ref``.  As in the thesis, a reference
``(q_ref, qd_ref)`` is integrated from it by second-order Euler steps, and the torque is the
computed torque with feedback,

``qdd_cmd = qdd_ref + Kp (q_ref - q) + Kd (qd_ref - qd)``,  ``tau = ID(q, qd, qdd_cmd)``,

``ID`` being ``mujoco.mj_inverse`` evaluated on a scratch ``MjData`` at the measured state (the
rigid-body model with gravity, Coriolis, joint damping and armature, and joint-limit
constraints; contacts with the world are left out by default, as a real robot's model does not
know where its tool touches: they act as disturbances the feedback rejects).  Torques are
clipped to the limits; :attr:`InverseDynamics.last_clipped` and
:attr:`InverseDynamics.last_constraint` flag a clipped step and a step on which the inverse
needed constraint torques above ``constraint_threshold`` (a passed joint limit, or a tool in the
floor when contacts are included).

Measured on this machine (mujoco 4.0.1, ``tests/robots/test_panda.py``; reproduce with
``python -m pytest -q tests/robots/test_panda.py -s``): tracking 0.3-0.5 rad, 0.5-1 Hz sines on
all joints for 2 s at dt = 1 ms with the default gains (Kp = 400 s^-2, Kd = 40 s^-1) gives an RMS
joint error of 3.3e-4 rad (worst 8.3e-4; at dt = 2 ms: 6.6e-4) about :data:`HOME_POSTURE`;
feed-forward alone drifts (RMS 1.0e-2 rad, worst 3.0e-2 rad after 2 s).  Commanding accelerations
only, the measured state stays within 7.7e-5 rad RMS of the integrated reference (2e-17 with
``discrete_inverse=True``).  Speed (``OMP_NUM_THREADS=1 python scripts/bench_hockey_speed.py --json
OUT``, rows ``arm_control_step`` and ``arm_raw_mj_step``; three runs, the machine otherwise idle):
one control step (inverse dynamics + ``mj_step``, in Python) 37,600-38,500 steps/s; raw
``mj_step`` of the bare arm 187,000-191,000 steps/s.  (The figures quoted before, 14 k and 90 k,
had no command behind them and were 2-3 times too low.)
"""
from __future__ import annotations

import copy
import importlib.util
import os
from typing import Sequence

import mujoco
import numpy as np

from ..core.checks import flag, positive

__all__ = ["panda_spec", "panda_model", "attach_tool", "InverseDynamics", "franka_assets_dir", "JOINT_NAMES",
           "TORQUE_LIMITS", "JOINT_LIMITS", "VELOCITY_LIMITS", "JOINT_DAMPING", "ARMATURE", "TIMESTEP",
           "HOME_POSTURE", "N_DOF", "FLANGE_OFFSET"]

N_DOF = 7
#: joint names in the compiled model (as shipped).
JOINT_NAMES = tuple(f"robot:panda0_joint{i}" for i in range(1, N_DOF + 1))
#: motor limits in N m (Franka datasheet).
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: joint position limits in rad (the shipped model).
JOINT_LIMITS = ((-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.4),
                (-2.8973, 2.8973), (-1.6573, 2.1127), (-2.8973, 2.8973))
#: Franka's joint velocity limits in rad/s (documented, not enforced by the simulation).
VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
#: viscous joint damping in N m s/rad (shipped: 100 and 10, which saturate the torque motors).
JOINT_DAMPING = (1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5)
#: armature (reflected rotor inertia) in kg m^2 on every joint.
ARMATURE = 0.1
#: physics step in s: the thesis' 1 ms control step.
TIMESTEP = 0.001
#: distance of the flange from link 7's origin along its z axis (the shipped hand's mount).
FLANGE_OFFSET = 0.107
#: a comfortable posture inside all limits: Franka's "ready" pose (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4)
#: in this model's joint-6 convention, whose zero is Franka's pi/2 (``chain.xml`` builds link 6
#: turned by ``euler="1.57 0 1.57"``), so q6 = 0: the flange points straight down.  (Until a probe
#: checked the flange, this was Franka's q6 = pi/2 read in this model, which points it horizontally.)
HOME_POSTURE = (0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.785)

_WRAPPER = """<mujoco model="{name}">
  <include file="assets.xml"/>
  <worldbody>
    <include file="chain.xml"/>
  </worldbody>
</mujoco>
"""


def franka_assets_dir() -> str:
    """Folder of the Franka Panda model files inside the installed gymnasium-robotics package.

    Found without importing the package (its import prints deprecation notices).
    """
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("the 7-DoF arm reads its model from gymnasium-robotics; install gymnasium-robotics")
    folder = os.path.join(list(spec.submodule_search_locations)[0], "envs", "assets", "kitchen_franka",
                          "franka_assets")
    if not os.path.isfile(os.path.join(folder, "chain.xml")):
        raise ImportError(f"gymnasium-robotics has no Franka Panda model at {folder}")
    return folder


def _per_joint(name, value, n=N_DOF, positive=True):
    arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if arr is None or arr.ndim > 1:
        raise ValueError(f"{name} must be a number or {n} numbers, got {value!r}")
    arr = np.broadcast_to(arr, (n,)).copy() if arr.ndim == 0 else arr
    bad = arr <= 0 if positive else arr < 0
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(bad):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} number or {n} {kind} numbers, got {value!r}")
    return arr


def panda_spec(timestep: float = TIMESTEP, joint_damping: Sequence[float] | float = JOINT_DAMPING,
               armature: Sequence[float] | float = ARMATURE,
               torque_limits: Sequence[float] | float = TORQUE_LIMITS, base_position=(0.0, 0.0, 0.0),
               base_yaw: float = 0.0, integrator: str = "implicitfast", name: str = "panda") -> mujoco.MjSpec:
    """An ``MjSpec`` of the torque-driven Panda (see the module docstring), ready for a task to extend.

    Names: joints :data:`JOINT_NAMES`, motors ``motor1`` .. ``motor7``, bodies ``panda0_link0`` ..
    ``panda0_link7`` and ``attachment`` (site ``attachment``) at the flange.

    :param timestep: physics step in s (> 0; default 1 ms).
    :param joint_damping: viscous damping per joint in N m s/rad (>= 0; scalar or 7 values).
    :param armature: rotor inertia per joint in kg m^2 (>= 0; scalar or 7 values).
    :param torque_limits: motor limits in N m (> 0; scalar or 7 values).
    :param base_position: world position of the base (link 0).
    :param base_yaw: rotation of the base about the world z axis in rad.
    :param integrator: MuJoCo integrator: ``"euler"``, ``"implicitfast"``, ``"implicit"`` or ``"rk4"``.
    :param name: the model's name.
    """
    if isinstance(timestep, bool) or not isinstance(timestep, (int, float, np.integer, np.floating)) \
            or not np.isfinite(timestep) or timestep <= 0:
        raise ValueError(f"timestep must be a positive number (s), got {timestep!r}")
    damping = _per_joint("joint_damping", joint_damping, positive=False)
    arm = _per_joint("armature", armature, positive=False)
    limits = _per_joint("torque_limits", torque_limits)
    base = np.asarray(base_position, dtype=float)
    if base.shape != (3,) or not np.all(np.isfinite(base)):
        raise ValueError(f"base_position must be 3 finite numbers, got {base_position!r}")
    if isinstance(base_yaw, bool) or not isinstance(base_yaw, (int, float, np.integer, np.floating)) \
            or not np.isfinite(base_yaw):
        raise ValueError(f"base_yaw must be a finite number (rad), got {base_yaw!r}")
    integrators = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                   "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
    if integrator not in integrators:
        raise ValueError(f"integrator must be one of {sorted(integrators)}, got {integrator!r}")

    folder = franka_assets_dir()
    include = {}
    for fname in ("assets.xml", "chain.xml"):
        with open(os.path.join(folder, fname), "rb") as fh:
            include[fname] = fh.read()
    spec = mujoco.MjSpec.from_string(_WRAPPER.format(name=name), include=include)
    spec.meshdir = os.path.join(folder, "meshes")
    spec.option.timestep = float(timestep)
    spec.option.integrator = integrators[integrator]

    # the gripper goes: fingers (bodies with their slide joints), hand housing, its site
    for finger in ("panda0_leftfinger", "panda0_rightfinger"):
        spec.delete(spec.body(finger))
    link7 = spec.body("panda0_link7")
    for geom in list(link7.geoms):
        if geom.meshname.startswith("hand_"):
            spec.delete(geom)
    spec.delete(spec.site("end_effector"))
    # the flange frame a tool is mounted on
    flange = link7.add_body(name="attachment", pos=[0.0, 0.0, FLANGE_OFFSET])
    flange.add_site(name="attachment", pos=[0.0, 0.0, 0.0], size=[0.01, 0.01, 0.01], rgba=[0.9, 0.2, 0.2, 1.0])

    base_body = spec.body("panda0_link0")
    base_body.pos = base
    base_body.quat = [np.cos(base_yaw / 2), 0.0, 0.0, np.sin(base_yaw / 2)]
    for i, jname in enumerate(JOINT_NAMES):
        joint = spec.joint(jname)
        # mujoco >= 4 stores joint damping as a 3-vector [d, 0, 0], earlier versions as a scalar
        joint.damping = [float(damping[i]), 0.0, 0.0] if np.size(joint.damping) == 3 else float(damping[i])
        joint.armature = float(arm[i])
        spec.add_actuator(name=f"motor{i + 1}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gainprm=[1.0] + [0.0] * 9, biasprm=[0.0] * 10, ctrllimited=True,
                          ctrlrange=[-float(limits[i]), float(limits[i])])
    return spec


def panda_model(**kwargs) -> mujoco.MjModel:
    """The compiled arm alone (arguments of :func:`panda_spec`)."""
    return panda_spec(**kwargs).compile()


def attach_tool(spec: mujoco.MjSpec, name: str = "tool") -> "mujoco.MjsBody":
    """Add an empty child body ``name`` at the flange frame; add the tool's geoms to it."""
    return spec.body("attachment").add_body(name=name)


class InverseDynamics:
    """Computed-torque control of the arm's joints: the action is a joint acceleration.

    ``qdd_cmd = qdd_ref + Kp (q_ref - q) + Kd (qd_ref - qd)``, ``tau = clip(ID(q, qd, qdd_cmd))``
    (module docstring).  The reference ``(q_ref, qd_ref)`` is integrated from the commanded
    accelerations by second-order Euler steps of ``dt`` (Sec. 2.5.5); :meth:`reset` sets it to
    the measured state.

    :param model: a model whose first 7 degrees of freedom are the arm's (any model built
        from :func:`panda_spec`, with further bodies added after the arm).
    :param kp, kd: feedback gains in s^-2 and s^-1 (scalars or 7 values, >= 0).  Defaults:
        critically damped at 20 rad/s.
    :param dt: the control step in s (default the model's timestep).
    :param include_contacts: evaluate the inverse with the world's contacts (default False: the
        controller's model is the arm alone; joint limits are always included).
    :param constraint_threshold: constraint torque (N m, any joint) above which a step is flagged.
    :param discrete_inverse: evaluate the inverse of MuJoCo's discrete step (``mjENBL_INVDISCRETE``
        on the controller's copy of the model) instead of the continuous-time inverse (default
        False, which the hockey task's documented numbers were measured with).  ``mj_step``
        integrates the joint damping implicitly (``implicitfast``), which the continuous inverse
        does not know: commanding accelerations only, the arm then stays within about 1e-4 rad of
        the integrated reference (module docstring); with True, to round-off
        (``tests/robots/test_panda.py``).
    """

    def __init__(self, model: mujoco.MjModel, kp: Sequence[float] | float = 400.0,
                 kd: Sequence[float] | float = 40.0, dt: float | None = None, include_contacts: bool = False,
                 constraint_threshold: float = 50.0, discrete_inverse: bool = False):
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if model.nv < N_DOF or model.nu < N_DOF:
            raise ValueError(f"model must have the arm's {N_DOF} joints and motors first, got nv={model.nv}, "
                             f"nu={model.nu}")
        for i, jname in enumerate(JOINT_NAMES):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
            if jid < 0 or int(model.jnt_dofadr[jid]) != i:
                raise ValueError(f"model: joint {jname!r} must be degree of freedom {i}")
        self.kp = _per_joint("kp", kp, positive=False)
        self.kd = _per_joint("kd", kd, positive=False)
        self.dt = positive("dt", model.opt.timestep if dt is None else dt)                 # s
        self.constraint_threshold = positive("constraint_threshold", constraint_threshold)   # N m
        self.model = model
        self.discrete_inverse = flag("discrete_inverse", discrete_inverse)
        include_contacts = flag("include_contacts", include_contacts)   # ("False" kept the contacts)
        self._scratch_model = model
        if not include_contacts or self.discrete_inverse:
            self._scratch_model = copy.deepcopy(model)      # (the caller's model is left as it is)
        if not include_contacts:
            self._scratch_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        if self.discrete_inverse:
            self._scratch_model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
        self.scratch = mujoco.MjData(self._scratch_model)
        self.limits = model.actuator_ctrlrange[:N_DOF].copy()
        self.q_ref = np.zeros(N_DOF)
        self.qd_ref = np.zeros(N_DOF)
        self.last_clipped = False
        self.last_constraint = False
        self.last_torque = np.zeros(N_DOF)

    def reset(self, data: mujoco.MjData) -> None:
        """Set the reference to the measured arm state."""
        self.q_ref = data.qpos[:N_DOF].copy()
        self.qd_ref = data.qvel[:N_DOF].copy()
        self.last_clipped = self.last_constraint = False

    def check_acceleration(self, qdd) -> np.ndarray:
        """``qdd`` as a float array of shape (7,); ValueError naming ``action`` otherwise."""
        try:
            a = np.asarray(qdd, dtype=float).reshape(N_DOF)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {N_DOF} joint accelerations (rad/s^2), shape ({N_DOF},), "
                             f"got shape {np.shape(qdd)}") from None
        return a

    def torques(self, data: mujoco.MjData, qdd_ref, q_ref=None, qd_ref=None) -> np.ndarray:
        """Torques for the commanded acceleration at the measured state of ``data``; advances the reference.

        :param qdd_ref: desired joint accelerations (7,) in rad/s^2.
        :param q_ref, qd_ref: an external reference for this step (e.g. an analytic trajectory);
            default: the reference integrated from the past accelerations.  Either both or none.
        Non-finite accelerations are a ValueError (the env catches them before calling).
        """
        qdd = self.check_acceleration(qdd_ref)
        if not np.all(np.isfinite(qdd)):
            raise ValueError("action must be finite joint accelerations, got non-finite values")
        if (q_ref is None) != (qd_ref is None):
            raise ValueError("q_ref and qd_ref must be given together")
        if q_ref is not None:
            for name, val in (("q_ref", q_ref), ("qd_ref", qd_ref)):
                arr = np.asarray(val, dtype=float)
                if arr.shape != (N_DOF,) or not np.all(np.isfinite(arr)):
                    raise ValueError(f"{name} must be {N_DOF} finite numbers, got {val!r}")
            self.q_ref, self.qd_ref = np.array(q_ref, dtype=float), np.array(qd_ref, dtype=float)
        q, qd = data.qpos[:N_DOF], data.qvel[:N_DOF]
        cmd = qdd + self.kp * (self.q_ref - q) + self.kd * (self.qd_ref - qd)
        s = self.scratch
        s.qpos[:] = data.qpos
        s.qvel[:] = data.qvel
        s.qacc[:] = data.qacc          # the other bodies' (objects') accelerations: last step's
        s.qacc[:N_DOF] = cmd
        mujoco.mj_inverse(self._scratch_model, s)
        tau = s.qfrc_inverse[:N_DOF].copy()
        self.last_constraint = bool(np.max(np.abs(s.qfrc_constraint[:N_DOF])) > self.constraint_threshold) \
            if s.nefc else False
        clipped = np.clip(tau, self.limits[:, 0], self.limits[:, 1])
        self.last_clipped = bool(np.any(clipped != tau)) or not np.all(np.isfinite(tau))
        clipped = np.where(np.isfinite(clipped), clipped, 0.0)
        self.last_torque = clipped
        # Euler step of the second-order reference (Sec. 2.5.5), velocity first as MuJoCo's
        # integrators step the plant.  The measured state follows it to ~1e-4 rad, not exactly:
        # mj_inverse is continuous-time, the plant's joint damping is integrated implicitly
        # (discrete_inverse=True inverts the discrete step and closes that gap to round-off)
        self.qd_ref = self.qd_ref + qdd * self.dt
        self.q_ref = self.q_ref + self.qd_ref * self.dt
        return clipped
