"""A planar n-link arm: MJCF generator and its closed-form kinematics.

The robot of the thesis' model-free experiments (Sec. 3.4.2-3.4.4, Fig. 3.2 and 3.7):
``n_links`` rigid links (default four links of 1 m and 1 kg) in series, each on a hinge
about the same axis, each driven by a torque motor.  The end of the last link carries a
small fingertip body with a contact sphere, the end-effector site ``ee`` and a MuJoCo
``force`` sensor on that site (the force transmitted from the fingertip into the last
link, i.e. what a wrist force sensor would read: contacts on the fingertip plus the
fingertip's own, negligible, weight and inertia).

Plane of motion
---------------
The arm moves in the **vertical** x-z plane of the world, gravity (-z) acts in the plane
of motion; the hinge axis is ``-y`` so that a positive joint angle turns the arm
counter-clockwise as seen by the default camera (x to the right, z up), and ``q = 0`` is
the arm stretched out horizontally along +x.  This is the choice that makes box pushing
along a table physically sensible and keeps one robot for both tasks:

* a box resting on a table under gravity has a normal force ``m g`` and hence a Coulomb
  friction ``mu m g`` that the push has to overcome (the box task models it as that constant
  dry friction on the box's slide joint); a heavy box (Sec. 3.4.3) is then
  immovable because its friction exceeds what the motors can push, which is the
  physical meaning of "heavy";
* the robot pushes the box side-on, like the side view of Fig. 3.2, along the table's
  x axis, on which the thesis places the box (2 m and 3 m);
* the non-linear quad-link pendulum of Sec. 3.4.4 needs gravity in the plane of motion
  ("gravity and the Coriolis forces are the major non-linear terms").

(On a horizontal table with the arm moving in the table's plane the arm would feel no
gravity at all and the quad-link via-point task would lose its main non-linearity.)

Default physical parameters (all arguments of :func:`planar_arm_xml`)
--------------------------------------------------------------------
* links: length 1 m, mass 1 kg, uniform rods (centre of mass at mid-link, inertia
  ``m L^2 / 12`` about the centre of mass), drawn as capsules of radius 0.04 m;
* joints: unlimited hinges, viscous damping 0.05 N m s/rad and armature 0.01 kg m^2 per
  joint (small: the arm is nearly an ideal rigid-body pendulum; the armature models
  motor inertia and keeps the integrator well conditioned);
* motors: direct torque, limits ``TORQUE_LIMITS`` = (300, 200, 120, 60) N m, base to tip.
  Holding the stretched arm horizontally against gravity takes (78.5, 44.1, 19.6, 4.9) N m,
  so the limits leave room for the accelerations of the demonstrations (peak torques about
  (100, 75, 45, 8) N m when pushing the box, (227, 147, 72, 20) N m in the fast quad-link
  via-point movement) without making the arm arbitrarily strong: against an immovable box
  it pushes with about 180 N;
* fingertip: a sphere of radius 0.05 m at the end of the last link, 1 g (the last link's
  capsule stops at the sphere, so in the tasks' pushes only the fingertip touches the box and
  the force sensor sees the push; the capsule's rounded end still reaches past the sphere's
  side, and a push in an odd posture can bring it onto the box or the table unseen by the
  sensor: a probe's stiff demonstrator (gain 2) on the 1000-kg box at 3 m did);
* integration: ``timestep`` 2 ms with MuJoCo's ``implicitfast`` integrator.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..core.checks import count, positive, real_array

__all__ = ["planar_arm_xml", "forward_kinematics", "joint_positions", "jacobian", "inverse_kinematics",
           "TORQUE_LIMITS", "LINK_LENGTH", "LINK_MASS", "JOINT_DAMPING", "ARMATURE", "TIMESTEP",
           "TIP_RADIUS"]

LINK_LENGTH = 1.0
LINK_MASS = 1.0
LINK_RADIUS = 0.04
JOINT_DAMPING = 0.05
ARMATURE = 0.01
TIMESTEP = 0.002
TIP_RADIUS = 0.05
TIP_MASS = 1e-3
#: motor torque limits in N m, base joint first (for the default four links).
TORQUE_LIMITS = (300.0, 200.0, 120.0, 60.0)


def _fmt(x) -> str:
    return " ".join(f"{float(v):.10g}" for v in np.atleast_1d(x))


def planar_arm_xml(n_links: int = 4, link_length: float = LINK_LENGTH, link_mass: float = LINK_MASS,
                   torque_limits: Sequence[float] | float | None = None, joint_damping: float = JOINT_DAMPING,
                   armature: float = ARMATURE, timestep: float = TIMESTEP, base_position=(0.0, 0.0, 0.0),
                   tip_radius: float = TIP_RADIUS, tip_solref: Sequence[float] | None = None,
                   tip_solimp: Sequence[float] | None = None, tip_friction: float = 0.1,
                   extra_worldbody: str = "", extra_xml: str = "", model_name: str = "planar_arm") -> str:
    """MJCF text of a planar ``n_links`` arm moving in the vertical x-z plane.

    Names in the model: joints ``joint0..``, bodies ``link0..`` and ``fingertip``, geoms
    ``link0_geom..`` and ``tip``, motors ``motor0..``, site ``ee``, sensor ``ee_force``.

    Collision groups: the arm's geoms have ``contype=1, conaffinity=0`` (no self-collision,
    the links share one plane); objects meant to touch the arm (tables, boxes) should use
    ``contype=2, conaffinity=1``, they then collide with the arm but not with each other.

    :param n_links: number of links (>= 1).
    :param link_length: length of every link in m.
    :param link_mass: mass of every link in kg.
    :param torque_limits: motor limits in N m (one per joint, or a scalar for all); default
        :data:`TORQUE_LIMITS` for four links, otherwise 300 N m scaled down linearly to the tip.
    :param joint_damping: viscous damping of every hinge in N m s/rad (>= 0).
    :param armature: reflected rotor inertia of every hinge in kg m^2 (>= 0).
    :param timestep: physics step in s.
    :param base_position: world position of the first hinge.
    :param tip_radius: radius of the fingertip sphere in m.
    :param tip_solref, tip_solimp: MuJoCo contact parameters of the fingertip (defaults:
        MuJoCo's).  The box-pushing task makes them soft.
    :param tip_friction: sliding friction coefficient of the fingertip.
    :param extra_worldbody: MJCF inserted into ``<worldbody>`` (tables, boxes, cameras).
    :param extra_xml: MJCF inserted at the top level after the actuators (sensors, contact pairs).
    :param model_name: the model's name.
    """
    count("n_links", n_links)
    for name, val in (("link_length", link_length), ("link_mass", link_mass), ("timestep", timestep),
                      ("tip_radius", tip_radius)):
        positive(name, val)
    for name, val in (("joint_damping", joint_damping), ("armature", armature), ("tip_friction", tip_friction)):
        positive(name, val, allow_zero=True)
    if torque_limits is None:
        torque_limits = TORQUE_LIMITS if n_links == 4 else 300.0 * (1.0 - np.arange(n_links) / (n_links + 1))
    limits = np.broadcast_to(np.asarray(torque_limits, dtype=float), (n_links,)) \
        if np.ndim(torque_limits) == 0 else np.asarray(torque_limits, dtype=float)
    if limits.shape != (n_links,) or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"torque_limits must be a positive scalar or {n_links} positive values, "
                         f"got {torque_limits!r}")
    base = np.asarray(base_position, dtype=float)
    if base.shape != (3,) or not np.all(np.isfinite(base)):
        raise ValueError(f"base_position must be 3 finite numbers, got {base_position!r}")

    length, mass = float(link_length), float(link_mass)
    i_perp = mass * length ** 2 / 12.0
    i_axial = 0.5 * mass * LINK_RADIUS ** 2
    tip_contact = ""
    if tip_solref is not None:
        tip_contact += f' solref="{_fmt(tip_solref)}"'
    if tip_solimp is not None:
        tip_contact += f' solimp="{_fmt(tip_solimp)}"'

    bodies, closing = [], []
    indent = "    "
    for i in range(n_links):
        pad = indent * (i + 2)
        pos = _fmt(base) if i == 0 else f"{length:.10g} 0 0"
        # the last capsule stops where the fingertip sphere begins, so that the fingertip (whose
        # forces the sensor measures) touches what the end-effector pushes (module docstring)
        end = length - tip_radius if i == n_links - 1 else length
        bodies.append(
            f'{pad}<body name="link{i}" pos="{pos}">\n'
            f'{pad}  <joint name="joint{i}" type="hinge" axis="0 -1 0" damping="{joint_damping:.10g}" '
            f'armature="{armature:.10g}"/>\n'
            f'{pad}  <inertial pos="{length / 2:.10g} 0 0" mass="{mass:.10g}" '
            f'diaginertia="{i_axial:.10g} {i_perp:.10g} {i_perp:.10g}"/>\n'
            f'{pad}  <geom name="link{i}_geom" type="capsule" fromto="0 0 0 {max(end, 1e-3):.10g} 0 0" '
            f'size="{LINK_RADIUS}" rgba="{0.25 + 0.15 * (i % 2):.2f} 0.45 0.75 1"/>\n')
        closing.append(f"{pad}</body>\n")
    pad = indent * (n_links + 2)
    i_tip = 0.4 * TIP_MASS * tip_radius ** 2
    bodies.append(
        f'{pad}<body name="fingertip" pos="{length:.10g} 0 0">\n'
        f'{pad}  <inertial pos="0 0 0" mass="{TIP_MASS:.10g}" diaginertia="{i_tip:.3g} {i_tip:.3g} {i_tip:.3g}"/>\n'
        f'{pad}  <geom name="tip" type="sphere" size="{tip_radius:.10g}" friction="{tip_friction:.10g} 0.005 0.0001"'
        f'{tip_contact} rgba="0.9 0.4 0.2 1"/>\n'
        f'{pad}  <site name="ee" pos="0 0 0" size="0.01"/>\n'
        f'{pad}</body>\n')
    chain = "".join(bodies) + "".join(reversed(closing))
    motors = "".join(f'    <motor name="motor{i}" joint="joint{i}" gear="1" ctrllimited="true" '
                     f'ctrlrange="{-lim:.10g} {lim:.10g}"/>\n' for i, lim in enumerate(limits))
    reach = n_links * length
    return f"""<mujoco model="{model_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.10g}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <geom contype="1" conaffinity="0" condim="3"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.85 0.85 0.85"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0 -{reach + 4:.10g} {reach:.10g}" dir="0 1 -0.5" directional="true"/>
    <geom name="backdrop" type="plane" pos="0 {reach / 4:.10g} 0" zaxis="0 -1 0"
          size="{4 * reach + 10:.10g} {4 * reach + 10:.10g} 0.1" material="grid" contype="0" conaffinity="0"/>
    <geom name="mount" type="cylinder" pos="{_fmt(base)}" zaxis="0 1 0" size="0.08 0.06"
          rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
{chain}{extra_worldbody}
  </worldbody>
  <actuator>
{motors}  </actuator>
  <sensor>
    <force name="ee_force" site="ee"/>
  </sensor>
{extra_xml}
</mujoco>
"""


# ----------------------------------------------------------------------------- kinematics
def _lengths(q, link_length):
    q = np.asarray(q, dtype=float)
    if type(link_length) is float and 0 < link_length < np.inf:   # the default: the hot path of IK and control
        return q, np.full(q.shape[-1:], link_length)
    lengths = real_array(link_length)
    # a negative length silently mirrored a link; a list of the wrong size failed inside numpy
    if lengths is None or lengths.ndim > 1 or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0) \
            or lengths.size not in (1, q.shape[-1]):
        raise ValueError(f"link_length must be one positive length or one per joint ({q.shape[-1]}), "
                         f"got {link_length!r}")
    return q, np.broadcast_to(lengths, q.shape[-1:])


def _base(base):
    b = real_array(base)
    if b is None or b.shape != (2,) or not np.all(np.isfinite(b)):
        # a 3-entry base added its first two entries and ignored the third
        raise ValueError(f"base must be the (x, z) position of the arm's base, got {base!r}")
    return b


def forward_kinematics(q, link_length: float | Sequence[float] = LINK_LENGTH, base=(0.0, 0.0)) -> np.ndarray:
    """End-effector pose ``(x, z, theta)`` in the arm's plane for joint angles ``q (..., n)``.

    ``theta = sum(q)`` is the direction of the last link (0 = pointing along +x).
    """
    q, lengths = _lengths(q, link_length)
    base = _base(base)
    phi = np.cumsum(q, axis=-1)
    x = base[0] + np.sum(lengths * np.cos(phi), axis=-1)
    z = base[1] + np.sum(lengths * np.sin(phi), axis=-1)
    return np.stack([x, z, phi[..., -1]], axis=-1)


def joint_positions(q, link_length: float | Sequence[float] = LINK_LENGTH, base=(0.0, 0.0)) -> np.ndarray:
    """Positions ``(..., n + 1, 2)`` of the base, every joint and the end-effector in the plane."""
    q, lengths = _lengths(q, link_length)
    phi = np.cumsum(q, axis=-1)
    steps = np.stack([lengths * np.cos(phi), lengths * np.sin(phi)], axis=-1)
    pts = np.concatenate([np.zeros(steps.shape[:-2] + (1, 2)), np.cumsum(steps, axis=-2)], axis=-2)
    return pts + _base(base)


def jacobian(q, link_length: float | Sequence[float] = LINK_LENGTH) -> np.ndarray:
    """Jacobian ``(3, n)`` of ``(x, z, theta)`` with respect to the joint angles ``q (n,)``."""
    q, lengths = _lengths(q, link_length)
    phi = np.cumsum(q)
    dx = -lengths * np.sin(phi)
    dz = lengths * np.cos(phi)
    # joint j moves every link k >= j
    jx = np.cumsum(dx[::-1])[::-1]
    jz = np.cumsum(dz[::-1])[::-1]
    return np.stack([jx, jz, np.ones_like(q)])


def inverse_kinematics(target, q_init, q_preferred=None, link_length: float | Sequence[float] = LINK_LENGTH,
                       with_orientation: bool = True, null_gain: float = 0.5, iterations: int = 200,
                       tol: float = 1e-9, damping: float = 1e-6) -> np.ndarray:
    """Joint angles reaching ``target`` ((x, z) or (x, z, theta)) closest to ``q_preferred``.

    Damped least squares on the task error plus a null-space step towards ``q_preferred``
    (default ``q_init``): at convergence the task is met and, among the solutions near
    ``q_init``, the distance to ``q_preferred`` is locally minimal, so a path of targets
    solved one after the other (warm-started) gives a smooth joint path.

    Iterates until the joint step is below ``tol`` (rad) or ``iterations`` are used.

    :raises ValueError: if the target is not reached (out of reach or a singular configuration).
    """
    q = np.array(q_init, dtype=float)
    pref = q.copy() if q_preferred is None else np.asarray(q_preferred, dtype=float)
    target = np.asarray(target, dtype=float)
    rows = 3 if with_orientation else 2
    if target.shape != (rows,):
        raise ValueError(f"target must have {rows} entries ((x, z{', theta' if rows == 3 else ''})), "
                         f"got shape {target.shape}")
    n = q.size
    for _ in range(int(iterations)):
        e = target - forward_kinematics(q, link_length)[:rows]
        j = jacobian(q, link_length)[:rows]
        jjt = j @ j.T + damping * np.eye(rows)
        j_pinv = j.T @ np.linalg.solve(jjt, np.eye(rows))
        null = np.eye(n) - j_pinv @ j
        step = j_pinv @ e + null_gain * null @ (pref - q)
        q = q + step
        if float(np.max(np.abs(step))) < tol:
            break
    for _ in range(20):   # polish the task error with undamped Gauss-Newton steps
        e = target - forward_kinematics(q, link_length)[:rows]
        if float(np.max(np.abs(e))) < 1e-12:
            break
        q = q + np.linalg.lstsq(jacobian(q, link_length)[:rows], e, rcond=None)[0]
    e = target - forward_kinematics(q, link_length)[:rows]
    if float(np.max(np.abs(e))) > 1e-6:
        raise ValueError(f"inverse_kinematics did not reach target {target.tolist()} "
                         f"(residual {float(np.max(np.abs(e))):.3g}); it may be out of reach")
    return q
