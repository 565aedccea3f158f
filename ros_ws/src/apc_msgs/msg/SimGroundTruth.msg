# Simulator ground truth, for evaluation only (controllers must not subscribe to it).
std_msgs/Header header

# True external disturbance force [N] in the world/odom frame (header.frame_id).
geometry_msgs/Vector3 disturbance_force_n

# LENGTH 4. True thruster health in [0, 1] (1 = healthy), order FL, FR, RL, RR.
float64[] thruster_health

# The same true disturbance force [N] expressed in base_link.
geometry_msgs/Vector3 disturbance_force_body_n

# True base pose at the stamped tick, in the world/odom frame (header.frame_id): the position [m] of
# the trunk centre (the origin of base_link) and the orientation of base_link. odom's pose is the
# robot's own estimate of it (in this simulator, which adds no pose noise, the same values).
geometry_msgs/Point base_position_m
geometry_msgs/Quaternion base_orientation

# True submerged fraction of the robot in [0, 1] (volume-weighted over its bodies): 1 in open water,
# 0 on land, in between while wading in the shore world.
float64 submerged_fraction
