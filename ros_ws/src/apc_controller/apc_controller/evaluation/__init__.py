"""ROS-free evaluation: metrics (one implementation, shared with the ROS report) and evaluation loops."""
