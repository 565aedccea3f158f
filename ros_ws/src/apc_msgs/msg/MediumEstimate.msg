# The amphibious controller's estimate of the medium it is in, and the mode it runs.
std_msgs/Header header

uint8 MODE_WALK=0
uint8 MODE_SWIM=1

# Estimated submerged fraction of the robot in [0, 1]: 0 on dry land, 1 swimming or on the bottom
# (from the legs' support over the last window_s, apc_controller.amphibious).
float64 submerged_fraction

# The policy acting now: MODE_WALK (the land gait) or MODE_SWIM (the swimming policy).
uint8 mode
