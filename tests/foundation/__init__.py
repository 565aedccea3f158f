"""Foundation tests: interfaces, DDS, ros2 run, set-up."""
