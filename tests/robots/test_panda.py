"""The 7-DoF Panda arm: the model built from gymnasium-robotics' files and its inverse-dynamics interface."""
import mujoco
import numpy as np
import pytest

from promp_gym.robots import panda
from promp_gym.robots.panda import (HOME_POSTURE, JOINT_LIMITS, JOINT_NAMES, TORQUE_LIMITS, InverseDynamics,
                                    panda_model)

HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
# reference of the tracking tests: 0.3-0.5 rad sines at 0.5-1 Hz about the home posture
AMP = np.array([0.3, 0.4, 0.5, 0.3, 0.4, 0.5, 0.3])
FREQ = np.array([0.5, 0.7, 1.0, 0.6, 0.8, 1.0, 0.9])


def _sine(t):
    w = 2 * np.pi * FREQ
    return (np.array(HOME_POSTURE) + AMP * np.sin(w * t), AMP * w * np.cos(w * t), -AMP * w ** 2 * np.sin(w * t))


@pytest.fixture(scope="module")
def model():
    return panda_model()


def test_model_has_seven_torque_driven_hinges(model):
    assert model.nq == model.nv == model.nu == 7
    assert all(int(t) == HINGE for t in model.jnt_type)
    assert [model.joint(i).name for i in range(7)] == list(JOINT_NAMES)
    np.testing.assert_allclose(model.jnt_range, JOINT_LIMITS)
    np.testing.assert_allclose(model.actuator_ctrlrange, np.c_[-np.array(TORQUE_LIMITS), TORQUE_LIMITS])
    assert tuple(TORQUE_LIMITS) == (87, 87, 87, 87, 12, 12, 12)     # the Panda's: N m, joints 1-4 and 5-7
    assert all(int(t) == int(mujoco.mjtTrn.mjTRN_JOINT) for t in model.actuator_trntype)
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 1.0)      # direct torque motors
    np.testing.assert_allclose(model.actuator_biasprm, 0.0)
    np.testing.assert_allclose(model.dof_damping, [1, 1, 1, 1, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(model.dof_armature, 0.1)
    assert model.opt.timestep == pytest.approx(0.001)
    names = {model.body(i).name for i in range(model.nbody)}
    assert "attachment" in names and not any("finger" in n for n in names)
    # the attachment frame sits at the flange, 0.107 m along link 7's z axis
    d = mujoco.MjData(model)
    d.qpos[:] = HOME_POSTURE
    mujoco.mj_forward(model, d)
    l7 = model.body("panda0_link7").id
    offset = d.site("attachment").xpos - d.xpos[l7]
    np.testing.assert_allclose(offset, 0.107 * d.xmat[l7].reshape(3, 3)[:, 2], atol=1e-12)


def test_computed_torque_tracks_a_sine_reference(model):
    """Measured (mujoco 4.0.1, dt = 1 ms, Kp 400, Kd 40, 2 s): RMS 3.3e-4 rad, worst 8.3e-4 rad (at 2 ms
    RMS 6.6e-4).

    Feed-forward alone (Kp = Kd = 0) drifts (RMS 1.0e-2 rad, worst 3.0e-2 rad in 2 s): the bound
    1e-3 rad fails without the feedback.
    """
    def run(kp, kd, m=model):
        dt = m.opt.timestep
        d = mujoco.MjData(m)
        ctrl = InverseDynamics(m, kp=kp, kd=kd)
        d.qpos[:], d.qvel[:] = _sine(0.0)[:2]
        mujoco.mj_forward(m, d)
        ctrl.reset(d)
        err = []
        for k in range(int(round(2.0 / dt))):
            q, qd, qdd = _sine(k * dt)
            d.ctrl[:] = ctrl.torques(d, qdd, q, qd)
            assert not ctrl.last_clipped and not ctrl.last_constraint
            mujoco.mj_step(m, d)
            err.append(d.qpos - _sine((k + 1) * dt)[0])
        return np.sqrt(np.mean(np.square(err))), np.max(np.abs(err))

    rms, worst = run(400.0, 40.0)
    coarse = panda_model()
    coarse.opt.timestep = 0.002
    rms2, _ = run(400.0, 40.0, coarse)
    ff, ff_worst = run(0.0, 0.0)
    print(f"sine tracking RMS {rms:.3g} rad (worst {worst:.3g}; at 2 ms {rms2:.3g}); feed-forward alone RMS "
          f"{ff:.3g} (worst {ff_worst:.3g})")
    assert rms < 1e-3 and rms2 < 2e-3
    assert ff > 5e-3


def _acceleration_only_error(model, **kwargs):
    d = mujoco.MjData(model)
    ctrl = InverseDynamics(model, **kwargs)
    d.qpos[:], d.qvel[:] = _sine(0.0)[:2]
    mujoco.mj_forward(model, d)
    ctrl.reset(d)
    err = []
    for k in range(2000):
        d.ctrl[:] = ctrl.torques(d, _sine((k + 0.5) * 0.001)[2])
        mujoco.mj_step(model, d)
        err.append(d.qpos - ctrl.q_ref)
    return float(np.sqrt(np.mean(np.square(err))))


def test_acceleration_interface_follows_its_integrated_reference(model):
    """Only accelerations are commanded; the measured state stays within 2e-4 rad of the reference.
    Not exactly: mj_inverse is continuous-time while mj_step integrates the joint damping implicitly;
    ``discrete_inverse=True`` inverts the discrete step, and the gap closes to round-off."""
    rms = _acceleration_only_error(model)
    exact = _acceleration_only_error(model, discrete_inverse=True)
    print(f"acceleration-only RMS {rms:.3g} rad, with discrete_inverse {exact:.3g} rad")
    assert 1e-6 < rms < 2e-4 and exact < 1e-12
    # the caller's model is not changed by the controller's own copy
    assert not model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)


def test_the_home_posture_points_the_flange_down(model):
    """Franka's ready pose in this model's joint-6 convention: the flange's z axis straight down (the
    earlier constant, Franka's q6 = pi/2 read in this model, pointed it along +x)."""
    d = mujoco.MjData(model)
    d.qpos[:] = HOME_POSTURE
    mujoco.mj_forward(model, d)
    z_axis = d.site("attachment").xmat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(z_axis, [0.0, 0.0, -1.0], atol=2e-3)
    assert all(lo < q < hi for q, (lo, hi) in zip(HOME_POSTURE, JOINT_LIMITS))


@pytest.mark.parametrize("kp, kd, q_off, qd_off", [(0.0, 40.0, 0.0, 0.1), (400.0, 0.0, 0.01, 0.0),
                                                    (400.0, 40.0, 0.01, 0.1)])
def test_the_feedback_acceleration_is_kp_e_plus_kd_edot(model, kp, kd, q_off, qd_off):
    """At rest at home with a reference ``q + q_off``, ``0 + qd_off`` and no commanded acceleration, the
    torques make the arm accelerate by exactly ``kp q_off + kd qd_off`` (the computed-torque law; the
    sine-tracking test stays under its bound even without the Kd term)."""
    d = mujoco.MjData(model)
    d.qpos[:] = HOME_POSTURE
    mujoco.mj_forward(model, d)
    ctrl = InverseDynamics(model, kp=kp, kd=kd)
    ctrl.reset(d)
    d.ctrl[:] = ctrl.torques(d, np.zeros(7), q_ref=d.qpos + q_off, qd_ref=np.full(7, qd_off))
    assert not ctrl.last_clipped
    mujoco.mj_forward(model, d)
    np.testing.assert_allclose(d.qacc, kp * q_off + kd * qd_off, rtol=0, atol=1e-6)


def test_clipping_and_constraint_flags(model):
    d = mujoco.MjData(model)
    d.qpos[:] = HOME_POSTURE
    mujoco.mj_forward(model, d)
    ctrl = InverseDynamics(model)
    ctrl.reset(d)
    tau = ctrl.torques(d, np.full(7, 1e4))
    assert ctrl.last_clipped
    np.testing.assert_allclose(np.abs(tau), TORQUE_LIMITS)
    # joint 4 far beyond its upper limit (-0.4 rad): the inverse needs large constraint torques
    d.qpos[3] = 0.2
    mujoco.mj_forward(model, d)
    ctrl.reset(d)
    ctrl.torques(d, np.zeros(7))
    assert ctrl.last_constraint


def test_bad_input_names_the_argument(model):
    ctrl = InverseDynamics(model)
    d = mujoco.MjData(model)
    with pytest.raises(ValueError, match="action"):
        ctrl.torques(d, np.zeros(6))
    with pytest.raises(ValueError, match="action"):
        ctrl.torques(d, [np.nan] * 7)
    with pytest.raises(ValueError, match="q_ref"):
        ctrl.torques(d, np.zeros(7), q_ref=np.zeros(3), qd_ref=np.zeros(7))
    with pytest.raises(ValueError, match="kp"):
        InverseDynamics(model, kp=-1.0)
    with pytest.raises(ValueError, match="include_contacts must be True or False, got 'False'"):
        InverseDynamics(model, include_contacts="False")     # a truthy string kept the contacts
    with pytest.raises(TypeError, match="model"):
        InverseDynamics("panda.xml")
    with pytest.raises(ValueError, match="model"):
        InverseDynamics(mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='1'/>"
                                                       "</body></worldbody></mujoco>"))
    for kwargs, name in (({"timestep": 0.0}, "timestep"), ({"joint_damping": (1, 2)}, "joint_damping"),
                         ({"torque_limits": -1.0}, "torque_limits"), ({"integrator": "verlet"}, "integrator"),
                         ({"base_position": (0, 0)}, "base_position")):
        with pytest.raises(ValueError, match=name):
            panda.panda_spec(**kwargs)
