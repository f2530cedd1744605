"""The planar n-link arm: generated MJCF, closed-form kinematics against MuJoCo, IK."""
import mujoco
import numpy as np
import pytest

from promp_gym.robots import forward_kinematics, inverse_kinematics, jacobian, planar_arm_xml


def _model(**kwargs):
    m = mujoco.MjModel.from_xml_string(planar_arm_xml(**kwargs))
    return m, mujoco.MjData(m)


def test_default_arm_parameters():
    m, d = _model()
    assert m.nq == m.nv == m.nu == 4
    np.testing.assert_allclose(m.body_mass[1:5], 1.0)
    assert all(int(t) == int(mujoco.mjtJoint.mjJNT_HINGE) for t in m.jnt_type)
    np.testing.assert_allclose(m.jnt_axis, np.tile([0.0, -1.0, 0.0], (4, 1)))
    np.testing.assert_allclose(np.ravel(m.dof_damping), 0.05)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], [300, 200, 120, 60])
    assert int(m.sensor("ee_force").type[0]) == int(mujoco.mjtSensor.mjSENS_FORCE)
    # holding the stretched arm horizontally: g * sum of lever arms (3.5 + 2.5 + 1.5 + 0.5 m, ...)
    mujoco.mj_inverse(m, d)
    np.testing.assert_allclose(d.qfrc_inverse, 9.81 * np.array([8.0, 4.5, 2.0, 0.5]), rtol=2e-3)


def test_kinematics_match_mujoco():
    m, d = _model()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 4)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(forward_kinematics(q)[:2], d.site("ee").xpos[[0, 2]], atol=1e-12)
        jp, jr = np.zeros((3, 4)), np.zeros((3, 4))
        mujoco.mj_jacSite(m, d, jp, jr, m.site("ee").id)
        np.testing.assert_allclose(jacobian(q)[:2], jp[[0, 2]], atol=1e-12)
        np.testing.assert_allclose(jacobian(q)[2], -jr[1], atol=1e-12)


def test_inverse_kinematics_reaches_and_rejects():
    q = inverse_kinematics((2.0, -1.0, 0.0), np.zeros(4) + 0.3)
    np.testing.assert_allclose(forward_kinematics(q), (2.0, -1.0, 0.0), atol=1e-8)
    q = inverse_kinematics((1.0, 2.0), np.zeros(4) + 0.3, with_orientation=False)
    np.testing.assert_allclose(forward_kinematics(q)[:2], (1.0, 2.0), atol=1e-8)
    with pytest.raises(ValueError, match="out of reach"):
        inverse_kinematics((5.0, 0.0), np.zeros(4), with_orientation=False)
    with pytest.raises(ValueError, match="target"):
        inverse_kinematics((1.0, 0.0, 0.0, 0.0), np.zeros(4))


@pytest.mark.parametrize("kwargs, name", [
    ({"n_links": 0}, "n_links"), ({"link_mass": -1.0}, "link_mass"), ({"joint_damping": -0.1}, "joint_damping"),
    ({"torque_limits": (1.0, 2.0)}, "torque_limits"), ({"base_position": (0.0, 0.0)}, "base_position"),
])
def test_bad_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        planar_arm_xml(**kwargs)


def test_other_link_counts_compile():
    m, _ = _model(n_links=2, link_length=0.5)
    assert m.nu == 2 and m.body("fingertip").pos[0] == pytest.approx(0.5)


def test_joint_inertia_is_that_of_uniform_rods_plus_armature():
    """The stretched arm's joint-space inertia is the textbook one of four uniform 1 m, 1 kg rods
    (centre of mass mid-link, m L^2 / 12 about it), the 1 g fingertip sphere at the tip and the
    0.01 kg m^2 armature on each joint: ``M_ij = sum_{k >= max(i, j)} m (c_k - i)(c_k - j) + m L^2 / 12``
    (c_k = k + 1/2 along x) plus the tip's terms, to 1e-9 (the MJCF writes 10 significant digits).  The
    inertia the controllers and the demonstrators see; a rod's inertia about its end (m L^2 / 3) or a dropped
    armature changes it."""
    m, d = _model()
    mujoco.mj_forward(m, d)
    full = np.zeros((4, 4))
    mujoco.mj_fullM(m, d, full)
    tip_mass, tip_radius = 1e-3, 0.05
    expected = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            for k in range(max(i, j), 4):
                expected[i, j] += (k + 0.5 - i) * (k + 0.5 - j) + 1.0 / 12.0
            expected[i, j] += tip_mass * (4 - i) * (4 - j) + 0.4 * tip_mass * tip_radius ** 2
    expected += 0.01 * np.eye(4)
    np.testing.assert_allclose(full, expected, rtol=0, atol=1e-9)


def test_motors_apply_the_commanded_torque_up_to_their_limits():
    """Each motor puts its control, clipped to its limit, on its own joint, one to one (gear 1)."""
    m, d = _model()
    d.ctrl[:] = [10.0, -20.0, 500.0, -1e4]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator, [10.0, -20.0, 120.0, -60.0], rtol=0, atol=1e-12)


def test_joint_positions_are_the_models_joints_from_base_to_end_effector():
    """``joint_positions`` (what the figures draw) gives, for random postures and a shifted base, the
    base, every joint where MuJoCo puts its body, and the end-effector (= ``forward_kinematics``), 1e-12."""
    from promp_gym.robots import joint_positions

    m, d = _model(base_position=(0.3, 0.0, -0.2))
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, (4, 4)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pts = joint_positions(q, base=(0.3, -0.2))
        assert pts.shape == (5, 2)
        links = [d.body(f"link{i}").xpos[[0, 2]] for i in range(4)]
        np.testing.assert_allclose(pts[:4], links, atol=1e-12)
        np.testing.assert_allclose(pts[4], d.site("ee").xpos[[0, 2]], atol=1e-12)
        np.testing.assert_allclose(pts[4], forward_kinematics(q, base=(0.3, -0.2))[:2], atol=1e-12)
    assert joint_positions(np.zeros((2, 3, 4))).shape == (2, 3, 5, 2)


def test_an_object_pressed_into_the_fingertip_touches_only_the_fingertip():
    """The last capsule stops short of the fingertip sphere, so what the arm pushes touches the
    fingertip, whose force the sensor measures, even when the soft contact lets the sphere sink in:
    a box face 15 mm inside the stretched arm's sphere (about the box-pushing impact's penetration)
    has contacts with ``tip`` only and the sensor reads them (> 1 N)."""
    box = ('<geom name="wall" type="box" pos="4.135 0 0" size="0.1 0.3 0.3" '
           'contype="2" conaffinity="1"/>')
    m, d = _model(extra_worldbody=box)
    mujoco.mj_forward(m, d)
    touching = {m.geom(int(g)).name for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)} - {"wall"}
    assert touching == {"tip"}
    assert np.linalg.norm(d.sensor("ee_force").data) > 1.0


def test_fingertip_contact_parameters_are_those_given():
    """``tip_solref``, ``tip_solimp`` and ``tip_friction`` reach the fingertip geom (the box-pushing
    task's soft contact is made of them); without them MuJoCo's defaults (0.02, 1) apply."""
    m, _ = _model(tip_solref=(0.04, 2.0), tip_solimp=(0.8, 0.9, 0.003), tip_friction=0.3)
    tip = m.geom("tip").id
    np.testing.assert_allclose(m.geom_solref[tip], [0.04, 2.0])
    np.testing.assert_allclose(m.geom_solimp[tip][:3], [0.8, 0.9, 0.003])
    assert m.geom_friction[tip][0] == pytest.approx(0.3)
    default, _ = _model()
    np.testing.assert_allclose(default.geom_solref[default.geom("tip").id], [0.02, 1.0])


@pytest.mark.parametrize("kwargs, match", [({"link_length": -1.0}, "link_length"),
                                           ({"link_length": [1.0, 1.0]}, "link_length"),
                                           ({"link_length": "1"}, "link_length"), ({"link_length": 0}, "link_length"),
                                           ({"base": (0.0, 0.0, 5.0)}, "base"), ({"base": (True, 0.0)}, "base"),
                                           ({"base": "ab"}, "base")])
def test_kinematics_refuse_bad_lengths_and_bases(kwargs, match):
    """A negative link length mirrored its link and a 3-entry base dropped its third entry, silently."""
    from promp_gym.robots.planar_arm import joint_positions

    q = np.array([0.1, 0.2, 0.3, 0.4])
    with pytest.raises(ValueError, match=match):
        forward_kinematics(q, **kwargs)
    with pytest.raises(ValueError, match=match):
        joint_positions(q, **kwargs)
    if "link_length" in kwargs:
        with pytest.raises(ValueError, match=match):
            jacobian(q, **kwargs)
    # per-joint lengths and an array base are fine
    np.testing.assert_allclose(forward_kinematics(q, link_length=[1.0, 0.5, 0.5, 1.0], base=np.array([1.0, 2.0]))[2],
                               1.0)
