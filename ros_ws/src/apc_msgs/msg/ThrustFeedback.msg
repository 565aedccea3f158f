# Thrust actually produced by each thruster (after health/saturation), as measured/simulated.
std_msgs/Header header

# LENGTH 4. Thrust [N], order FL, FR, RL, RR.
float64[] thrusts_n
