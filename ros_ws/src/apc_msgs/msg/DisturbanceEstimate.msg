# The controller's estimate of the environment disturbance and thruster health.
std_msgs/Header header

# Estimated external disturbance force [N], expressed in header.frame_id.
geometry_msgs/Vector3 force_n

# LENGTH 4. Estimated thruster health in [0, 1] (1 = healthy, 0 = dead), order FL, FR, RL, RR.
float64[] thruster_health

# Latent vector of the adaptation module (implementation-defined length; may be empty).
float32[] latent
