"""Simulation-core tests (ROS-free): fluid model, hydrostatics, thrusters, world processes, env API."""
