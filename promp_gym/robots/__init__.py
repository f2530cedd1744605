"""Robot models shared by several tasks: planar n-link arms and the 7-DoF Panda (:mod:`.panda`); what
the MuJoCo task envs share (:mod:`.simulation`)."""
from .planar_arm import forward_kinematics, inverse_kinematics, jacobian, joint_positions, planar_arm_xml

__all__ = ["planar_arm_xml", "forward_kinematics", "inverse_kinematics", "jacobian", "joint_positions"]
