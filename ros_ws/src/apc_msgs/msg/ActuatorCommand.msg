# One actuator command for the amphibious quadruped: leg joint targets and thruster forces.
# Both arrays are applied together, atomically, at the same simulation/control step.
#
# The arrays are unbounded on the wire so that a wrong-length command can be detected and
# REJECTED (with a warning) by the receiver instead of failing to serialize; receivers must
# reject any message whose lengths differ from the ones below.

std_msgs/Header header

# REQUIRED LENGTH 12. Joint position targets [rad], order (leg x joint):
#   FL_hip_joint, FL_thigh_joint, FL_calf_joint,
#   FR_hip_joint, FR_thigh_joint, FR_calf_joint,
#   RL_hip_joint, RL_thigh_joint, RL_calf_joint,
#   RR_hip_joint, RR_thigh_joint, RR_calf_joint
float64[] joint_position_targets_rad

# REQUIRED LENGTH 4. Thrust set-points [N] along each thruster's axis, order FL, FR, RL, RR
# (one thruster on each thigh).
float64[] thrusts_n
