"""ROS 2 node tests: sim_node and apc_node over Fast DDS (real processes via ros2 run)."""
