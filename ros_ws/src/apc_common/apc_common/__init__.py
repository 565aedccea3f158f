"""What the simulator and the controller share: the robot's definition, the observation and ROS plumbing.

``robot_spec`` and ``observation`` are plain numpy (no ROS, no simulator, no torch), so the training
pipeline, the simulator and a controller on the robot import the same definitions.
``ros_conversions`` and ``node_runtime`` are the ROS 2 side both nodes use.
"""
