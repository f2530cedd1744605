"""The hockey scene: the 7-DoF arm holding a stick, a puck on the floor (thesis Sec. 2.5.5, Fig. 2.12(a)).

Built with ``mujoco.MjSpec`` on top of :func:`promp_gym.robots.panda.panda_spec`.  All numbers are
module constants or arguments of :func:`hockey_spec`.

Stick
-----
A shaft (capsule of radius 1.2 cm, ``SHAFT_LENGTH`` = 0.36 m, 0.25 kg) along the flange's z axis
and a blade (box 1.6 cm thick, 12 cm wide, 4 cm tall, 0.1 kg) at its end.  The blade's face
normal is the flange's x axis; the site ``blade`` marks the blade's centre with the flange's
orientation.  Its contact with the puck has friction 0.05 (a smooth blade: the puck leaves along
the face normal) and a soft, under-damped contact (``BLADE_SOLREF``, ``BLADE_SOLIMP``): a struck
puck leaves at about 1.33 times the blade's speed, as a real puck leaves a stick faster than the
blade moves; the blade penetrates the puck by 5-10 mm during the 15-ms contact (1.2-3 m/s).

Puck
----
An ice-hockey puck: cylinder of radius 3.8 cm and height 2.54 cm (``PUCK_RADIUS``,
``PUCK_HALF_HEIGHT``), 0.17 kg, with four degrees of freedom (slides along x, y, z and a hinge
about z; it cannot tip, which a puck sliding flat hardly does).  The floor carries the sliding
friction, ``puck_friction`` (default 0.13, the floor's geom has contact priority so this is the
coefficient used) with an elliptic friction cone (the default pyramidal cone lets a puck slide
farther at 45 degrees than along an axis: sqrt(2) times with friction alone, less with the
damping below), plus viscous damping ``puck_damping``
(default 0.095 N s/m) on the x/y slides, a stand-in for air drag and rolling losses.  Measured
(``tests/tasks/test_hockey.py``): a puck sliding at 2 m/s stops after 1.01 m, at 4 m/s after
3.02 m, in every direction.
"""
from __future__ import annotations

import numpy as np
import mujoco

from ...robots import panda

__all__ = ["hockey_spec", "PUCK_RADIUS", "PUCK_HALF_HEIGHT", "PUCK_MASS", "SHAFT_LENGTH", "BLADE_HALF",
           "BLADE_CLEARANCE", "PUCK_START", "PUCK_JOINTS", "PREFERRED_POSTURE", "blade_rotation", "blade_ik",
           "blade_jacobian", "blade_height", "address_pose"]

PUCK_RADIUS = 0.038
PUCK_HALF_HEIGHT = 0.0127
PUCK_MASS = 0.17
SHAFT_LENGTH = 0.36
SHAFT_RADIUS = 0.012
SHAFT_MASS = 0.25
#: blade half sizes: thickness (along the face normal), width, height.
BLADE_HALF = (0.008, 0.06, 0.02)
BLADE_MASS = 0.1
#: MuJoCo solref (time constant s, damping ratio) and solimp of the blade's contacts: a soft,
#: under-damped contact resolved over about 15 physics steps, so that the puck leaves faster than
#: the blade (about 1.33 x its speed, a restitution near 0.3, as a puck leaves a stick) and the
#: outcome does not depend on where between two 1-ms steps the contact begins.  Measured (shifting
#: the puck by 0-3 mm under the same strike): resting distances within 3.2 %; with a stiff
#: (0.005 s, 0.3) contact resolved in 3 steps they varied by 19 %, and MuJoCo's default (0.02 s, 1)
#: lets the puck leave slower than the blade (0.8 x) so that the blade runs into it again.
BLADE_SOLREF = (0.02, 0.2)
BLADE_SOLIMP = (0.5, 0.95, 0.01, 0.5, 2.0)
#: gap between the blade's lower edge and the floor at the nominal strike.
BLADE_CLEARANCE = 0.004
#: nominal puck position (x, y) in m, the arm's base at the origin, x forward.
PUCK_START = (0.70, 0.0)
PUCK_JOINTS = ("puck_x", "puck_y", "puck_z", "puck_yaw")


def hockey_spec(puck_position=PUCK_START, puck_mass: float = PUCK_MASS, puck_friction: float = 0.13,
                puck_damping: float = 0.095, timestep: float = panda.TIMESTEP) -> mujoco.MjSpec:
    """The scene's ``MjSpec``; the arm's seven joints come first, the puck's four after them."""
    spec = panda.panda_spec(timestep=timestep, name="hockey")
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    world = spec.worldbody
    spec.add_texture(name="ice", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.93, 0.95, 0.98], rgb2=[0.86, 0.9, 0.95], width=512, height=512)
    spec.add_material(name="ice", textures=["", "ice"], texrepeat=[10, 10], texuniform=True)
    world.add_light(pos=[0.5, 0.0, 3.0], dir=[0.0, 0.0, -1.0], type=int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
                    diffuse=[0.8, 0.8, 0.8])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[6.0, 6.0, 0.1], material="ice",
                   friction=[puck_friction, 0.005, 0.0001], priority=1, contype=1, conaffinity=3)
    # shooting lines every 10 degrees from the puck's start, drawn on the floor (no collisions)
    for deg in range(-30, 31, 10):
        a = np.radians(deg)
        world.add_site(name=f"line{deg:+d}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       pos=[puck_position[0] + 1.5 * np.cos(a), puck_position[1] + 1.5 * np.sin(a), 0.0005],
                       quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)], size=[1.5, 0.003, 0.0005],
                       rgba=[0.7, 0.2, 0.2, 0.5] if deg == 0 else [0.5, 0.5, 0.7, 0.35])
    world.add_camera(name="top", pos=[1.4, 0.0, 4.0], xyaxes=[0, -1, 0, 1, 0, 0], fovy=60)

    # the stick on the flange
    tool = panda.attach_tool(spec, "stick")
    tool.add_geom(name="shaft", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[SHAFT_RADIUS, 0, 0],
                  fromto=[0, 0, 0, 0, 0, SHAFT_LENGTH - BLADE_HALF[2]], mass=SHAFT_MASS, rgba=[0.55, 0.35, 0.2, 1],
                  contype=2, conaffinity=0)
    tool.add_geom(name="blade", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BLADE_HALF),
                  pos=[0, 0, SHAFT_LENGTH], mass=BLADE_MASS, rgba=[0.15, 0.15, 0.15, 1],
                  friction=[0.05, 0.005, 0.0001], priority=2, solref=list(BLADE_SOLREF),
                  solimp=list(BLADE_SOLIMP), contype=2, conaffinity=0)
    tool.add_site(name="blade", pos=[0, 0, SHAFT_LENGTH], size=[0.01, 0.01, 0.01])

    puck = world.add_body(name="puck", pos=[puck_position[0], puck_position[1], PUCK_HALF_HEIGHT])
    for name, axis, jtype, damping in (("puck_x", [1, 0, 0], mujoco.mjtJoint.mjJNT_SLIDE, puck_damping),
                                       ("puck_y", [0, 1, 0], mujoco.mjtJoint.mjJNT_SLIDE, puck_damping),
                                       ("puck_z", [0, 0, 1], mujoco.mjtJoint.mjJNT_SLIDE, 0.0),
                                       ("puck_yaw", [0, 0, 1], mujoco.mjtJoint.mjJNT_HINGE, 0.0)):
        puck.add_joint(name=name, type=jtype, axis=axis, damping=[damping, 0, 0])
    puck.add_geom(name="puck", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[PUCK_RADIUS, PUCK_HALF_HEIGHT, 0],
                  mass=puck_mass, rgba=[0.05, 0.05, 0.05, 1], contype=1, conaffinity=3)
    # collisions: the arm's meshes (contype 1, conaffinity 1) touch the floor and the puck; the stick
    # (contype 2, conaffinity 0) touches the puck and the floor (both conaffinity 3), not the arm
    return spec


#: joint posture the strike postures are drawn towards (null space of the blade pose): elbow up,
#: wrist pitched so that the flange points down in front of the base.
PREFERRED_POSTURE = (0.0, 0.3, 0.0, -1.8, 0.0, 0.5, 0.0)


def blade_rotation(angle_deg: float, pitch: float = 0.0) -> np.ndarray:
    """World orientation of the blade frame: face normal along the shooting angle, shaft down.

    ``pitch`` (rad) tilts the shaft about the blade's width axis: positive, the blade trails the
    flange (a backswing); negative, it leads (a follow-through).
    """
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a), 0.0])
    y = np.array([np.sin(a), -np.cos(a), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    c, s = np.cos(pitch), np.sin(pitch)
    x_new = c * n + s * z
    z_new = -s * n + c * z
    return np.stack([x_new, y, z_new], axis=1)


def _rot_error(r_target, r):
    e = 0.5 * (np.cross(r[:, 0], r_target[:, 0]) + np.cross(r[:, 1], r_target[:, 1]) + np.cross(r[:, 2], r_target[:, 2]))
    return e


def blade_ik(model: mujoco.MjModel, target_pos, target_rot, q_init, q_preferred=PREFERRED_POSTURE,
             iterations: int = 300, tol: float = 1e-10, null_gain: float = 0.2, data: mujoco.MjData | None = None):
    """Arm joint angles putting the site ``blade`` at ``target_pos`` with orientation ``target_rot``.

    Damped least squares on the 6-D pose error with a null-space pull towards ``q_preferred``
    (the arm has one redundant DoF).  Raises ValueError when the pose is not reached to 1e-6
    or the solution leaves the joint limits.
    """
    d = mujoco.MjData(model) if data is None else data
    site = model.site("blade").id
    q = np.array(q_init, dtype=float)
    pref = np.asarray(q_preferred, dtype=float)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    n = panda.N_DOF
    err = np.inf
    for _ in range(int(iterations)):
        d.qpos[:n] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        e = np.concatenate([np.asarray(target_pos) - d.site_xpos[site],
                            _rot_error(np.asarray(target_rot), d.site_xmat[site].reshape(3, 3))])
        err = float(np.max(np.abs(e)))
        mujoco.mj_jacSite(model, d, jp, jr, site)
        j = np.vstack([jp[:, :n], jr[:, :n]])
        jjt = j @ j.T + 1e-8 * np.eye(6)
        j_pinv = j.T @ np.linalg.solve(jjt, np.eye(6))
        step = j_pinv @ e + null_gain * (np.eye(n) - j_pinv @ j) @ (pref - q)
        q = q + step
        if err < tol and float(np.max(np.abs(step))) < 1e-9:
            break
    if err > 1e-6:
        raise ValueError(f"blade_ik: target pose not reached (residual {err:.3g})")
    lim = np.array(panda.JOINT_LIMITS)
    if np.any(q < lim[:, 0]) or np.any(q > lim[:, 1]):
        raise ValueError(f"blade_ik: the solution {np.round(q, 3).tolist()} leaves the joint limits")
    return q


def blade_jacobian(model: mujoco.MjModel, q, data: mujoco.MjData | None = None) -> np.ndarray:
    """6 x 7 Jacobian (linear rows, then angular) of the site ``blade`` at arm posture ``q``."""
    d = mujoco.MjData(model) if data is None else data
    d.qpos[:panda.N_DOF] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, jp, jr, model.site("blade").id)
    return np.vstack([jp[:, :panda.N_DOF], jr[:, :panda.N_DOF]])


def blade_height() -> float:
    """Height of the blade's centre above the floor at the nominal strike."""
    return BLADE_CLEARANCE + BLADE_HALF[2]


def address_pose(puck_position=PUCK_START, back: float = 0.12, lift: float = 0.02):
    """Blade position and orientation of the start posture: behind the puck, face along +x."""
    pos = np.array([puck_position[0] - PUCK_RADIUS - BLADE_HALF[0] - back, puck_position[1], blade_height() + lift])
    return pos, blade_rotation(0.0)
