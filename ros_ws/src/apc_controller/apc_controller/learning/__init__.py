"""ROS-free learning code of APC, split like rsl_rl: models, losses/algorithms, runners, storage, bundle."""
